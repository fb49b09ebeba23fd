"""Parsing of uploaded files in worker processes, not in the server's.

A plan file of 8 MiB is seconds of pure-Python parsing that holds the GIL; in the server process
it would slow every other thread, the e-stop's among them (measured: e-stops answered in up to
0.65 s beside 4 uploading threads). Here the server's thread only waits on a future (the GIL
free) while a worker process parses; what comes back is the validated model, or the
:class:`~controller.errors.InputError` naming every problem. Workers are spawned (never forked:
the server has Zenoh's threads), ``WORKERS`` of them, on first use, at nice ``PARSER_NICE``.
"""

from __future__ import annotations

import contextlib
import json
import multiprocessing
import os
import signal
import threading
import time
from collections.abc import Callable
from concurrent.futures import CancelledError, ProcessPoolExecutor
from concurrent.futures import TimeoutError as FuturesTimeout
from concurrent.futures.process import BrokenProcessPool
from typing import Any, TypeVar

import numpy as np

from controller.errors import InputError, JumboError, Problem
from controller.facescan import HoleAxis, parse_scan, scan_fields, within_reach
from controller.plans import Plan, dump_plan, parse_plan
from controller.plans.asdrilled import (
    AsDrilled,
    parse_as_drilled_csv,
    parse_as_drilled_iredes,
    parse_as_drilled_json,
)
from controller.plans.formats import Format, guess_format
from controller.rig_model import RigModel
from controller.survey import Survey, parse_survey, register

T = TypeVar("T")
STOPPING = "the server is stopping: refused, nothing was stored; send it again once it is back"
AGAIN = "the parsers were made again twice while this file waited (other files' faults): nothing was stored; try again"
WORKERS = 2

_pool: ProcessPoolExecutor | None = None
_lock = threading.Lock()
_generation = 0
"""Counts :func:`close`: a parse begun before the last one is refused, never tried again."""
_servers = 0
"""Servers (app lifespans) running in this process (:func:`opened`, :func:`closed`)."""


PARSER_NICE = 10


def _niced(server_pid: int) -> None:
    """A worker parses at nice ``PARSER_NICE``: the e-stop and the rig get the CPU first. It
    ends when the server does: a worker holds both ends of its task queue, so a server killed
    with SIGKILL left its idle workers waiting for good (and multiprocessing's resource tracker
    with them, 170 MB in all). A thread looks for a new parent every second. A Ctrl-C is the
    server's to handle (it shuts the pool down): the worker ignores it, as the heartbeat does,
    instead of printing a KeyboardInterrupt traceback on its way out."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    with contextlib.suppress(OSError):
        os.nice(PARSER_NICE)
    threading.Thread(
        target=_exit_when_orphaned, args=(server_pid,), name="orphan-watch", daemon=True
    ).start()


def _exit_when_orphaned(server_pid: int) -> None:
    while os.getppid() == server_pid:
        time.sleep(1.0)
    os._exit(0)


class _Stopped(Exception):  # noqa: N818 (not an error: the server's stop)
    """:func:`close` came after the parse began."""


def _fresh_pool(begun: int, broken: ProcessPoolExecutor | None = None) -> ProcessPoolExecutor:
    """The pool, made on first use, and made again if ``broken`` is still the current one;
    :class:`_Stopped` if :func:`close` came since the generation ``begun`` (no pool is made
    after the stop)."""
    global _pool
    with _lock:
        if _generation != begun:
            raise _Stopped
        if _pool is None or _pool is broken:
            if broken is not None:
                broken.shutdown(wait=False, cancel_futures=True)
            _pool = ProcessPoolExecutor(
                WORKERS,
                mp_context=multiprocessing.get_context("spawn"),
                initializer=_niced,
                initargs=(os.getpid(),),  # not the worker's getppid(): it may be init already
            )
        return _pool


def opened() -> None:
    """A server (an app's lifespan) begins: :func:`closed` stops the workers only once every
    server of this process has ended (the tests run several)."""
    global _servers
    with _lock:
        _servers += 1


def closed() -> None:
    """A server ends; the last one stops the workers (:func:`close`), in the same step as it
    counts itself out (a server opened meanwhile keeps its parses)."""
    global _servers
    with _lock:
        _servers = max(_servers - 1, 0)
        pool = _stop_locked() if _servers == 0 else None
    _end(pool)


def close() -> None:
    """The server is stopping: every worker is killed now, a parse still running among them
    (a hostile file can take up to :data:`PARSE_TIMEOUT_S`), and the uploads begun before are
    refused, nothing stored, instead of holding the server's exit until they end."""
    with _lock:
        pool = _stop_locked()
    _end(pool)


def _stop_locked() -> ProcessPoolExecutor | None:
    """Under ``_lock``: a new generation, and the pool taken away (returned)."""
    global _generation, _pool
    _generation += 1
    pool, _pool = _pool, None
    return pool


def _end(pool: ProcessPoolExecutor | None) -> None:
    if pool is not None:
        _kill_workers(pool)
        pool.shutdown(wait=False, cancel_futures=True)


PARSE_TIMEOUT_S = 60.0
"""A parse that takes longer is refused and its worker killed: the biggest accepted file (8 MiB)
parses in a few seconds here, so only a decoder stuck on a hostile file gets near it."""


def _kill_workers(pool: ProcessPoolExecutor) -> None:
    """SIGKILL every worker of ``pool`` (a stuck parse never returns; Python 3.11's pool has no
    public way to end a running task), so it breaks and is made again."""
    for proc in list((getattr(pool, "_processes", None) or {}).values()):  # None: shut down
        with contextlib.suppress(OSError, ValueError):
            proc.kill()


def run(
    fn: Callable[..., T], *args: Any, source: str = "upload", timeout_s: float | None = None
) -> T:
    """``fn(*args)`` in a worker process; blocks the calling thread (not the GIL) until done.
    A worker that died (killed, out of memory) breaks the pool: it is made again and the work
    tried once more (it may have been another upload's fault), so one bad upload never stops
    every later one; if it dies again on this one, the file is refused (``InputError``). A
    parse still running ``timeout_s`` (default :data:`PARSE_TIMEOUT_S`) after a worker took it
    (time queued behind other uploads does not count) is refused, and the workers are killed
    and made again (other parses running then fail once and are retried, as after a death)."""
    limit = PARSE_TIMEOUT_S if timeout_s is None else timeout_s
    stopping = InputError(source, [Problem(None, "(file)", STOPPING)])
    begun = _generation
    for attempt in (1, 2):
        try:
            pool = _fresh_pool(begun)
        except _Stopped:
            raise stopping from None
        try:
            future = pool.submit(fn, *args)
        except RuntimeError:  # broken (BrokenProcessPool), or shut down since: close(), or
            if _generation != begun:  # replaced by another parse's timeout
                raise stopping from None
            with contextlib.suppress(_Stopped):
                _fresh_pool(begun, pool)
            if attempt == 2:
                raise InputError(source, [Problem(None, "(file)", AGAIN)]) from None
            continue
        try:
            while not (future.running() or future.done()):  # queued behind others: not yet timed
                time.sleep(0.01)
            return future.result(timeout=limit)
        except CancelledError:  # queued in a pool replaced (another parse's timeout) or stopped
            if _generation != begun:
                raise stopping from None
            if attempt == 2:
                raise InputError(source, [Problem(None, "(file)", AGAIN)]) from None
        except FuturesTimeout:
            _kill_workers(pool)
            with contextlib.suppress(_Stopped):
                _fresh_pool(begun, pool)
            why = f"parsing took longer than {limit:g} s: refused, nothing was stored"
            raise InputError(source, [Problem(None, "(file)", why)]) from None
        except BrokenProcessPool:
            if _generation != begun:  # its workers killed by close()
                raise stopping from None
            with contextlib.suppress(_Stopped):
                _fresh_pool(begun, pool)
            if attempt == 2:
                why = (
                    "the parser's process died twice while parsing this file (out of memory, or "
                    "killed with a stuck parse beside it): nothing was stored; try again"
                )
                raise InputError(source, [Problem(None, "(file)", why)]) from None
    raise AssertionError("unreachable")


def plan_upload(raw: bytes, name: str) -> tuple[Format, Plan, dict[str, Any]]:
    """In a worker: the file's format, the validated plan, and the plan as the JSON document
    the database keeps."""
    fmt = guess_format(name, raw)
    plan = parse_plan(raw, name, fmt)
    return fmt, plan, json.loads(dump_plan(plan, "json"))


def survey_upload(raw: bytes, rig: RigModel) -> tuple[Survey, dict[str, Any]]:
    """In a worker: the validated survey and its registration (as JSON)."""
    survey = parse_survey(raw, "survey")
    return survey, register(survey, rig, "survey").to_json()


def face_scan_upload(
    raw: bytes, name: str, T_rig_scan: list[list[float]] | None, holes: list[HoleAxis]
) -> tuple[int, dict[str, dict[str, float | None]]]:
    """In a worker: a face scan's points (brought into the rig frame by ``T_rig_scan`` when it is
    in the scanner's) and what they say on each hole's axis; ``InputError`` naming the file."""
    try:
        points = parse_scan(raw, name)
        if T_rig_scan is not None:  # and still within reach in the rig's frame
            T = np.asarray(T_rig_scan, dtype=np.float64)
            with np.errstate(over="ignore", invalid="ignore"):
                points = within_reach(points @ T[:3, :3].T + T[:3, 3], f"{name} in the rig's frame")
    except JumboError as exc:
        raise InputError(
            name, [Problem(None, "(file)", str(exc).removeprefix(f"{name}: "))]
        ) from None
    return len(points), scan_fields(points, holes)


def as_drilled_upload(raw: bytes, name: str) -> AsDrilled:
    """In a worker: the as-drilled survey, in the format its first byte says."""
    head = raw.lstrip()[:1]
    reader = (
        parse_as_drilled_json
        if head in (b"{", b"[")
        else parse_as_drilled_iredes
        if head == b"<"
        else parse_as_drilled_csv
    )
    return reader(raw, name)
