"""``make test``'s pytest: two sessions side by side.

- The tests marked ``realtime`` (a whole rig as processes, at real time), one at a time, in one
  session. Its output goes to ``var/test-realtime.log`` and is printed once both are done.
- Every other test on two workers (``-n 2``) in the other, at niceness 10, so that the rig's
  threads that are not SCHED_FIFO (the server's supervision heartbeat, Zenoh's runtime,
  Chromium) get the CPU they need beside the CPU-bound tests.

Neither waits for the other. (One session with a lock, ``tests/conftest.py``, left a worker
idle while the other held it.) The exit status is the others' if they failed, else the realtime
session's.

Ctrl-C reaches both sessions: they are in this process's group, and their SIGINT is set back to
its default before they start, so that Python turns it into KeyboardInterrupt (a shell starts a
background job with SIGINT ignored, and a child inherits that). SIGTERM or SIGHUP sent here is
passed on to them as SIGINT. Either way their fixtures stop the rigs they started. Arguments are given to
both sessions (``python tests/run.py -x``)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path
from types import FrameType

LOG = Path("var/test-realtime.log")
OTHERS_NICE = 10


def main(args: list[str]) -> int:
    signal.signal(signal.SIGINT, signal.default_int_handler)  # here too: _wait waits on
    LOG.parent.mkdir(exist_ok=True)
    pytest = [sys.executable, "-m", "pytest"]
    with LOG.open("wb") as log:
        realtime = subprocess.Popen(
            [*pytest, "-m", "realtime", "-p", "no:cacheprovider", "--durations=10", *args],
            stdout=log,
            stderr=subprocess.STDOUT,
            preexec_fn=lambda: _interruptible(0),
        )
        others = subprocess.Popen(
            [*pytest, "-n", "2", "-m", "not realtime", "--durations=30", *args],
            preexec_fn=lambda: _interruptible(OTHERS_NICE),
        )
        sessions = (others, realtime)

        def pass_on(signum: int, frame: FrameType | None) -> None:
            for s in sessions:
                if s.poll() is None:
                    s.send_signal(signal.SIGINT)

        for sig in (signal.SIGTERM, signal.SIGHUP):
            signal.signal(sig, pass_on)
        codes = [_wait(s) for s in sessions]
    print("===== the realtime tests, one at a time beside the others", f"({LOG})", flush=True)
    sys.stdout.write(LOG.read_text(errors="replace"))
    print(f"===== pytest: exit status {codes[0]} for the others, {codes[1]} for the realtime tests")
    return next((c for c in codes if c != 0), 0)


def _interruptible(nice: int) -> None:
    """In the child, before its exec: SIGINT at its default, and the niceness raised."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    os.nice(nice)


def _wait(session: subprocess.Popen[bytes]) -> int:
    """The session's exit status; a Ctrl-C here (the session has it too) waits on."""
    while True:
        try:
            return session.wait()
        except KeyboardInterrupt:
            continue


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
