"""Thread lanes: blocking work that must not queue behind other blocking work.

FastAPI runs every plain ``def`` route on one shared pool (40 threads). The e-stop must never
wait for a free thread there (a burst of uploads or logins can hold all 40), so it has a lane of
its own: ``await in_lane("estop", fn, *args)`` runs ``fn`` on a thread of that lane; the lane's
threads serve nothing else. One limiter per lane and per event loop (tests run an app on several).
"""

from __future__ import annotations

import asyncio
import functools
import weakref
from collections.abc import Callable
from typing import Any, TypeVar

from anyio import CapacityLimiter, to_thread

T = TypeVar("T")

LANES = {"estop": 8, "login": 2}
"""Threads per lane: e-stops from a few consoles at once; password checks (argon2, 64 MiB each)."""

_limiters: weakref.WeakKeyDictionary[asyncio.AbstractEventLoop, dict[str, CapacityLimiter]] = (
    weakref.WeakKeyDictionary()
)


def _limiter(lane: str) -> CapacityLimiter:
    per_loop = _limiters.setdefault(asyncio.get_running_loop(), {})
    if lane not in per_loop:
        per_loop[lane] = CapacityLimiter(LANES[lane])
    return per_loop[lane]


async def in_lane(lane: str, fn: Callable[..., T], *args: Any, **kwargs: Any) -> T:
    return await to_thread.run_sync(functools.partial(fn, *args, **kwargs), limiter=_limiter(lane))
