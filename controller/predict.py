"""The round's time, predicted by the controller from its own model before anything moves.

Per hole, in drilling order, from the boom's pose when the round starts (seconds):

    move      T_move = max_k τ_k(|Δq_k|)            the Ruckig rest-to-rest time (sequencing.py);
                                                    given the face model, the legs' times of
                                                    the move as planned (plan_moves: round via
                                                    the pulled-back boom where the direct one
                                                    comes too near the face)
              + settle per leg                      2 valve lags (overlapped: the feed-forward
                                                    leads the plan by one lag; the PID takes up
                                                    the rest in about two), else settle_paper
    approach  paper:   (e_c − z)/v_fast + z/v_slow  e_c the telescope's extension at contact,
              overlap: z'/v_slow (+ z_c/v_creep)    z the creep zone; overlapped, the fast part
                                                    runs during the move (z' the slow zone less
                                                    the creep zone z_c on a steep scanned facet);
                                                    + the feed reserve e_r's run-out beyond the
                                                    room of the last leg T_l, v_run (T_l +
                                                    settle − t_back), at v_run (the scan's speed
                                                    or the fast one), t_back when the rock drill
                                                    is back
    collar    d_c / min(p, f_c v_air)               collaring depth at the collaring feed
    drill     (L − d_c) / p                         p the rock's expected penetration rate
    retract   paper:   L/v_air + e_c/v_fast         rock drill back, then the feeder telescope
              overlap: max((L + b)/(v_air + v_fast),  both together until the bit is b out (the
                           (L + b − e_c)/v_air)     telescope at v_fast until it is all back);
                                                    after the last hole, on until both are back:
                                                    max(L/v_air, e_c/v_fast) in all

The rock's penetration rate ``p`` is the rig file's ``expected_penetration_m_s`` (a site's
number: the rock decides it, not the machine) or, once holes are drilled, what they showed.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from controller.reach import check_holes, feed_reserve_m, reserve_held_m
from controller.rig_model import RigModel
from controller.sequencing import PRICING_STEP_S, move_time_s
from controller.workspace import FaceModel

if TYPE_CHECKING:  # the sequencer imports this module: its hole type only for the annotations
    from controller.sequencer.types import HoleTarget

SETTLE_PAPER_S = 2.5
"""The paper's plain feed-forward leaves the boom a valve lag behind its plan, and the integral
wound up over the move overshoots: its moves settle 2-4.5 s after Ruckig's end on Trælen (the
0.5 mrad tolerance at a 0.5 s servo time constant)."""


@dataclass(frozen=True)
class HolePrediction:
    id: str
    around_s: float
    """Move, settle, approach and retract: the time around the drilling."""
    length_m: float
    """Drilled in rock: the collaring depth at the collaring feed, the rest at full feed."""


def predict_holes(
    rig: RigModel,
    holes: Sequence[HoleTarget],
    q_start: np.ndarray,
    paper_faithful: bool = False,
    face: FaceModel | None = None,
    budget_s: float | None = None,
    clock: Callable[[], float] = time.monotonic,
) -> list[HolePrediction]:
    """Each reachable hole's predicted time around the drilling (module docstring). Without
    ``face`` every move is priced direct (microseconds a hole: fit for the control loop's
    thread); with it, as planned round the face (about a millisecond a hole: for a caller off
    that thread, which hands the prediction to the start; it lets other threads have the GIL
    between holes). Once ``budget_s`` of pricing is spent, the moves left are priced direct."""
    if not holes:
        return []
    give_up = None if budget_s is None else clock() + budget_s
    c = rig.control
    v_air = c.rock_drill_feed_m_s
    reach = check_holes(
        rig,
        [h.id for h in holes],
        np.array([h.collar_m for h in holes]),
        np.array([h.toe_m for h in holes]),
        reserve_m=feed_reserve_m(rig, paper_faithful),
    )
    settle = SETTLE_PAPER_S if paper_faithful else 2.0 * rig.safety.valve_lag_s
    out: list[HolePrediction] = []
    q_from = np.clip(np.asarray(q_start, dtype=float), rig.q_min, rig.q_max)
    off_loop = face is not None
    back_s = 0.0
    drill_back_s = 0.0  # into the next move, until the rock drill is back (none before the first)
    reserve_max = feed_reserve_m(rig, paper_faithful)
    for hole, r in zip(holes, reach, strict=True):
        if not r.reachable:
            continue
        if off_loop:
            time.sleep(0)  # the GIL let go: the control loop's thread may take it
            if give_up is not None and clock() > give_up:
                face = None  # the budget spent: the moves left priced direct
        q_to = np.array(r.joints)
        legs_s = _legs_s(rig, face, q_from, q_to)
        t = sum(legs_s) + settle * len(legs_s)  # each leg settles before the next begins
        q_from = q_to
        scanned = not paper_faithful and hole.rock_along_m is not None
        e_c = r.feeder_telescope_m + ((hole.rock_along_m or 0.0) if scanned else 0.0)
        zone = c.approach_slow_zone_scanned_m if scanned else c.approach_slow_zone_m
        slope = hole.slope_deg
        steep = scanned and (slope is None or slope >= c.contact_creep_slope_deg)
        creep = c.contact_creep_zone_m if steep else 0.0
        slow = (zone - creep) / c.approach_slow_m_s + creep / c.contact_creep_m_s
        t += slow if not paper_faithful else (e_c - zone) / c.approach_fast_m_s + slow
        if not paper_faithful:  # the reserve's run-out, as far as the last leg has no room
            reserve = reserve_held_m(rig, r, reserve_max)
            v_run = (
                c.approach_scanned_m_s
                if scanned and c.approach_scanned_m_s
                else c.approach_fast_m_s
            )
            # (round the face, the feed is all back before the last leg: its whole time)
            room = v_run * max(
                0.0, legs_s[-1] + settle - (drill_back_s if len(legs_s) == 1 else 0.0)
            )
            nominal = e_c - reserve - zone  # the run-out without it (counted as run in the move)
            t += (max(0.0, nominal + reserve - room) - max(0.0, nominal - room)) / v_run
        if paper_faithful:
            t += hole.length_m / v_air + e_c / c.approach_fast_m_s
        else:
            out_m = hole.length_m + c.bit_clear_m
            bit_out_s = max(out_m / (v_air + c.approach_fast_m_s), (out_m - e_c) / v_air)
            t += bit_out_s
            # the round ends with the feed all back: after its last hole, the rest of the way
            back_s = max(hole.length_m / v_air, e_c / c.approach_fast_m_s) - bit_out_s
            drill_back_s = max(hole.length_m / v_air - bit_out_s, 0.0)
        out.append(HolePrediction(hole.id, t, hole.length_m))
    if out and not paper_faithful:
        last = out[-1]
        out[-1] = HolePrediction(last.id, last.around_s + max(back_s, 0.0), last.length_m)
    return out


def _legs_s(
    rig: RigModel, face: FaceModel | None, q_from: np.ndarray, q_to: np.ndarray
) -> list[float]:
    """The move's legs' times: one direct, or the legs as planned round the face (a move no
    path makes is priced direct: the controller will skip that hole, and the prediction is then
    long)."""
    if face is not None:
        from controller.sequencer.moves import plan_moves  # the sequencer imports this module

        legs, _ = plan_moves(rig, face, q_from, q_to, PRICING_STEP_S)
        if legs:
            return [m.duration_s for m in legs]
    return [float(move_time_s(rig, q_from, q_to))]


def predicted_s(rig: RigModel, holes: Sequence[HolePrediction], penetration_m_s: float) -> float:
    """The time of these holes with the rock drilling at ``penetration_m_s``."""
    c = rig.control
    collar_s = c.collar_depth_m / min(penetration_m_s, c.collar_feed * c.rock_drill_feed_m_s)
    return sum(
        h.around_s + collar_s + max(h.length_m - c.collar_depth_m, 0.0) / penetration_m_s
        for h in holes
    )
