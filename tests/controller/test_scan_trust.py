"""A face scan the rock proves wrong is trusted no more in the round: not for later holes, and
not for the hole it failed on once the fault is acknowledged (controller/sequencer/phases.py)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from controller.rig_model import load_rig
from controller.sequencer import HoleTarget, Phase, Sequencer
from tests.conftest import ready_feedback, short_plan

RIG = load_rig()


def test_a_rock_touched_during_a_move_distrusts_the_scan_before_the_boom_stops() -> None:
    seq = Sequencer(RIG)
    holes = [HoleTarget(h.id, h.collar, h.toe, 0.0, 0.0) for h in short_plan(2).holes]
    seq.start("R1", holes)
    seq.tick(0.01, ready_feedback(), 0.0)  # the feed is back: the first move starts
    assert seq.phase == Phase.MOVE and seq._by_scan
    assert seq._fast_m_s() == RIG.control.approach_scanned_m_s  # the scan's speed, trusted
    seq.tick(0.02, ready_feedback(contact=True), 0.0)  # the front on rock the scan did not see
    assert seq.phase == Phase.FAULT, seq.fault_reason
    assert "touched the rock during a move" in seq.fault_reason
    assert seq._scan_trusted is False
    assert seq._fast_m_s() == RIG.control.approach_fast_m_s  # resumed, it runs at the fast speed


def _approach_valve(q_off_rad: float) -> tuple[int, Sequencer]:
    """The feeder telescope's valve in the first cycle of an approach whose joints are not
    settled, the boom slewed ``q_off_rad`` off the hole's joints (a resume after the boom was
    moved while stopped), with the scan trusted and the rock well ahead."""
    import numpy as np

    hole = short_plan(1).holes[0]
    seq = Sequencer(RIG)
    seq.start("R1", [HoleTarget(hole.id, hole.collar, hole.toe, 0.0, 0.0)])
    seq.tick(0.01, ready_feedback(), 0.0)  # the move from the parked boom, as a round's first
    assert seq.phase == Phase.MOVE and seq._q_target is not None
    q = seq._q_target + np.array([q_off_rad, 0, 0, 0, 0, 0])  # then the boom at (or off) it
    seq.phase, seq._q_hold = Phase.APPROACH, seq._q_target
    seq._settled, seq._unsettled_s = False, 0.0
    seq.monitor.forget()  # (its readings jump there: no history of the move)
    out = seq.tick(0.02, ready_feedback(q=q), 0.0)
    assert seq.phase == Phase.APPROACH, seq.fault_reason
    return out.valves[6], seq


def test_the_scans_speed_waits_for_the_boom_to_be_over_its_hole() -> None:
    """Unsettled, the feed runs out (towards its slow zone) at the scan's speed only with the
    feeder front within 5 mm of its place at the hole, as a move hands over; a boom 1 mrad off
    (about 1 cm at the front, inside the 1.5 cm hold envelope) gets the fast speed until it is
    back."""
    c = RIG.control
    assert c.approach_scanned_m_s is not None
    valve, seq = _approach_valve(0.0)
    assert valve == seq._q7_velocity_valve(c.approach_scanned_m_s)
    valve, seq = _approach_valve(0.001)
    assert valve == seq._q7_velocity_valve(c.approach_fast_m_s)


def test_a_scan_found_wrong_stays_distrusted_after_a_restart(tmp_path) -> None:
    """The distrust is an event, said once and journaled: the controller restarted from its
    journal approaches the round's remaining holes without the scan (a controller that forgot
    would run them out at the scan's speed onto rock the scan has wrong)."""
    from controller.journal import JOURNALED, Journal
    from controller.wire import EventKind

    seq = Sequencer(RIG)
    holes = [HoleTarget(h.id, h.collar, h.toe, 0.0, 0.0) for h in short_plan(3).holes]
    seq.start("R1", holes)
    seq.tick(0.01, ready_feedback(), 0.0)
    seq.tick(0.02, ready_feedback(contact=True), 0.0)  # the rock met where the scan said none
    seq._distrust_scan(-0.01)  # found wrong again (another touch): said once in the round
    said = [e for e in seq.events if e.data.kind == EventKind.SCAN_DISTRUSTED]
    assert len(said) == 1 and said[0].data.hole == holes[0].id
    assert said[0].data.rock_off_m < 0  # met nearer than the scan's place
    journal = Journal(tmp_path / "journal")
    for e in seq.events:
        if e.data.kind in JOURNALED:
            journal.append(e.record())
    journal.close()
    st = Journal.replay(tmp_path / "journal")
    assert st.active and st.scan_trusted is False

    def first_move(scan_trusted: bool) -> Sequencer:
        again = Sequencer(RIG)
        again.restore_journal(replace(st, scan_trusted=scan_trusted))  # as the node does
        again.resume()
        for k in range(1, 50):
            again.tick(0.01 * k, ready_feedback(), 0.0)
            if again.phase == Phase.MOVE:
                return again
        raise AssertionError(f"no move after the resume: {again.phase} {again.fault_reason}")

    assert not first_move(st.scan_trusted)._by_scan
    assert first_move(True)._by_scan  # (a restore that forgot would approach by it)


def test_the_paper_faithful_controller_approaches_as_if_no_scan_were_given() -> None:
    """``--paper-faithful`` is the paper's Algorithm 1, which knew nothing of the rock before
    contact: holes sent with the scan's values (a console with a scan uploaded) are approached
    as without them, as its prediction (controller/predict.py) already assumes."""
    holes = [HoleTarget(h.id, h.collar, h.toe, 0.05, 10.0) for h in short_plan(2).holes]
    moves = {}
    for paper in (False, True):
        seq = Sequencer(RIG, paper_faithful=paper)
        seq.start("R1", holes)
        seq.tick(0.01, ready_feedback(), 0.0)
        assert seq.phase == Phase.MOVE, seq.fault_reason
        moves[paper] = seq
    scanned, paper = moves[False], moves[True]
    assert scanned._by_scan and scanned._creep_contact
    assert not paper._by_scan and not paper._creep_contact
    assert paper._slow_zone_m == RIG.control.approach_slow_zone_m
    # not moved to the scan's rock (and from the nominal standoff, without the feed reserve)
    reserve = RIG.control.feed_reserve_m or 0.0
    assert paper._contact_ext == pytest.approx(scanned._contact_ext - 0.05 - reserve)
    assert paper._fast_m_s() == RIG.control.approach_fast_m_s


@pytest.mark.parametrize(
    "slope_deg, creeps", [(None, True), (0.0, False), (4.9, False), (5.0, True), (30.0, True)]
)
def test_a_scanned_hole_whose_slope_is_unknown_is_crept_onto_as_a_steep_one(
    slope_deg: float | None, creeps: bool
) -> None:
    """Where the scan gave the rock's place but no plane (controller/facescan.py), the facet
    may be steep: the feed creeps the last of its approach, and the prediction counts it."""
    from controller.predict import predict_holes

    holes = [HoleTarget(h.id, h.collar, h.toe, 0.05, slope_deg) for h in short_plan(1).holes]
    seq = Sequencer(RIG)
    seq.start("R1", holes)
    seq.tick(0.01, ready_feedback(), 0.0)
    assert seq.phase == Phase.MOVE, seq.fault_reason
    assert seq._creep_contact is creeps
    q0 = np.zeros(len(RIG.joints))
    [priced] = predict_holes(RIG, holes, q0)
    [flat] = predict_holes(RIG, [replace(holes[0], slope_deg=0.0)], q0)
    c = RIG.control
    crept = (
        c.contact_creep_zone_m / c.contact_creep_m_s - c.contact_creep_zone_m / c.approach_slow_m_s
    )
    assert priced.around_s - flat.around_s == pytest.approx(crept if creeps else 0.0, abs=1e-6)
