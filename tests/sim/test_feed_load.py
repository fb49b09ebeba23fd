"""The simulated boom yields under the feed force: the front held on the rock, the feed beam
pivots about it (sim/boom.py ``Boom.loaded_pose``); the ideal rig does not."""

from __future__ import annotations

import numpy as np

from controller.plans import load_plan
from controller.reach import check_holes
from controller.rig_model import load_rig
from sim.boom import load_boom
from sim.params import load_params
from tests.conftest import PLANS

RIG = load_rig()
P = load_params()


def _hole_poses() -> list[tuple[np.ndarray, np.ndarray]]:
    """The Trælen holes' poses (the drawing's IK) and each front at its collar."""
    plan = load_plan(PLANS / "traelen.json")
    reach = check_holes(RIG, [h.id for h in plan.holes], plan.collars_m(), plan.toes_m())
    return [
        (np.array((*r.joints, r.feeder_telescope_m)), np.array(h.collar))
        for r, h in zip(reach, plan.holes, strict=True)
    ]


def _turn_rad(boom, q: np.ndarray, front: np.ndarray) -> np.ndarray:  # type: ignore[no-untyped-def]
    T = boom.pose(q)
    L = boom.loaded_pose(q, front)
    return np.cross(T[:3, 0], L[:3, 0])


def test_the_front_stays_where_it_is_held_and_the_feed_turns_by_milliradians() -> None:
    boom = load_boom(P.deflection, true_rig=P.true_rig, true_rig_seed=1)
    turns = []
    for q, collar in _hole_poses():
        T = boom.pose(q)
        front = T[:3, 3] + (boom.slew_to_front_m + q[6]) * T[:3, 0]
        L = boom.loaded_pose(q, front)
        assert np.allclose(L[:3, :3] @ L[:3, :3].T, np.eye(3), atol=1e-12)
        # the front, on the loaded axis at the same distance from F_fs, is where it was held
        assert np.linalg.norm(L[:3, 3] + (boom.slew_to_front_m + q[6]) * L[:3, 0] - front) < 1e-9
        turns.append(np.linalg.norm(_turn_rad(boom, q, front)))
        assert np.linalg.norm(front - collar) < 0.05  # the drawing's IK on the machine as built
    assert min(turns) > 0.001 and max(turns) < 0.01, turns


def test_the_turn_grows_with_the_force_and_its_lever() -> None:
    """Half the force, half the turn; the lift's part changes sign with the front's height
    above the lift's pivot (Trælen hole 1 is above it, hole 7 below)."""
    full = load_boom(P.deflection, true_rig=P.true_rig, true_rig_seed=1)
    half_d = P.deflection.model_copy(update={"feed_force_kN": P.deflection.feed_force_kN / 2})
    half = load_boom(half_d, true_rig=P.true_rig, true_rig_seed=1)
    poses = _hole_poses()
    for q, collar in poses:
        t_full, t_half = _turn_rad(full, q, collar), _turn_rad(half, q, collar)
        assert np.allclose(t_half, t_full / 2, rtol=0.02, atol=2e-6)
    pitch = []
    for q, collar in (poses[0], poses[-1]):
        T = full.pose(q)
        across = np.cross([0.0, 0.0, 1.0], T[:3, 0])
        pitch.append(float(_turn_rad(full, q, collar) @ across))
    assert pitch[0] * pitch[1] < 0, pitch
    assert poses[0][1][2] > RIG.origins_s[1][2] > poses[-1][1][2]


def test_the_ideal_rig_does_not_yield() -> None:
    boom = load_boom(P.deflection)
    for q, collar in _hole_poses():
        assert np.array_equal(boom.loaded_pose(q, collar), boom.pose(q))
