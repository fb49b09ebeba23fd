"""The last resort of ``jumbo round``'s Ctrl-C: a stop that hangs still ends, its children
killed, the process exiting 130, and the stacks of every thread in its stderr (where it hung).

Run in a process of its own: it ends with ``os._exit``."""

from __future__ import annotations

import subprocess
import sys
import textwrap
import time

from tests.conftest import ROOT, alive

HUNG = textwrap.dedent(
    """
    import os, signal, subprocess, sys, threading, time
    from jumbo.processes import exit_unless_stopped_within
    child = subprocess.Popen(["sleep", "60"], start_new_session=True)
    print(child.pid, flush=True)
    exit_unless_stopped_within(1.0, 130, "jumbo round", lambda: os.killpg(child.pid, signal.SIGKILL))
    threading.Event().wait()  # a stop that never ends
    """
)


def test_a_stop_that_hangs_exits_130_within_its_time_children_killed_stacks_shown() -> None:
    t0 = time.monotonic()
    proc = subprocess.Popen(
        [sys.executable, "-c", HUNG],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    out, err = proc.communicate(timeout=30)
    took_s = time.monotonic() - t0
    assert proc.returncode == 130, err
    assert "jumbo round: the orderly stop took over 1 s: every process killed" in err
    assert "Thread 0x" in err and "in wait" in err, err  # where the main thread hung
    deadline = time.monotonic() + 5
    while alive(int(out.split()[0])):
        assert time.monotonic() < deadline, "the child was not killed"
        time.sleep(0.05)
    assert took_s < 20, took_s


def test_a_stop_that_ends_in_time_exits_as_it_would_have() -> None:
    code = "from jumbo.processes import exit_unless_stopped_within\n" + (
        "exit_unless_stopped_within(5.0, 130, 'jumbo round', lambda: None)\nraise SystemExit(3)"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=30
    )
    assert proc.returncode == 3 and "orderly stop took over" not in proc.stderr, proc.stderr
