"""What a read makes once and keeps for the next: the newest values by key, for every request
thread.

A viewer reading a 2000-hole plan and its round without pause made the same 0.2 and 0.75 MB of
JSON again on every read, some 25 and 40 ms of Python each, and four such viewers held the e-stop
0.35 s at p99: the event loop, which answers it, queues for the GIL behind the request threads
(``bench/bench_estop.py --loads viewers``). Kept, an unchanged record's answer costs a lookup.

A record that never changes (a plan row: no update, no delete) is kept by its key alone. One that
may change is kept with what it was made from (:meth:`Kept.get`'s ``made_from``), and given back
only while that is equal, so nothing kept is ever staler than the database.
"""

from __future__ import annotations

import copy
import threading
from collections import OrderedDict
from collections.abc import Hashable
from typing import Any, Generic, TypeVar

K = TypeVar("K", bound=Hashable)
V = TypeVar("V")


class Kept(Generic[K, V]):
    """The newest ``size`` values by key (least recently read out first), behind one lock."""

    def __init__(self, size: int) -> None:
        self.size = size
        self._values: OrderedDict[K, tuple[Any, V]] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, key: K, made_from: Any = None) -> V | None:
        """The value kept for ``key`` if it was made from what equals ``made_from``, else
        ``None``."""
        with self._lock:
            kept = self._values.get(key)
            if kept is None:
                return None
            self._values.move_to_end(key)
        source, value = kept
        return value if source == made_from else None  # compared outside the lock

    def put(self, key: K, value: V, made_from: Any = None) -> V:
        """Keeps ``value``, made from a copy of ``made_from`` (a row's JSON, say: whoever holds
        the row may change it in place afterwards)."""
        source = copy.deepcopy(made_from)
        with self._lock:
            self._values[key] = (source, value)
            self._values.move_to_end(key)
            while len(self._values) > self.size:
                self._values.popitem(last=False)
        return value
