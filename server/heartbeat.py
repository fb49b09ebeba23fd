"""The supervision heartbeat from a process of its own: ``python -m server.heartbeat``.

The rigs pause 0.5 s after their supervisor's last heartbeat. Sent by a thread of the server,
the beat waits for the server's GIL, and on a loaded machine that thread was measured held
0.25-0.31 s at a time mid-round (the GIL's holder descheduled), half again and it pauses a
round. This process has its own GIL and its own Zenoh session, and does nothing else.

The server (:class:`Heartbeat`) starts it and talks to it on its stdin, one byte a message:

- the first line: JSON ``{"rig_ids": [...], "period_s": ..., "config": {ZenohConfig fields}}``;
- ``1``: the server supervises; ``0``: it does not (the beat stops at the next period).

The process beats every ``period_s`` while the server's last byte was ``1`` and came within
:data:`PULSE_TOLERANCE_S` (a server wedged that long lets its rigs pause, as it should; one
merely slow does not). End of file, when the server closes its end or dies (the kernel closes
it, a SIGKILL included), ends the process at once. It writes ``ready`` on stdout once its
publishers are declared.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import logging
import math
import os
import select
import signal
import subprocess
import sys
import threading
import time
from typing import IO, Any

from controller import wire
from controller.link import ZenohConfig, open_session, rig_key
from controller.rt_priority import request_realtime

log = logging.getLogger("jumbo.server")

PULSE_TOLERANCE_S = 2.0
"""How long the beat goes on after the server last said it supervises."""
HEARTBEAT_SEND_LATE_S = 0.2
"""A heartbeat (or the server's pulse) this late is logged (the rigs pause at 0.5 s)."""
HEARTBEAT_PRIORITY = 40
"""SCHED_FIFO priority asked for (below the rig-side loops' 50, :mod:`controller.rt_priority`);
refused without CAP_SYS_NICE, it then runs at normal priority."""
START_TIMEOUT_S = 30.0


class Heartbeat:
    """The server's end: the process started with its publishers declared, then :meth:`pulse`
    every period (from the server's thread) and :meth:`close`."""

    def __init__(self, rig_ids: tuple[str, ...], config: ZenohConfig, period_s: float) -> None:
        self._lock = threading.Lock()
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "server.heartbeat"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            start_new_session=True,  # a Ctrl-C is for the server, which then closes the pipe
        )
        assert self.proc.stdin is not None and self.proc.stdout is not None
        self._pipe: IO[bytes] = self.proc.stdin
        spec = {
            "rig_ids": list(rig_ids),
            "period_s": period_s,
            "config": dataclasses.asdict(config),
        }
        self._pipe.write(json.dumps(spec).encode() + b"\n")
        self._pipe.flush()
        ready, _, _ = select.select([self.proc.stdout], [], [], START_TIMEOUT_S)
        said = self.proc.stdout.readline() if ready else b""
        if said.strip() != b"ready":
            self.proc.kill()
            self.proc.wait(5)
            raise RuntimeError(
                f"the supervision heartbeat process did not start (said {said!r}, exit code "
                f"{self.proc.returncode})"
            )

    def pulse(self, supervising: bool) -> None:
        with self._lock:
            if self._pipe.closed:
                return
            try:
                self._pipe.write(b"1" if supervising else b"0")
                self._pipe.flush()
            except (BrokenPipeError, ValueError):  # it ended: the rigs then pause, as they must
                log.error("the supervision heartbeat process ended (exit %s)", self.proc.poll())

    def close(self, timeout_s: float = 5.0) -> None:
        """The pipe closed (the process sees the end of file and ends), then waited for."""
        with self._lock:
            if not self._pipe.closed:
                with contextlib.suppress(BrokenPipeError):
                    self._pipe.close()
        try:
            self.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(timeout_s)
        if self.proc.stdout is not None:
            self.proc.stdout.close()


def _read_spec() -> tuple[tuple[str, ...], float, ZenohConfig]:
    line = b""
    while not line.endswith(b"\n"):
        chunk = os.read(0, 1)
        if not chunk:
            sys.exit(0)  # the server ended before it told us anything
        line += chunk
    spec = json.loads(line)
    fields: dict[str, Any] = {
        k: tuple(v) if isinstance(v, list) else v for k, v in dict(spec["config"]).items()
    }
    return tuple(spec["rig_ids"]), float(spec["period_s"]), ZenohConfig(**fields)


def beat(rig_ids: tuple[str, ...], period_s: float, config: ZenohConfig) -> None:
    """The process's loop (see the module's docstring)."""
    realtime = request_realtime(HEARTBEAT_PRIORITY)
    session = open_session(config, "server heartbeat")
    pubs = [session.declare_publisher(rig_key(r, "supervisor")) for r in rig_ids]
    print(f"jumbo server heartbeat: {realtime}", file=sys.stderr, flush=True)
    sys.stdout.write("ready\n")
    sys.stdout.flush()
    on, heard_s, seq, late_logged = False, -math.inf, 0, 0
    due = time.monotonic() + period_s
    try:
        while True:
            ready, _, _ = select.select([0], [], [], max(0.0, due - time.monotonic()))
            if ready:
                said = os.read(0, 64)
                if not said:
                    return  # the server ended: so does its heartbeat
                on, heard_s = said[-1:] == b"1", time.monotonic()
                continue
            now = time.monotonic()
            if now - due > HEARTBEAT_SEND_LATE_S and late_logged < 100:
                late_logged += 1
                print(
                    f"jumbo server heartbeat: {now - due:.2f} s late ({realtime})",
                    file=sys.stderr,
                    flush=True,
                )
            due = max(due, now) + period_s
            if on and now - heard_s <= PULSE_TOLERANCE_S:
                seq += 1
                body = wire.dump(wire.Heartbeat(seq=seq))
                for pub in pubs:
                    pub.put(body)
    finally:
        session.close()


def main() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the server's to handle: it closes the pipe
    rig_ids, period_s, config = _read_spec()
    beat(rig_ids, period_s, config)


if __name__ == "__main__":
    main()
