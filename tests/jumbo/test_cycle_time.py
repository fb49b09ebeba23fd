"""Cycle time: the overlapped phases against the paper's strictly sequential Algorithm 1, on the
same simulated machine, face and seed; the bit never dragged, the round time predicted."""

from __future__ import annotations

import itertools
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from controller.plans import load_plan
from controller.plans.asdrilled import validate_as_drilled
from controller.plans.model import validate_plan_data
from controller.report import build_report
from controller.rig_model import load_rig
from controller.sequencer import HoleTarget, Phase
from controller.timing import hole_phase_s, round_time
from controller.wire import EventKind
from jumbo.localround import LocalRound
from tests.conftest import PLANS, short_plan, shortened, soft_rock

RIG = load_rig()
SOFT_RIG, SOFT = soft_rock(RIG)
"""The two rounds' drawing and simulator: a soft rock, so that they drill in minutes."""
SETPOINT_M = RIG.control.retract_setpoint_m


def _round(paper_faithful: bool) -> dict[str, Any]:
    """Trælen on a rough face of soft rock, seed 1; every cycle of a move watched on the
    simulator's truth."""
    plan = load_plan(PLANS / "traelen.json")
    scan = None if paper_faithful else Path(tempfile.mkdtemp()) / "scan.ply"
    lr = LocalRound(SOFT_RIG, plan, "rough", 1, SOFT, scan_file=scan, paper_faithful=paper_faithful)
    seen: dict[str, Any] = {"move_cycles": 0, "bit_in_rock": 0, "feed_out": 0, "out_max": 0.0}
    seen |= {"settling_approach": 0, "collared_unsettled": 0, "phase": None}

    def watch(r: LocalRound) -> None:
        seq = r.loop.seq
        entered, seen["phase"] = seq.phase != seen["phase"], seq.phase
        if seq.phase == Phase.APPROACH:
            seen["settling_approach"] += not seq._settled
        if seq.phase == Phase.COLLAR and entered:  # the joints, as the controller reads them
            off = abs(seq._q_seen - seq._q_hold) > RIG.joint_tolerance
            seen["collared_unsettled"] += bool(off.any())
        if seq.phase != Phase.MOVE:
            return
        sim = r.sim
        seen["move_cycles"] += 1
        # the truth: the bit's tip against the rock along the feed (in the rock or its hole: >0)
        into_rock = sim.q[6] + sim.r - sim._front_hit()[0]
        seen["bit_in_rock"] += into_rock > 0
        seen["feed_out"] += sim.r > SETPOINT_M + 0.002 or sim.q[6] > SETPOINT_M + 0.002
        seen["out_max"] = max(seen["out_max"], sim.r)

    try:
        res = lr.run(progress=watch, progress_every_s=0.0)
    finally:
        lr.close()
    report = build_report(plan, validate_as_drilled(res.as_drilled, "sim"))
    timing = round_time(res.events, len(res.drilled))
    started = next(e for e in res.events if e["kind"] == EventKind.ROUND_STARTED)
    return {
        "res": res,
        "seen": seen,
        "mean_e": report.summary.mean_e,
        "timing": timing,
        "predicted_s": started["predicted_s"],
        "dragged_s": lr.sim.bit_dragged_s,
        "collisions": lr.sim.collisions,
        "contact_speeds": lr.sim.contact_speeds_m_s,
        "remaining": [e["remaining_s"] for e in res.events if e["kind"] == EventKind.HOLE_STARTED],
    }


@pytest.fixture(scope="module")
def rounds() -> dict[str, dict[str, Any]]:
    return {"paper": _round(True), "overlapped": _round(False)}


def test_both_rounds_drill_every_hole_and_never_drag_the_bit(
    rounds: dict[str, dict[str, Any]],
) -> None:
    for mode, r in rounds.items():
        res = r["res"]
        assert res.status == "done" and res.skipped == [], mode
        assert res.drilled == [h.id for h in load_plan(PLANS / "traelen.json").holes], mode
        assert r["collisions"] == 0 and r["dragged_s"] == 0.0, mode
        assert r["seen"]["move_cycles"] > 1000 and r["seen"]["bit_in_rock"] == 0, mode
        assert not any(e["kind"] == EventKind.FAULT for e in res.events), mode


def test_the_paper_mode_is_strictly_sequential_the_overlapped_one_is_not(
    rounds: dict[str, dict[str, Any]],
) -> None:
    assert rounds["paper"]["seen"]["feed_out"] == 0  # every move with the feed all the way back
    over = rounds["overlapped"]["seen"]
    assert over["feed_out"] > 100  # the feed still coming back, or running out, as the boom moves
    assert over["out_max"] > 0.1  # the rock drill still on its way back when the move began


def test_the_approach_overlaps_the_settling_yet_collars_settled_and_slow(
    rounds: dict[str, dict[str, Any]],
) -> None:
    """Overlapped, the move hands over to APPROACH before the joints are in tolerance, but no
    hole is collared before they are, and the rock is met, on the simulator's truth, no faster
    than the approach met it before (1.5× the slow speed: the valve lag carries the feed past
    the zone's edge, tests/jumbo/test_round.py)."""
    over = rounds["overlapped"]
    assert over["seen"]["settling_approach"] > 10  # cycles of approach while still settling
    for mode, r in rounds.items():
        assert r["seen"]["collared_unsettled"] == 0, mode
    speeds = over["contact_speeds"]
    assert len(speeds) >= 7 and max(speeds) <= 1.5 * RIG.control.approach_slow_m_s, speeds
    assert rounds["paper"]["seen"]["settling_approach"] == 0


def test_overlapped_phases_cut_the_time_around_drilling_at_no_cost_in_accuracy(
    rounds: dict[str, dict[str, Any]],
) -> None:
    paper, over = rounds["paper"], rounds["overlapped"]
    ratio = over["timing"].non_drilling_s_per_hole / paper["timing"].non_drilling_s_per_hole
    # the drawing (uncalibrated), soft rock: ×0.653 measured; calibrated (bench_cycle) ×0.63, README
    assert ratio < 0.70
    assert over["mean_e"] <= paper["mean_e"]
    # drilling is the rock's: the same in both
    assert over["timing"].phase_s["DRILL"] == pytest.approx(
        paper["timing"].phase_s["DRILL"], rel=0.02
    )


def test_overlapped_the_rock_is_met_from_the_feed_reserve_and_the_bit_comes_out_sooner(
    rounds: dict[str, dict[str, Any]],
) -> None:
    """The same holes, rock and seed: overlapped, the feeder telescope meets the rock the feed
    reserve farther out than in the paper's round (the boom stood back by it), and each bit is
    out of its hole when the rock drill has come back the hole, 5 cm, less all the telescope
    was out at contact: ``(L + b − e_c) / v_air`` (the telescope back at 0.15 m/s the while)."""
    reserve, c = RIG.control.feed_reserve_m, RIG.control
    assert reserve is not None and reserve > 0.0
    at_contact = {
        mode: {
            e["hole"]: e["feeder_telescope_m"]
            for e in r["res"].events
            if e["kind"] == EventKind.HOLE_COLLARED
        }
        for mode, r in rounds.items()
    }
    for hole, e_paper in at_contact["paper"].items():
        assert at_contact["overlapped"][hole] - e_paper == pytest.approx(reserve, abs=0.02), hole
    length = {h.id: h.length_m for h in load_plan(PLANS / "traelen.json").holes}
    for hole, phases in hole_phase_s(rounds["overlapped"]["res"].events).items():
        e_c = at_contact["overlapped"][hole]
        out_s = (length[hole] + c.bit_clear_m - e_c) / c.rock_drill_feed_m_s
        assert phases["RETRACT_DRILL"] == pytest.approx(out_s, abs=0.25), hole


def test_the_round_time_is_predicted_within_five_percent(
    rounds: dict[str, dict[str, Any]],
) -> None:
    for mode, r in rounds.items():
        assert r["predicted_s"] == pytest.approx(r["timing"].round_s, rel=0.05), mode
        remaining = r["remaining"]
        assert len(remaining) == 7 and remaining == sorted(remaining, reverse=True), mode
        assert remaining[0] <= r["predicted_s"] + 1e-6


def test_the_simulator_sees_a_boom_that_moves_with_the_bit_in_the_rock() -> None:
    """The check above can fail: a valve stuck open while the bit is in the rock drags it."""
    lr = LocalRound(RIG, short_plan(1), "smooth", 1, paper_faithful=True)
    try:
        lr.run_for(0.2)
        lr.start()
        while lr.loop.seq.phase != Phase.DRILL:
            lr.step()
        lr.run_for(2.0)
        assert lr.sim.bit_dragged_s == 0.0
        lr.sim.faults.stuck_valves[0] = 4000  # boom slew
        lr.run_for(0.5)
    finally:
        lr.close()
    assert lr.sim.bit_dragged_s > 0.0
    assert lr.loop.seq.phase == Phase.FAULT  # and the controller stopped it


def test_a_pause_in_an_overlapped_move_with_the_feed_out_resumes_through_the_retract() -> None:
    """Paused as the boom leaves a hole with the rock drill still coming back: the resume brings
    the feed back first and plans the move again, and the round finishes with nothing dragged."""
    lr = LocalRound(RIG, short_plan(2), "smooth", 3)
    seq = lr.loop.seq
    try:
        lr.run_for(0.2)
        lr.start()
        while not (seq.phase == Phase.MOVE and seq.index == 1):
            lr.step()
        lr.step()
        assert lr.sim.r > 0.05  # the rock drill still out as the boom moves
        seq.pause()
        lr.step()
        assert seq.phase == Phase.PAUSED
        lr.run_for(1.0)
        seq.resume()
        lr.step()  # the resume's cycle moves nothing; the phase it resumes to is set
        assert seq.phase == Phase.RETRACT  # not straight back into a move planned feed-in
        while seq.phase not in (Phase.DONE, Phase.FAULT) and lr.t_s < 600:
            lr.step()
        events = [e.record() for e in lr.loop.drain_events()]
    finally:
        lr.close()
    assert seq.phase == Phase.DONE, seq.fault_reason
    assert sorted(seq.drilled) == ["1", "2"] and seq.skipped == []
    assert lr.sim.bit_dragged_s == 0.0 and lr.sim.collisions == 0
    timing = round_time(events, 2)
    # the second stood stopped, left out of the cycle's time
    assert timing.phase_s["PAUSED"] == pytest.approx(1.0, abs=0.05)
    assert sum(timing.phase_s.values()) - timing.phase_s["PAUSED"] == pytest.approx(
        timing.round_s, abs=0.05
    )


def test_a_round_whose_moves_go_round_the_face_is_predicted_with_them() -> None:
    """Six contour holes of the face demo in the plan's order, 0.3 m deep: five of the boom's
    moves between them come too near the face and go round via the pulled-back telescope. The
    start's prediction prices each move as it will be planned: within 5 % of the simulated
    round. Priced direct, as it was, it is more than 10 % short, so this can fail."""
    from controller.cli import registration
    from controller.predict import predict_holes, predicted_s
    from controller.survey import plan_to_rig

    demo = plan_to_rig(
        load_plan(PLANS / "face-demo.json"), registration(PLANS / "face-demo-survey.json", RIG)
    )
    doc = shortened(demo, 0.3).model_dump(mode="json")
    doc["holes"] = doc["holes"][58:64]
    plan = validate_plan_data(doc, "six contour holes of the face demo")
    lr = LocalRound(RIG, plan, "smooth", 1, paper_faithful=True)
    try:
        res = lr.run()
    finally:
        lr.close()
    assert res.status == "done" and res.skipped == [], res.status
    timing = round_time(res.events, len(res.drilled))
    started = next(e for e in res.events if e["kind"] == EventKind.ROUND_STARTED)
    assert started["predicted_s"] == pytest.approx(timing.round_s, rel=0.05)
    holes = lr.loop.seq.holes
    direct = predicted_s(
        RIG,
        predict_holes(RIG, holes, np.zeros(len(RIG.joints)), paper_faithful=True),
        RIG.control.expected_penetration_m_s,
    )
    assert direct < 0.9 * timing.round_s, (direct, timing.round_s)


def test_past_its_budget_the_pricing_keeps_what_it_priced_and_prices_the_rest_direct(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The six contour holes above, priced round the face with a budget that runs out after
    the third hole (a clock that moves 1 s each time it is read): the first three as planned
    round the face, the other three direct, with no IK done twice and nothing raised."""
    from controller import predict
    from controller.cli import registration
    from controller.sequencer.state import face_of
    from controller.survey import plan_to_rig

    demo = plan_to_rig(
        load_plan(PLANS / "face-demo.json"), registration(PLANS / "face-demo-survey.json", RIG)
    )
    doc = demo.model_dump(mode="json")
    doc["holes"] = doc["holes"][58:64]
    holes = validate_plan_data(doc, "six contour holes").holes
    targets = [HoleTarget(h.id, h.collar, h.toe) for h in holes]
    q0, face = np.zeros(len(RIG.joints)), face_of(targets)
    planned = predict.predict_holes(RIG, targets, q0, True, face)
    direct = predict.predict_holes(RIG, targets, q0, True)
    assert planned[3:] != direct[3:]  # the moves round the face price otherwise
    clock = itertools.count()
    calls: list[int] = []
    check = predict.check_holes
    monkeypatch.setattr(
        predict, "check_holes", lambda *a, **k: calls.append(len(a[1])) or check(*a, **k)
    )
    priced = predict.predict_holes(
        RIG, targets, q0, True, face, budget_s=3.5, clock=lambda: float(next(clock))
    )
    assert priced == planned[:3] + direct[3:]
    assert calls == [6]
