"""The follow check when the machine's clock stalls and catches up (the simulated rig starved of
CPU for a moment, then stepping its physics back to back; its readings then come in bursts).
A boom that follows its valve exactly must not trip it; a valve stuck open still must.

The machine here is the monitor's own first-order valve model, on the machine's clock. The
monitor measures speeds on that clock (exact), and used to take what the commands asked for
between the *arrivals* of the two readings: during a catch-up the machine covers 30 ms of its
time in 15 ms of the controller's, so the commands seemed to ask for half the motion and a
healthy boom "moved faster than its valve" (CI, twice: 0.173 m/s against 0.049 m/s, 0.093
against 0.037). Now it takes them over the machine's own interval, ending when the newer
reading came; the link-jitter shifts cover when that was. This test failed before the change."""

from __future__ import annotations

import numpy as np
import pytest

from controller.rig_model import load_rig
from controller.sequencer.safety import Demand, SafetyMonitor, StopKind
from tests.conftest import ready_feedback

RIG = load_rig()
SIM_LINK = RIG.model_copy(
    update={
        "safety": RIG.safety.model_copy(update={"link_jitter_s": 0.25, "follow_persist_s": 0.05})
    }
)
DT = 1.0 / RIG.control.rate_hz
AXIS = RIG.joint_names.index("boom_telescope")


def _lag_s(t_s: float, held_s: float) -> float:
    """How far the machine's clock is behind the controller's: every 0.5 s the machine stalls
    for ``held_s`` (its clock stands), then catches up at twice the speed."""
    u = t_s % 0.5
    if u < held_s:
        return u
    return max(0.0, held_s - (u - held_s) / 2.0)


def _run(held_s: float, stuck_open: bool, seconds: float = 3.0) -> str | None:
    """The first trip's reason, or ``None``."""
    mon = SafetyMonitor(SIM_LINK)
    valves = [0] * 8
    valves[AXIS] = 5000  # half open
    v_cmd = mon.exp.v_cmd(valves)
    tau = SIM_LINK.safety.valve_lag_s
    n = round(seconds / DT)
    # the machine on its own clock: its valve's speed through the lag; stuck open: full speed
    # from 1 s of its time
    xs = np.zeros((n + 1, 8))
    v = np.zeros(8)
    for k in range(n):
        target = v_cmd.copy()
        if stuck_open and k * DT >= 1.0:
            target[AXIS] = mon.v_full[AXIS]
        v += (target - v) * min(1.0, DT / tau)
        xs[k + 1] = xs[k] + v * DT
    q0 = np.array([0.1, -0.08, 0.9, 0.0, 0.04, -0.06])
    demand = Demand(active=True, moving=False, q_ref_rad=None)
    seen, stamp = -1, 0.0
    for c in range(n):
        t_s = c * DT  # the controller's cycles, on time
        k = round((t_s - _lag_s(t_s, held_s)) / DT - 1e-6)  # the newest machine cycle
        if k > seen:
            seen, stamp = k, t_s  # a new reading, stamped when it came
        x = xs[seen]
        q = q0 + x[:6]
        fb = ready_feedback(
            q=q,
            q7_m=float(x[6]),
            rock_drill_m=float(x[7]),
            sample_t_s=stamp,
            machine_t_s=seen * DT,
            sample_x=np.concatenate([q, x[6:]]),
        )
        trip = mon.check(t_s, fb, demand, supervision_age_s=0.05)
        if trip is not None:
            assert trip.kind == StopKind.FAULT
            return f"{seen * DT:.2f} s: {trip.reason}"
        mon.commanded(t_s, valves)
    return None


@pytest.mark.parametrize("held_s", [0.0, 0.02, 0.05, 0.1])
def test_a_boom_that_follows_its_valve_never_trips_when_the_machine_stalls(held_s: float) -> None:
    assert _run(held_s, stuck_open=False) is None


@pytest.mark.parametrize("held_s", [0.0, 0.05])
def test_a_valve_stuck_open_still_trips_within_a_few_cycles(held_s: float) -> None:
    reason = _run(held_s, stuck_open=True)
    assert reason is not None and "boom_telescope" in reason, reason
    assert float(reason.split(" s:")[0]) < 1.0 + 0.2, reason
