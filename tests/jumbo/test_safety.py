"""Safety, each on a real CAN bus: e-stop, lost feedback, a stuck machine heartbeat, a joint out of
range, manual mode, frozen sensors and a stuck valve all stop the boom, and when."""

from __future__ import annotations

import re

import can
import pytest

from controller.rig_model import load_rig
from controller.sequencer import Phase
from jumbo.localround import LocalRound
from tests.conftest import short_plan

RIG = load_rig()
CYCLE = 1.0 / RIG.control.rate_hz
TIMEOUT = RIG.control.feedback_timeout_s


@pytest.fixture
def moving() -> LocalRound:  # type: ignore[misc]
    lr = LocalRound(RIG, short_plan(1), "smooth", 2)
    lr.run_for(0.2)
    lr.start()
    lr.run_for(1.5)
    assert lr.loop.seq.phase == Phase.MOVE
    assert any(v != 0 for v in lr.loop.last_outputs.valves[:6])
    yield lr
    lr.close()


def _stopped(lr: LocalRound) -> bool:
    o = lr.loop.last_outputs
    return o.valves == [0] * 8 and not (o.percussion or o.rotation or o.flushing)


def test_machine_estop_stops_every_valve_in_the_cycle_it_is_seen(moving: LocalRound) -> None:
    moving.sim.faults.estop = True
    moving.step()  # the machine sends estop=1; the controller reads it in this same cycle
    assert moving.loop.seq.phase == Phase.ESTOP and _stopped(moving)
    assert moving.loop.seq.fault_reason == "machine e-stop"


def test_lost_feedback_is_a_fault_within_the_timeout(moving: LocalRound) -> None:
    t_last = moving.t_s
    moving.sim.faults.silent = True
    while moving.loop.seq.phase == Phase.MOVE:
        moving.step()
        assert moving.t_s - t_last < TIMEOUT + 3 * CYCLE
    assert moving.loop.seq.phase == Phase.FAULT and _stopped(moving)
    assert TIMEOUT <= moving.t_s - t_last <= TIMEOUT + 2 * CYCLE
    assert "lost CAN feedback: no JointPosBoom" in moving.loop.seq.fault_reason


def test_machine_alive_counter_stuck_is_a_fault(moving: LocalRound) -> None:
    t0 = moving.t_s
    moving.sim.faults.heartbeat_stopped = True
    while moving.loop.seq.phase == Phase.MOVE:
        moving.step()
        assert moving.t_s - t0 < TIMEOUT + 3 * CYCLE
    assert "alive counter stuck" in moving.loop.seq.fault_reason and _stopped(moving)


def test_joint_out_of_range_stops(moving: LocalRound) -> None:
    moving.sim.q[0] = 0.75  # past boom_slew's +0.70 rad
    moving.step()
    assert moving.loop.seq.phase == Phase.FAULT and _stopped(moving)
    assert re.match(
        r"boom_slew at 0\.7\d* is outside its range -0\.7\.\.0\.7$", moving.loop.seq.fault_reason
    )


def test_frozen_sensors_are_caught_by_the_monitor(moving: LocalRound) -> None:
    moving.sim.faults.frozen_sensors = True
    moving.run_for(0.5)
    assert moving.loop.seq.phase == Phase.FAULT and _stopped(moving)
    assert "frozen sensor" in moving.loop.seq.fault_reason
    assert not moving.loop.last_outputs.motion_enable


def test_stuck_valve_is_caught_by_the_monitor(moving: LocalRound) -> None:
    moving.sim.faults.stuck_valves[0] = 9000.0
    moving.run_for(1.0)
    assert moving.loop.seq.phase == Phase.FAULT and _stopped(moving)
    reason = moving.loop.seq.fault_reason
    assert "boom_slew" in reason or "feeder front" in reason, reason


def test_manual_mode_gets_no_valve_commands(moving: LocalRound) -> None:
    spy = can.Bus(interface="virtual", channel=moving.channel)
    try:
        moving.sim.faults.manual = True
        moving.step()  # the controller sees manual now; from the next cycle it sends no valves
        while spy.recv(timeout=0) is not None:
            pass
        moving.run_for(1.0)
        names = []
        while (m := spy.recv(timeout=0)) is not None:
            names.append(m.arbitration_id)
        assert 0x100 not in names and 0x101 not in names and 0x102 not in names
        assert names.count(0x103) >= 99  # the heartbeat goes on
        assert moving.loop.seq.phase == Phase.PAUSED
        assert moving.loop.seq.fault_reason == "machine switched to manual"
    finally:
        spy.shutdown()
