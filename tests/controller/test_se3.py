"""SE(3) algebra: algebraic laws and agreement with the modern_robotics reference."""

from __future__ import annotations

import math

import modern_robotics as mr
import numpy as np
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from controller.kinematics import adjoint, exp6, inv_se3, log6, skew

unit = st.floats(-1, 1, allow_nan=False)
vec3 = arrays(np.float64, 3, elements=st.floats(-10, 10, allow_nan=False))


def _screw(w: np.ndarray, v: np.ndarray, revolute: bool) -> np.ndarray:
    if revolute:
        n = np.linalg.norm(w)
        w = w / n if n > 1e-3 else np.array([0.0, 0.0, 1.0])
        return np.r_[w, v]
    n = np.linalg.norm(v)
    return np.r_[np.zeros(3), v / n if n > 1e-3 else np.array([1.0, 0.0, 0.0])]


def test_skew_is_the_cross_product() -> None:
    assert np.array_equal(skew(np.array([1.0, 2.0, 3.0])), [[0, -3, 2], [3, 0, -1], [-2, 1, 0]])
    a, b = np.array([0.3, -1.0, 2.0]), np.array([4.0, 0.5, -0.2])
    assert np.allclose(skew(a) @ b, np.cross(a, b))


def test_quarter_turn_about_z() -> None:
    T = exp6(np.array([0.0, 0, 1, 0, 0, 0]), math.pi / 2)
    assert np.allclose(T[:3, :3], [[0, -1, 0], [1, 0, 0], [0, 0, 1]])
    assert np.allclose(T[:3, 3], 0)


@given(vec3, vec3, st.floats(-3.0, 3.0), st.booleans())
def test_exp6_matches_modern_robotics(
    w: np.ndarray, v: np.ndarray, theta: float, rev: bool
) -> None:
    S = _screw(w, v, rev)
    theta = 0.0 if abs(theta) < 1e-5 else theta  # modern_robotics rounds |θ| < 1e-6 to 0
    ours = exp6(S, theta)
    ref = mr.MatrixExp6(mr.VecTose3(S * theta))
    assert np.allclose(ours, ref, atol=1e-12)


@given(vec3, vec3, st.floats(-3.1, 3.1), st.booleans())
def test_log6_inverts_exp6(w: np.ndarray, v: np.ndarray, theta: float, rev: bool) -> None:
    S = _screw(w, v, rev)
    T = exp6(S, theta)
    V = log6(T)
    assert np.allclose(exp6(V / theta, theta) if abs(theta) > 1e-9 else T, T, atol=1e-9)
    if rev and abs(theta) < 3.1:
        assert np.allclose(V, S * theta, atol=1e-8)


def test_log6_near_pi_and_zero() -> None:
    S = np.array([0.0, 1.0, 0.0, -2.182, 0.0, 5.529])
    for theta in (math.pi - 1e-9, math.pi, 1e-12, 0.0):
        T = exp6(S, theta)
        assert np.allclose(mr.MatrixExp6(mr.VecTose3(log6(T))), T, atol=1e-8)


@given(vec3, vec3, st.floats(-3, 3), vec3)
def test_adjoint_laws(w: np.ndarray, v: np.ndarray, theta: float, p: np.ndarray) -> None:
    T = exp6(_screw(w, v, True), theta)
    T[:3, 3] += p
    assert np.allclose(adjoint(T), mr.Adjoint(T), atol=1e-12)
    # Ad_{T⁻¹} = (Ad_T)⁻¹ and T T⁻¹ = I.
    assert np.allclose(adjoint(inv_se3(T)) @ adjoint(T), np.eye(6), atol=1e-9)
    assert np.allclose(T @ inv_se3(T), np.eye(4), atol=1e-12)
