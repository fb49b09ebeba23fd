"""Algorithm 1 against pause, resume, abort and e-stop in every phase, over a real CAN bus.

Each case runs the controller and the simulated rig (python-can virtual channel), waits for the
phase, gives the command, and checks the very next cycle's outputs; after resume the round must
finish with every hole drilled exactly once.
"""

from __future__ import annotations

import pytest

from controller.rig_model import load_rig
from controller.sequencer import ACTIVE, Phase
from jumbo.localround import LocalRound
from tests.conftest import short_plan

RIG = load_rig()
PHASES = [Phase.MOVE, Phase.APPROACH, Phase.COLLAR, Phase.DRILL, Phase.RETRACT_DRILL, Phase.RETRACT]


def _until(lr: LocalRound, cond, limit_s: float = 200.0) -> None:  # type: ignore[no-untyped-def]
    end = lr.t_s + limit_s
    while not cond():
        assert lr.t_s < end, f"timed out in {lr.loop.seq.phase.name}"
        lr.step()


def _to_phase(phase: Phase, paper_faithful: bool = False) -> LocalRound:
    lr = LocalRound(RIG, short_plan(2), "smooth", 3, paper_faithful=paper_faithful)
    lr.run_for(0.2)
    lr.start()
    seq = lr.loop.seq
    # RETRACT lasts long enough to interrupt only before the second hole (the telescope is out).
    want_index = 1 if phase == Phase.RETRACT else 0
    _until(lr, lambda: seq.phase == phase and seq.index == want_index)
    if phase == Phase.MOVE:
        lr.run_for(0.5)  # mid-move, the boom travelling
        assert seq.phase == Phase.MOVE
    return lr


def _assert_stopped(lr: LocalRound) -> None:
    out = lr.loop.last_outputs
    assert out.valves == [0] * 8
    assert not (out.percussion or out.rotation or out.flushing)


def _resumes_in(lr: LocalRound, phase: Phase) -> Phase:
    """The phase a resume goes on in: the stopped one, but an overlapped move stopped with the
    feed out (running out by its reserve) comes back through RETRACT, where the move is planned
    again once the feed is back (controller/sequencer/machine.py ``_do_resume``)."""
    if phase == Phase.MOVE and not lr.loop.seq.paper_faithful:
        assert lr.sim.q[6] > RIG.control.retract_setpoint_m  # out when it stopped
        return Phase.RETRACT
    return phase


def _finish(lr: LocalRound) -> None:
    seq = lr.loop.seq
    _until(lr, lambda: seq.phase in (Phase.DONE, Phase.FAULT, Phase.ABORTED), 400.0)
    assert seq.phase == Phase.DONE, seq.fault_reason
    lr.sim.finish_hole()
    assert seq.drilled == ["1", "2"] and seq.skipped == []
    assert len(lr.sim.drilled) == 2  # no hole drilled twice, none lost


@pytest.mark.parametrize(
    "phase, paper_faithful",
    [(p, False) for p in PHASES] + [(Phase.MOVE, True)],
    ids=[p.name for p in PHASES] + ["MOVE-paper"],
)
def test_pause_then_resume(phase: Phase, paper_faithful: bool) -> None:
    lr = _to_phase(phase, paper_faithful)
    try:
        lr.loop.seq.pause()
        lr.step()
        assert lr.loop.seq.phase == Phase.PAUSED
        _assert_stopped(lr)
        lr.run_for(1.0)
        _assert_stopped(lr)
        lr.loop.seq.resume()
        lr.step()
        assert lr.loop.seq.phase == _resumes_in(lr, phase)
        _finish(lr)
    finally:
        lr.close()


@pytest.mark.parametrize(
    "phase, paper_faithful",
    [(p, False) for p in PHASES] + [(Phase.APPROACH, True), (Phase.DRILL, True)],
    ids=[p.name for p in PHASES] + ["APPROACH-paper", "DRILL-paper"],
)
def test_a_long_stop_then_resume_goes_on_from_where_the_boom_stands(
    phase: Phase, paper_faithful: bool
) -> None:
    """A browser journey found it: paused (or e-stopped) for half a minute, the boom sags on
    its leaking valves (the simulator's 0.3 mrad/s), and the resume faulted at once ("feeder
    front 14.0 cm from the held pose"), again after every reset: only an abort was left. The
    round now goes on, every hole drilled once: a boom that moved while stopped is held where
    it stands, or, before its front met the rock, goes back to its hole by a move planned
    from there; the resume says how far it had moved."""
    lr = _to_phase(phase, paper_faithful)
    try:
        seq = lr.loop.seq
        seq.pause()
        lr.step()
        q0 = lr.sim.q.copy()
        lr.run_for(40.0)
        moved = RIG.feeder_front_m(lr.sim.q[:6], 0.0) - RIG.feeder_front_m(q0[:6], 0.0)
        assert float(abs(moved).max()) > 0.05  # the sag the resume must cope with
        lr.loop.drain_events()
        seq.resume()
        lr.run_for(1.0)
        assert seq.phase in ACTIVE, seq.fault_reason
        [resumed] = [e for e in lr.loop.drain_events() if e.kind == "resumed"]
        assert resumed.data.moved_m is not None and resumed.data.moved_m > 0.05, resumed
        _finish(lr)
    finally:
        lr.close()


@pytest.mark.parametrize("phase", PHASES, ids=lambda p: p.name)
def test_operator_estop_latches_until_reset_then_resume(phase: Phase) -> None:
    lr = _to_phase(phase)
    try:
        lr.loop.seq.estop()
        lr.step()
        assert lr.loop.seq.phase == Phase.ESTOP
        _assert_stopped(lr)
        lr.run_for(0.5)
        lr.loop.seq.resume()  # a resume does not clear an e-stop
        lr.run_for(0.5)
        assert lr.loop.seq.phase == Phase.ESTOP
        _assert_stopped(lr)
        assert lr.loop.seq.reset(machine_estop=False) == ""
        lr.run_for(0.5)  # a reset moves nothing
        assert lr.loop.seq.phase == Phase.PAUSED
        _assert_stopped(lr)
        lr.loop.seq.resume()
        lr.step()
        assert lr.loop.seq.phase == _resumes_in(lr, phase)
        _finish(lr)
    finally:
        lr.close()


@pytest.mark.parametrize("phase", PHASES, ids=lambda p: p.name)
def test_abort(phase: Phase) -> None:
    lr = _to_phase(phase)
    try:
        lr.loop.seq.abort()
        lr.step()
        assert lr.loop.seq.phase == Phase.ABORTED
        _assert_stopped(lr)
        lr.loop.seq.resume()  # an aborted round stays aborted
        lr.run_for(1.0)
        assert lr.loop.seq.phase == Phase.ABORTED
        _assert_stopped(lr)
        kinds = [e.kind for e in lr.loop.drain_events()]
        assert "round_aborted" in kinds
    finally:
        lr.close()


def test_commands_in_idle_and_done_are_harmless() -> None:
    lr = LocalRound(RIG, short_plan(1), "smooth", 3)
    try:
        lr.run_for(0.2)
        seq = lr.loop.seq
        for cmd in (seq.pause, seq.resume, seq.abort):
            cmd()
            lr.step()
            assert seq.phase == Phase.IDLE
        seq.estop()
        lr.step()
        assert seq.phase == Phase.ESTOP  # latched while idle, too
        seq.resume()
        lr.step()
        assert seq.phase == Phase.ESTOP
        assert not seq.can_start
        assert seq.reset(machine_estop=False) == ""
        lr.step()
        assert seq.phase == Phase.IDLE
        lr.start()
        _until(lr, lambda: seq.phase == Phase.DONE, 200)
        seq.pause()
        lr.step()
        assert seq.phase == Phase.DONE
        with pytest.raises(ValueError):
            seq.start("r2", [])
    finally:
        lr.close()
