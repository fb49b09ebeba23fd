"""``controller/rt_priority.py``: the calling thread and the threads it starts later, not the ones
that were there before (the Zenoh runtime's), and a clear line either way. Each case runs in a
child process so the test runner itself never becomes real-time."""

from __future__ import annotations

import subprocess
import sys

import pytest

from controller.rt_priority import request_realtime
from tests.server_fixtures import ROOT

PROBE = """
import os, threading
from controller.rt_priority import request_realtime
go = threading.Event()
t = threading.Thread(target=go.wait); t.start()          # a thread that exists before the call
msg = request_realtime({priority})
late = threading.Thread(target=go.wait); late.start()    # and one started after it
pol = lambda x: (os.sched_getscheduler(x), os.sched_getparam(x).sched_priority)
print(msg)
print([pol(0), pol(t.native_id), pol(late.native_id)])
go.set()
"""


def _probe(priority: int) -> tuple[str, str]:
    out = subprocess.run(
        [sys.executable, "-c", PROBE.format(priority=priority)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.splitlines()
    return out[0], out[1]


def test_the_loop_thread_and_its_later_threads_get_fifo() -> None:
    import os

    msg, policies = _probe(7)
    normal, fifo = (os.SCHED_OTHER, 0), (os.SCHED_FIFO, 7)
    if msg.startswith("SCHED_FIFO"):
        assert msg == "SCHED_FIFO priority 7 for the loop thread"
        assert policies == str([fifo, normal, fifo])
    else:  # a machine without CAP_SYS_NICE: it says so, and nothing changed
        assert msg.startswith("warning: real-time scheduling refused"), msg
        assert policies == str([normal, normal, normal])


def test_priority_zero_leaves_scheduling_alone() -> None:
    import os

    msg, policies = _probe(0)
    assert msg.startswith("real-time scheduling off")
    assert policies == str([(os.SCHED_OTHER, 0)] * 3)


@pytest.mark.parametrize("priority", [-1, 100])
def test_a_priority_outside_1_99_is_refused(priority: int) -> None:
    with pytest.raises(ValueError, match=r"expected 0 \(off\) or 1\.\.99"):
        request_realtime(priority)
