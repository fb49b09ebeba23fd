"""Login throttling by back-off, never by locking an account out.

Failures are counted per key within ``WINDOW_S``; keys are ``pair:<user>|<address>`` (one
guesser at one account) and ``addr:<address>`` (one guesser spraying names); a browser with a
device cookie for the user (:mod:`server.devicecookie`) has the one key ``device:<nonce>``
instead, so no guesser elsewhere, nor at its own address, can make it wait. After ``FREE[kind]``
failures the next attempt for that key waits

    wait = min(BASE_S · 2^(n − FREE), MAX_WAIT_S) − (now − t_last)

(``n`` failures so far, ``t_last`` the newest one): 1, 2, 4 … 60 s; refused meanwhile with 429
and ``Retry-After``. The user name alone is no key, so a stranger who knows the name ``admin``
cannot keep the admin out: the admin's own address is another pair. A success clears its pair.
In memory, per server process: a restart forgets, which a guesser cannot trigger.
"""

from __future__ import annotations

import threading
import time
from collections import deque

FREE = {"pair": 3, "addr": 20, "device": 3}
BASE_S = 1.0
MAX_WAIT_S = 60.0
WINDOW_S = 900.0


def login_keys(username: str, address: str, device: str | None = None) -> list[str]:
    """The keys a login attempt is counted under: its device's alone when it shows a device
    cookie for ``username`` (``device``, the cookie's nonce), else its user and address pair
    and its address."""
    if device is not None:
        return [f"device:{device}"]
    return [f"pair:{username.lower()}|{address}", f"addr:{address}"]


class LoginThrottle:
    def __init__(
        self,
        free: dict[str, int] | None = None,
        base_s: float = BASE_S,
        max_wait_s: float = MAX_WAIT_S,
        window_s: float = WINDOW_S,
    ) -> None:
        self.free = FREE | (free or {})  # (a kind not given keeps its default)
        self.base_s, self.max_wait_s, self.window_s = base_s, max_wait_s, window_s
        self._failures: dict[str, deque[float]] = {}
        self._lock = threading.Lock()

    def _recent(self, key: str, now: float) -> deque[float]:
        q = self._failures.setdefault(key, deque())
        while q and now - q[0] > self.window_s:
            q.popleft()
        return q

    def retry_after_s(self, keys: list[str], now: float | None = None) -> float:
        """0 when a login may be tried now; else seconds until it may."""
        now = time.monotonic() if now is None else now
        with self._lock:
            return self._wait(keys, now)

    def _wait(self, keys: list[str], now: float) -> float:
        wait = 0.0
        for k in keys:
            q = self._recent(k, now)
            over = len(q) - self.free[k.split(":", 1)[0]]
            if over >= 0:
                backoff = min(self.base_s * 2.0**over, self.max_wait_s)
                wait = max(wait, backoff - (now - q[-1]))
        return wait

    def failed(self, keys: list[str], now: float | None = None) -> None:
        now = time.monotonic() if now is None else now
        with self._lock:
            for k in keys:
                self._recent(k, now).append(now)
            if len(self._failures) > 100_000:  # a flood of names: forget the oldest
                for k in list(self._failures)[:50_000]:
                    del self._failures[k]

    def attempt(self, keys: list[str], now: float | None = None) -> float:
        """Atomically: the wait (as :meth:`retry_after_s`), or 0 with the attempt counted as a
        failure until :meth:`succeeded` takes it back. So a burst of parallel guesses is counted
        before any of them is checked, not after."""
        now = time.monotonic() if now is None else now
        with self._lock:
            wait = self._wait(keys, now)
            if wait <= 0:
                for k in keys:
                    self._recent(k, now).append(now)
            return wait

    def succeeded(self, keys: list[str]) -> None:
        """A login that held: its user and address pair (or its device) is forgotten, and the
        address's count loses this attempt."""
        with self._lock:
            for k in keys:
                if k.startswith(("pair:", "device:")):
                    self._failures.pop(k, None)
                elif self._failures.get(k):
                    self._failures[k].pop()
