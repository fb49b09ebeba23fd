"""Forward kinematics and the space Jacobian of the ZETA X against modern_robotics and finite differences."""

from __future__ import annotations

import modern_robotics as mr
import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from controller.kinematics import exp6, fk, fk_and_jacobian, jacobian_space, link_poses, log6
from controller.rig_model import RigModel, load_rig

RIG = load_rig()
joint_vectors = st.tuples(*[st.floats(j.min, j.max) for j in RIG.joints]).map(np.array)


def _outside_mr_shortcut(q: np.ndarray) -> np.ndarray:
    """modern_robotics treats |θ| < 1e-6 as exactly 0 (its NearZero), an error of up to 1e-6 × the
    lever arm; keep the reference comparison out of that band (our exp6 is exact there)."""
    return np.where(np.abs(q) < 1e-5, 0.0, q)


def test_home_is_M(rig: RigModel) -> None:
    assert np.allclose(fk(rig.screws_s, rig.M, np.zeros(6)), rig.M)


def test_paper_fact_parallel_feed(rig: RigModel) -> None:
    """controller/rigs/README.md: with θ4 = 0, θ5 = −θ2 and θ6 = −θ1 keep the feed parallel to x."""
    T = fk(rig.screws_s, rig.M, np.array([0.3, 0.2, 1.0, 0.0, -0.2, -0.3]))
    assert np.allclose(T[:3, :3], np.eye(3), atol=1e-12)


def test_positive_lift_lowers_the_boom(rig: RigModel) -> None:
    T = fk(rig.screws_s, rig.M, np.array([0.0, 0.2, 0.0, 0.0, 0.0, 0.0]))
    assert T[2, 3] < rig.M[2, 3]


@given(joint_vectors)
def test_fk_and_jacobian_match_modern_robotics(q: np.ndarray) -> None:
    q = _outside_mr_shortcut(q)
    S, M = RIG.screws_s, RIG.M
    T, J = fk_and_jacobian(S, M, q)
    assert np.allclose(T, mr.FKinSpace(M, S.T, q), atol=1e-12)
    assert np.allclose(J, mr.JacobianSpace(S.T, q), atol=1e-12)
    assert np.allclose(jacobian_space(S, q), J)


@given(joint_vectors)
def test_jacobian_matches_finite_differences(q: np.ndarray) -> None:
    """Column i of J_s is the space twist of dT/dθi: [V_s] = (dT/dθi) T⁻¹ (eq. 13)."""
    S, M = RIG.screws_s, RIG.M
    J = jacobian_space(S, q)
    T = fk(S, M, q)
    h = 1e-6
    for i in range(6):
        dq = np.zeros(6)
        dq[i] = h
        Tp, Tm = fk(S, M, q + dq), fk(S, M, q - dq)
        # Twist from the central difference, via log of the relative motion in F_s.
        V = (log6(Tp @ np.linalg.inv(T)) - log6(Tm @ np.linalg.inv(T))) / (2 * h)
        assert np.allclose(J[:, i], V, atol=1e-6), i


@given(joint_vectors)
def test_link_poses_chain(q: np.ndarray) -> None:
    S, M = RIG.screws_s, RIG.M
    poses = link_poses(S, M, q, RIG.origins_s)
    assert poses.shape == (8, 4, 4)
    assert np.allclose(poses[0], np.eye(4))
    assert np.allclose(poses[-1], fk(S, M, q))
    # Joint i's frame origin moves only with joints 1..i.
    acc = np.eye(4)
    for i in range(6):
        acc = acc @ exp6(S[i], q[i])
        assert np.allclose(poses[i + 1][:3, 3], (acc @ np.r_[RIG.origins_s[i], 1.0])[:3])
    # Revolute joint i's origin lies on its moved axis: frame i and i+1's joints are connected.
    assert np.allclose(poses[4][:3, 3], poses[5][:3, 3])  # axes 4 and 5 meet at the boom tip
