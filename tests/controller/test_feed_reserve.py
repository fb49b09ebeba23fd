"""The feed reserve (``control.feed_reserve_m``): overlapped, the boom stands back by it and the
feeder telescope runs out by it during the move only where the move keeps the workspace margin
with the feed that far out (controller/sequencer/phases.py ``_reserve_out``)."""

from __future__ import annotations

import dataclasses

import pytest

from controller.rig_model import RigModel, load_rig
from controller.sequencer import HoleTarget, Outputs, Phase, Sequencer
from controller.sequencer.phases import FEED_SLACK_M
from controller.workspace import move_clearance
from tests.conftest import ready_feedback, short_plan

RIG = load_rig()


def _first_move(rig: RigModel, paper_faithful: bool = False) -> Sequencer:
    hole = short_plan(1).holes[0]
    seq = Sequencer(rig, paper_faithful=paper_faithful)
    seq.start("R1", [HoleTarget(hole.id, hole.collar, hole.toe, None, None)])
    seq.tick(0.01, ready_feedback(), 0.0)  # the feed is back: the first move starts
    assert seq.phase == Phase.MOVE, seq.fault_reason
    return seq


OUT_M = (RIG.control.feed_reserve_m or 0.0) + FEED_SLACK_M + RIG.control.retract_setpoint_m
"""The farthest out the feed is counted as running out by the reserve (the reserve, its slack,
the rock drill within its setpoint): what a leg is checked with."""


def _with_margin(margin_m: float) -> RigModel:
    return RIG.model_copy(
        update={"control": RIG.control.model_copy(update={"workspace_margin_m": margin_m})}
    )


def test_the_feed_runs_out_by_the_reserve_only_where_the_move_keeps_its_margin_so() -> None:
    seq = _first_move(RIG)
    reserve = RIG.control.feed_reserve_m
    assert reserve and seq._contact_ext == pytest.approx(RIG.feeder.approach_clearance_m + reserve)
    assert seq._reserve_out_m == pytest.approx(reserve)
    assert seq._face is not None
    [leg] = seq._moves
    clear_in, _ = move_clearance(RIG, seq._face, leg, 0.0)
    clear_out, _ = move_clearance(RIG, seq._face, leg, OUT_M)
    assert clear_out < clear_in
    # a margin the move keeps with the feed in but not with it out by the reserve: the same
    # direct move, and the feed runs out only in the cone about the hole
    tight = _first_move(_with_margin((clear_in + clear_out) / 2))
    assert len(tight._moves) == 1 and tight._reserve_out_m == 0.0
    assert _first_move(_with_margin(clear_out * 0.99))._reserve_out_m == pytest.approx(reserve)


def test_the_papers_algorithm_drills_from_the_nominal_standoff() -> None:
    seq = _first_move(RIG, paper_faithful=True)
    assert seq._contact_ext == pytest.approx(RIG.feeder.approach_clearance_m)
    assert seq._reserve_out_m == 0.0


def test_a_move_resumed_runs_the_reserve_out_only_if_its_new_leg_keeps_the_margin_so() -> None:
    """A paused move resumes with its legs planned again from where the boom stands: the
    reserve is looked at again over the new last leg (here the face model moved nearer, so
    that the leg keeps its margin with the feed in but not with it out by the reserve)."""
    seq = _first_move(RIG)
    reserve = seq._reserve_out_m
    assert reserve > 0.0 and seq._face is not None
    [leg] = seq._moves
    clear_in, _ = move_clearance(RIG, seq._face, leg, 0.0)
    clear_out, _ = move_clearance(RIG, seq._face, leg, OUT_M)
    seq.pause()
    seq.tick(0.02, ready_feedback(), 0.0)
    assert seq.phase == Phase.PAUSED
    nearer = (clear_in + clear_out) / 2 - RIG.control.workspace_margin_m
    seq._face = dataclasses.replace(seq._face, centre=seq._face.centre - nearer * seq._face.normal)
    seq.resume()
    seq.tick(0.03, ready_feedback(), 0.0)
    assert seq.phase == Phase.MOVE, seq.fault_reason
    assert len(seq._moves) == 1 and seq._reserve_out_m == 0.0


def _move_cycle(
    seq: Sequencer, q7_m: float, at_end: bool = False, contact: bool = False
) -> Outputs:
    """The move's next cycle (the phase itself, past the safety monitor), the boom where the
    move has it (``at_end``: 0.1 s before the move's end, over its hole) and the telescope at
    ``q7_m``."""
    end = seq._move_t0 + seq._moves[0].duration_s - 0.1  # before it hands over to APPROACH
    seq._t = end if at_end else seq._t + 0.01
    q, _ = seq._moves[0].sample(seq._t - seq._move_t0)
    out = Outputs()
    seq._move(ready_feedback(q=q, q7_m=q7_m, contact=contact), 0.01, out)
    return out


def test_off_the_hole_the_feed_runs_out_to_the_reserve_only_and_only_where_it_was_checked() -> None:
    """At the move's start the front is half a metre off its place, outside the cone. A feed
    still out beyond the reserve is driven back to it; then it runs out to the reserve and
    holds there, and a coast past it is held, not thrown back. With a margin the leg does not
    keep with the feed out by the reserve it does not run out at all."""
    reserve = RIG.control.feed_reserve_m
    assert reserve
    seq = _first_move(RIG)
    assert seq._front_off_m(ready_feedback()) > 0.4
    assert _move_cycle(seq, reserve + 0.05).valves[6] < 0  # beyond it: back to it
    assert not seq._ran_out  # and watched as the move counted on it
    assert _move_cycle(seq, 0.0).valves[6] > 0  # out towards the reserve
    assert _move_cycle(seq, reserve).valves[6] == 0  # there: held
    assert _move_cycle(seq, reserve + 0.005).valves[6] == 0  # past it: held, not reversed
    assert seq.phase == Phase.MOVE, seq.fault_reason
    [leg] = seq._moves
    assert seq._face is not None
    clear_in, _ = move_clearance(RIG, seq._face, leg, 0.0)
    clear_out, _ = move_clearance(RIG, seq._face, leg, OUT_M)
    tight = _first_move(_with_margin((clear_in + clear_out) / 2))
    assert _move_cycle(tight, 0.0).valves[6] == 0  # not out at all off the hole


def test_a_rock_met_in_the_run_outs_coast_over_the_hole_holds_the_feed() -> None:
    """Run out over its hole, the feed coasts past where it was sent through the valve lag (up
    to 25 mm at a 0.3 s lag): a rock met there, within the funnel, holds the feed until the
    boom has settled, as before the reserve (a review found that touch faulted the boom)."""
    seq = _first_move(RIG)
    assert _move_cycle(seq, 0.0, at_end=True).valves[6] > 0  # over its hole: out to e_fast
    assert seq._front_off_m(ready_feedback(q=seq._moves[0].sample(seq._t - seq._move_t0)[0])) < 0.02
    e_fast = seq._contact_ext - max(seq._slow_zone_m, 0.02)
    _move_cycle(seq, e_fast + 0.015, at_end=True)  # coasting past it
    _move_cycle(seq, e_fast + 0.015, at_end=True, contact=True)  # and on the rock
    assert seq.phase == Phase.MOVE, seq.fault_reason
    assert seq._touched


def test_a_telescope_that_does_not_come_back_to_the_reserve_stops_the_boom() -> None:
    """A move that began with the telescope 0.6 m out (a short hole) counts on it coming back
    at half its speed, down to the reserve: stuck out, it is caught as behind, and the boom
    stops (a review found it unwatched once the reserve made the run-out start at once)."""
    seq = _first_move(RIG)
    seq._feed_out0, seq._ran_out = (0.6, 0.0), False  # as a move begun with the feed out
    t_end = seq._t + 8.0
    while seq.phase == Phase.MOVE and seq._t < t_end:
        out = _move_cycle(seq, 0.6)
        assert seq.phase != Phase.MOVE or out.valves[6] < 0  # asked back all the while
    assert seq.phase == Phase.FAULT
    assert "the feeder telescope is 0.600 m out" in seq.fault_reason
