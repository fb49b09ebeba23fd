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
from typing import Any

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
RESTART_EVERY_S = 5.0


class Heartbeat:
    """The server's end: the process started with its publishers declared, then :meth:`pulse`
    every period (from the server's thread) and :meth:`close`. Each pulse says what
    ``supervising`` says at that moment (read under the lock that orders the pulses, so a "1"
    read before a stop is never written after its "0"). A pulse the pipe cannot take at once (a
    process that stopped reading) is dropped, never waited for. A process that ended on its own
    (killed, out of memory) is started again at the next pulse, at most every
    :data:`RESTART_EVERY_S`; meanwhile the rigs pause, as without a supervisor."""

    def __init__(
        self,
        rig_ids: tuple[str, ...],
        config: ZenohConfig,
        period_s: float,
        supervising: threading.Event,
    ) -> None:
        self._lock = threading.Lock()
        self._supervising = supervising
        self._spec = json.dumps(
            {"rig_ids": list(rig_ids), "period_s": period_s, "config": dataclasses.asdict(config)}
        ).encode()
        self._closed = False
        self._tried_s = time.monotonic()
        self.restarts = 0
        self.proc = self._start()

    def _start(self) -> subprocess.Popen[bytes]:
        # none of the server's own settings (its secret key, a database URL with a password):
        # the process gets its Zenoh credentials, and only those, on its stdin
        env = {k: v for k, v in os.environ.items() if not k.startswith("JUMBO_")}
        proc = subprocess.Popen(
            [sys.executable, "-m", "server.heartbeat"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            env=env,
            start_new_session=True,  # a Ctrl-C is for the server, which then closes the pipe
        )
        assert proc.stdin is not None and proc.stdout is not None
        said = b""
        try:
            proc.stdin.write(self._spec + b"\n")
            proc.stdin.flush()
            ready, _, _ = select.select([proc.stdout], [], [], START_TIMEOUT_S)
            said = proc.stdout.readline() if ready else b""
        except OSError:
            pass
        finally:
            proc.stdout.close()  # nothing more comes on it
        if said.strip() != b"ready":
            proc.kill()
            proc.wait(5)
            proc.stdin.close()
            raise RuntimeError(
                f"the supervision heartbeat process did not start (said {said!r}, exit code "
                f"{proc.returncode})"
            )
        os.set_blocking(proc.stdin.fileno(), False)
        return proc

    def pulse(self) -> None:
        with self._lock:
            if self._closed:
                return
            if self.proc.poll() is not None and not self._restart():
                return
            assert self.proc.stdin is not None
            word = b"1" if self._supervising.is_set() else b"0"
            # full (it stopped reading) or gone (it ended): this pulse is dropped
            with contextlib.suppress(BlockingIOError, BrokenPipeError, OSError):
                os.write(self.proc.stdin.fileno(), word)

    def _restart(self) -> bool:
        now = time.monotonic()
        if now - self._tried_s < RESTART_EVERY_S:
            return False
        self._tried_s = now
        log.error(
            "the supervision heartbeat process ended (exit %s): starting it again",
            self.proc.returncode,
        )
        if self.proc.stdin is not None:
            with contextlib.suppress(OSError):
                self.proc.stdin.close()
        try:
            self.proc = self._start()
        except (OSError, RuntimeError) as exc:
            log.error("%s", exc)
            return False
        self.restarts += 1
        return True

    def close(self, timeout_s: float = 5.0) -> None:
        """The pipe closed (the process sees the end of file and ends), then waited for."""
        self._closed = True  # no restart from here on, even by a pulse already under way
        with self._lock:
            if self.proc.stdin is not None:
                with contextlib.suppress(OSError):
                    self.proc.stdin.close()
        try:
            self.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(timeout_s)


def _read_spec() -> tuple[tuple[str, ...], float, ZenohConfig]:
    """The spec's one line, read a byte at a time from the file descriptor: a buffered
    ``sys.stdin`` would swallow the pulses that follow it into a buffer ``beat``'s reads of fd 0
    never see."""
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
