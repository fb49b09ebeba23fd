"""Live round updates to browsers: state (20 Hz, as the controller sends it) and events.

Zenoh delivers on its own threads; :meth:`LiveHub.publish` hands each message to the event loop
of each WebSocket with ``call_soon_threadsafe``. Every WebSocket has a bounded queue; a browser that falls
behind loses old *state* messages (the next one supersedes them), never events. A session that
ends (logout, a password change) gets a ``logout`` message on each of its sockets, which closes
them.
"""

from __future__ import annotations

import asyncio
import contextlib
import threading
from typing import Any

QUEUE_STATES = 4


class Subscriber:
    """One WebSocket: its queue, on the event loop that serves it."""

    def __init__(self, session_id: int | None = None) -> None:
        self.session_id = session_id
        self.loop = asyncio.get_running_loop()
        self.queue: asyncio.Queue[dict[str, Any]] = asyncio.Queue()
        self.states_queued = 0

    def deliver(self, msg: dict[str, Any]) -> None:
        if msg["type"] == "state":
            if self.states_queued >= QUEUE_STATES:
                return  # a newer state comes in 50 ms
            self.states_queued += 1
        self.queue.put_nowait(msg)


class LiveHub:
    def __init__(self) -> None:
        self._subs: dict[int, set[Subscriber]] = {}
        self._lock = threading.Lock()

    def subscribe(self, round_id: int, session_id: int | None = None) -> Subscriber:
        sub = Subscriber(session_id)
        with self._lock:
            self._subs.setdefault(round_id, set()).add(sub)
        return sub

    def unsubscribe(self, round_id: int, sub: Subscriber) -> None:
        with self._lock, contextlib.suppress(KeyError):
            self._subs[round_id].discard(sub)

    def watchers(self) -> int:
        with self._lock:
            return sum(len(s) for s in self._subs.values())

    def publish(self, round_id: int, msg: dict[str, Any]) -> None:
        """Thread-safe: from Zenoh's threads or the event worker."""
        with self._lock:
            subs = list(self._subs.get(round_id, ()))
        for sub in subs:
            with contextlib.suppress(RuntimeError):  # its loop has closed
                sub.loop.call_soon_threadsafe(sub.deliver, msg)

    def end_sessions(self, session_ids: set[int]) -> None:
        """Thread-safe: every socket opened by one of these login sessions closes."""
        with self._lock:
            subs = [s for group in self._subs.values() for s in group]
        for sub in subs:
            if sub.session_id in session_ids:
                with contextlib.suppress(RuntimeError):
                    sub.loop.call_soon_threadsafe(sub.deliver, {"type": "logout"})
