"""The controller's face model and the workspace check of every move."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controller.errors import TrajectoryError
from controller.kinematics import fk, link_poses
from controller.plans import load_plan
from controller.reach import check_holes
from controller.rig_model import CalibrationTable, RigModel, load_rig
from controller.sequencer import Sequencer
from controller.sequencer.moves import plan_moves
from controller.trajectory import JointMove, plan_move
from controller.workspace import feed_points, fit_face, move_clearance, retracting_clearance
from tests.conftest import PLANS

RIG = load_rig()


def test_face_model_passes_through_every_collar() -> None:
    plan = load_plan(PLANS / "traelen.json")
    face = fit_face(plan.collars_m(), plan.toes_m())
    assert np.allclose(face.clearance_m(plan.collars_m()), 0.0, atol=1e-9)
    ahead = plan.collars_m() + 0.5 * face.normal
    assert np.allclose(face.clearance_m(ahead), -0.5, atol=1e-9)


def test_approach_pose_keeps_the_approach_clearance() -> None:
    plan = load_plan(PLANS / "traelen.json")
    face = fit_face(plan.collars_m(), plan.toes_m())
    for r in check_holes(RIG, [h.id for h in plan.holes], plan.collars_m(), plan.toes_m()):
        front = feed_points(RIG, np.array(r.joints), 0.0)[0]
        assert 0.25 < face.clearance_m(front[None])[0] < 0.35


def test_a_move_into_the_rock_is_caught_and_routed_through_a_pulled_back_boom() -> None:
    plan = load_plan(PLANS / "flekkefjord.json")
    seq = Sequencer(RIG)
    from controller.sequencer import HoleTarget

    seq.start("w", [HoleTarget(h.id, h.collar, h.toe) for h in plan.holes])
    reach = check_holes(RIG, ["1", "4"], plan.collars_m()[[0, 3]], plan.toes_m()[[0, 3]])
    q1, q4 = (np.array(r.joints) for r in reach)
    # The direct sweep from hole 1 to hole 4 bulges towards the face. With the face model 0.15 m
    # nearer the rig it passes inside the margin: the move goes round, the boom telescope
    # pulled back; 0.25 m nearer, the approach poses themselves are too close and it is refused.
    assert seq._face is not None
    n = seq._face.normal
    near = fit_face(plan.collars_m() - 0.15 * n, plan.toes_m() - 0.15 * n)
    clear, _ = move_clearance(RIG, near, plan_move(RIG, q1, q4), 0.0)
    assert clear < RIG.control.workspace_margin_m
    seq._face = near
    moves, why = plan_moves(RIG, seq._face, q1, q4)
    assert moves is not None and len(moves) == 3, why
    assert (
        min(move_clearance(RIG, near, m, 0.0)[0] for m in moves) >= RIG.control.workspace_margin_m
    )
    assert moves[0].q_target[2] < q1[2]  # the first leg pulls the boom telescope back
    seq._face = fit_face(plan.collars_m() - 0.25 * n, plan.toes_m() - 0.25 * n)
    moves, why = plan_moves(RIG, seq._face, q1, q4)
    assert moves is None and why.startswith("no move keeps 0.10 m from the face (closest -0.18")


DROOPING = RIG.model_copy(
    update={
        "calibration": CalibrationTable(
            zero=[0.0] * 6,
            scale=[1.0] * 6,
            droop=(2e-4, 1e-5, 1e-3, 5e-4),
            poses=1,
            residual_rms_m=0.0,
        )
    }
)
"""A calibrated rig whose boom droops (about 4 mrad at 10 m): the feed points are the drooped
boom's."""


def _one_at_a_time(rig: RigModel, q: np.ndarray, q7_m: float) -> np.ndarray:
    """The feed points at one joint vector, by eq. 1 at the drooped joints, pose by pose."""
    ql = np.array(q, dtype=np.float64)
    if rig.calibration is not None:  # the droop's equation, written out (CalibrationTable)
        c1, c2, c3, c4 = rig.calibration.droop
        length = rig.boom_length_m + ql[2]
        level = math.cos(ql[1] + ql[4])
        ql[1] += (c1 * length + c2 * length**2) * math.cos(ql[1]) + c3 * level
        ql[4] += c4 * level
    T = fk(rig.screws_s, rig.M, ql)
    tip = link_poses(rig.screws_s, rig.M, ql, rig.origins_s)[5][:3, 3]
    return np.stack([T[:3, 3] + (rig.feeder.slew_to_front_m + q7_m) * T[:3, 0], T[:3, 3], tip])


def _at(move: JointMove, t_s: float) -> np.ndarray:
    """Ruckig's own sample of the move's joints at ``t_s`` (clamped to the move)."""
    return np.array(move.trajectory.at_time(min(max(float(t_s), 0.0), move.duration_s))[0])


_FACE_PLAN = load_plan(PLANS / "flekkefjord.json")
_JOINTS = [
    np.array(r.joints)
    for r in check_holes(
        RIG, [h.id for h in _FACE_PLAN.holes], _FACE_PLAN.collars_m(), _FACE_PLAN.toes_m()
    )
]


@settings(max_examples=40, deadline=None)
@given(
    a=st.integers(0, len(_JOINTS) - 1),
    b=st.integers(0, len(_JOINTS) - 1),
    nearer_m=st.floats(0.0, 0.3),
    q7_m=st.floats(0.0, 0.5),
    r_m=st.floats(0.0, 4.0),
    step_s=st.sampled_from([0.05, 0.25]),
    drooping=st.booleans(),
)
def test_the_clearance_over_a_move_is_each_samples_clearance(
    a: int, b: int, nearer_m: float, q7_m: float, r_m: float, step_s: float, drooping: bool
) -> None:
    """The move's clearance, taken over all its samples at once, is the least of the feed
    points' clearances taken sample by sample (eq. 1, the droop, the face model), and when; the
    retracting check the same over the time the feed is out."""
    rig = DROOPING if drooping else RIG
    n = fit_face(_FACE_PLAN.collars_m(), _FACE_PLAN.toes_m()).normal
    face = fit_face(_FACE_PLAN.collars_m() - nearer_m * n, _FACE_PLAN.toes_m() - nearer_m * n)
    move = plan_move(rig, _JOINTS[a], _JOINTS[b])
    ts = np.append(np.arange(0.0, move.duration_s, step_s), move.duration_s)
    each = [float(face.clearance_m(_one_at_a_time(rig, _at(move, t), q7_m)).min()) for t in ts]
    clear, when = move_clearance(rig, face, move, q7_m, step_s)
    assert clear == pytest.approx(min(each), abs=1e-9)
    assert when == ts[int(np.argmin(each))]
    assert np.allclose(feed_points(rig, _JOINTS[a], q7_m), _one_at_a_time(rig, _JOINTS[a], q7_m))
    # retracting at 0.3 and 0.5 m/s: out while e(t) > 0, then the moves' own check holds
    t_out = max(q7_m / 0.3, r_m / 0.5)
    legs = [move, plan_move(rig, _JOINTS[b], _JOINTS[a])]
    worst, t0 = np.inf, 0.0
    for leg in legs:
        for t in np.append(np.arange(0.0, leg.duration_s, step_s), leg.duration_s):
            if t0 + t > t_out:
                break
            e = max(0.0, q7_m - 0.3 * (t0 + t)) + max(0.0, r_m - 0.5 * (t0 + t))
            worst = min(worst, float(face.clearance_m(_one_at_a_time(rig, _at(leg, t), e)).min()))
        else:
            t0 += leg.duration_s
            continue
        break
    got = retracting_clearance(rig, face, legs, q7_m, r_m, 0.3, 0.5, step_s)
    assert got == pytest.approx(worst, abs=1e-9) if np.isfinite(worst) else got == np.inf


class _NaNWithin:
    """A trajectory whose velocities are not finite within ``[t0, t1]`` (else ``inner``'s)."""

    def __init__(self, inner: object, t0_s: float, t1_s: float) -> None:
        self.inner, self.t0_s, self.t1_s = inner, t0_s, t1_s

    def at_time(self, t: float) -> tuple[list[float], list[float], list[float]]:
        pos, vel, acc = self.inner.at_time(t)  # type: ignore[attr-defined]
        if self.t0_s <= t <= self.t1_s:
            vel = [float("nan")] * len(vel)
        return pos, vel, acc


@pytest.mark.parametrize("nan_from", [None, 0.0, 0.3, 0.9])
def test_a_bad_sample_among_many_is_refused_as_the_first_one_alone_would_be(
    nan_from: float | None,
) -> None:
    """Taken together, the samples are refused with the message the first bad one gets when
    the samples are taken one at a time in order: out of a joint's range (the slew's cut
    short, so that the move's second half breaks it), or not finite (over a tenth of the move
    from a fraction of it on: before the limit's break, or after it), whichever comes first."""
    move = plan_move(RIG, _JOINTS[0], _JOINTS[-1])
    lo, hi = sorted((_JOINTS[0][0], _JOINTS[-1][0]))
    bad = replace(move, q_max=move.q_max.copy(), q_min=move.q_min.copy())
    if _JOINTS[-1][0] > _JOINTS[0][0]:
        bad.q_max[0] = 0.5 * (lo + hi)
    else:
        bad.q_min[0] = 0.5 * (lo + hi)
    if nan_from is not None:
        t0 = nan_from * move.duration_s
        bad = replace(bad, trajectory=_NaNWithin(move.trajectory, t0, t0 + 0.1 * move.duration_s))
    ts = np.linspace(0.0, move.duration_s, 25)
    alone = []
    for t in ts:
        try:
            bad.sample(float(t))
        except TrajectoryError as exc:
            alone.append(str(exc))
    assert len(alone) >= 5  # several bad samples: which one is reported matters
    with pytest.raises(TrajectoryError) as together:
        bad.samples(ts)
    assert str(together.value) == alone[0]
    first_kind = "non-finite" if nan_from in (0.0, 0.3) else "breaks joint 1's limits"
    assert first_kind in alone[0], alone[0]
    q, v = move.samples(ts)  # the move itself: every sample as one at a time
    assert np.array_equal(q, np.array([move.sample(float(t))[0] for t in ts]))
    assert np.array_equal(v, np.array([move.sample(float(t))[1] for t in ts]))
    assert move.samples(np.array([]))[0].shape == (0, len(RIG.joints))
