"""Real-time scheduling for the rig-side loops: the controller's and, in simulation, those of
the machine it stands for (the simulated rig and its CAN hub).

A control loop that shares its CPU with a browser, a compiler or a test run must not wait behind
them: its feedback timeout (100 ms) would turn the wait into a fault stop. Like ros2_control's
controller manager, the loop's thread asks the kernel for ``SCHED_FIFO`` at a fixed priority once
its start-up is done (imports, warm-up, building the face: a busy FIFO thread would starve every
other FIFO thread on its core), and threads it starts later inherit it. The other threads (the
Zenoh runtime, which also runs a reachability check) keep normal priority. Where the kernel
refuses (no ``CAP_SYS_NICE``, ``RLIMIT_RTPRIO`` 0) the loop runs on at normal priority and says
so. The kernel's RT throttling (``/proc/sys/kernel/sched_rt_runtime_us``, 95 % of each second by
default) keeps a runaway loop from locking the machine.
"""

from __future__ import annotations

import os
import sys

DEFAULT_PRIORITY = 50
"""ros2_control's default for its control thread (on PREEMPT_RT the kernel's IRQ threads run at
50 too, which a 100 Hz loop does not mind)."""


def request_realtime(priority: int) -> str:
    """Put the calling thread on ``SCHED_FIFO`` at ``priority`` (1–99; 0 = leave the scheduling
    alone). Returns one line for the log: what was done, or why not."""
    if priority == 0:
        return "real-time scheduling off (priority 0): normal priority"
    if not 1 <= priority <= 99:
        raise ValueError(f"real-time priority {priority}: expected 0 (off) or 1..99")
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError as exc:
        return (
            f"warning: real-time scheduling refused ({exc.strerror}): normal priority, so a "
            "busy CPU can delay the loop past its feedback timeout (grant CAP_SYS_NICE or "
            "RLIMIT_RTPRIO)"
        )
    return f"SCHED_FIFO priority {priority} for the loop thread"


def enter_realtime(who: str, priority: int) -> None:
    """:func:`request_realtime`, and the line to stderr (the process's log) as ``jumbo WHO: ...``."""
    print(f"jumbo {who}: {request_realtime(priority)}", file=sys.stderr, flush=True)
