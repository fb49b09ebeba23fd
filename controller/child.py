"""A process started by a parent (``jumbo up``, ``jumbo round``) ends when that parent ends.

The parent puts its pid in ``JUMBO_PARENT_PID``; the child calls :func:`die_with_parent` first
thing. On Linux the kernel then sends it SIGTERM when the parent dies (``PR_SET_PDEATHSIG``), so
a parent killed with SIGKILL leaves no orphan holding the CAN hub or the rig. (The kernel sends
it when the *thread* that started the child ends: start children from a thread that lives as
long as they should.)
"""

from __future__ import annotations

import os
import signal
import sys

PARENT_ENV = "JUMBO_PARENT_PID"


def die_with_parent() -> None:
    """Ask the kernel for SIGTERM when the parent dies, and leave at once if it already has (it
    died between fork and this call). Does nothing when no parent set ``JUMBO_PARENT_PID``."""
    parent = os.environ.get(PARENT_ENV)
    if not parent or not sys.platform.startswith("linux"):
        return
    import ctypes

    pr_set_pdeathsig = 1
    ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, signal.SIGTERM)
    if os.getppid() != int(parent):
        sys.exit("jumbo: the parent process is gone")
