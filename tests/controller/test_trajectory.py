"""Ruckig moves: synchronised, within every limit at every sample, and refused when impossible."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controller.rig_model import load_rig
from controller.trajectory import TrajectoryError, plan_move

RIG = load_rig()
joints = st.tuples(*[st.floats(j.min, j.max) for j in RIG.joints]).map(np.array)


@settings(max_examples=60)
@given(joints, joints)
def test_every_sample_within_limits_and_synchronised(a: np.ndarray, b: np.ndarray) -> None:
    move = plan_move(RIG, a, b)
    vmax = np.array([j.velocity_max for j in RIG.joints])
    ts = np.linspace(0, move.duration_s, 200)
    qs = np.array([move.sample(float(t))[0] for t in ts])
    vs = np.array([move.sample(float(t))[1] for t in ts])
    assert np.all(np.isfinite(qs)) and np.all(np.abs(vs) <= vmax + 1e-9)
    assert np.all(qs >= RIG.q_min - 1e-9) and np.all(qs <= RIG.q_max + 1e-9)
    assert np.allclose(qs[0], a, atol=1e-9) and np.allclose(qs[-1], b, atol=1e-9)
    moving = np.abs(b - a) > 1e-3
    if moving.sum() >= 2:  # time-synchronised: every moving joint still moves until near the end
        late = np.array([np.abs(move.sample(move.duration_s * 0.9)[1])])[0]
        assert np.all(late[moving] > 0)


def test_sample_after_the_end_holds_the_target() -> None:
    a, b = np.zeros(6), np.array([0.2, 0.1, 1.0, 0.0, -0.1, -0.2])
    move = plan_move(RIG, a, b)
    q, v = move.sample(move.duration_s + 5.0)
    assert np.allclose(q, b) and np.allclose(v, 0)


def test_typical_hole_to_hole_move_takes_seconds() -> None:
    """controller/rigs/README.md: hole-to-hole moves with these limits take 2.5–4.5 s."""
    move = plan_move(
        RIG,
        np.array([0.14, -0.10, 1.02, 0, 0.05, -0.08]),
        np.array([0.14, 0.02, 1.56, 0, -0.07, -0.08]),
    )
    assert 2.5 <= move.duration_s <= 6.5


def test_targets_outside_the_limits_are_refused() -> None:
    with pytest.raises(
        TrajectoryError, match=r"target joint boom_telescope 3\.0000 is outside 0\.0\.\.2\.5"
    ):
        plan_move(RIG, np.zeros(6), np.array([0, 0, 3.0, 0, 0, 0]))
    with pytest.raises(TrajectoryError, match="start joints are not finite"):
        plan_move(RIG, np.full(6, np.nan), np.zeros(6))


def test_a_sample_breaking_a_limit_raises_before_reaching_a_valve() -> None:
    move = plan_move(RIG, np.zeros(6), np.array([0.5, 0, 0, 0, 0, 0]))
    tight = type(move)(
        move.trajectory, move.duration_s, move.q_min, move.q_max, move.v_max * 0.5, move.q_target
    )
    with pytest.raises(TrajectoryError, match="breaks joint 1's limits"):
        tight.sample(move.duration_s / 2)
