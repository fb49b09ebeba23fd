"""Login throttling: after 5 failed logins within 5 minutes for one user name, or 30 from one
address (a control room shares one), further attempts for it are refused (429, ``Retry-After``)
until the window has passed. Keys are ``user:<name>`` and ``addr:<ip>``. In memory, per server
process: a restart forgets, which a guesser cannot trigger."""

from __future__ import annotations

import threading
import time
from collections import deque

MAX_FAILURES = {"user": 5, "addr": 30}
WINDOW_S = 300.0


class LoginThrottle:
    def __init__(
        self, max_failures: dict[str, int] | None = None, window_s: float = WINDOW_S
    ) -> None:
        self.max_failures, self.window_s = max_failures or dict(MAX_FAILURES), window_s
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
            wait = 0.0
            for k in keys:
                q = self._recent(k, now)
                if len(q) >= self.max_failures[k.split(":", 1)[0]]:
                    wait = max(wait, self.window_s - (now - q[0]))
            return wait

    def failed(self, keys: list[str], now: float | None = None) -> None:
        now = time.monotonic() if now is None else now
        with self._lock:
            for k in keys:
                self._recent(k, now).append(now)
            if len(self._failures) > 100_000:  # a flood of names: forget the oldest
                for k in list(self._failures)[:50_000]:
                    del self._failures[k]

    def succeeded(self, keys: list[str]) -> None:
        with self._lock:
            for k in keys:
                self._failures.pop(k, None)
