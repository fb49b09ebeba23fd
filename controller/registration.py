"""Rigid registration of surveyed targets (Kabsch/Umeyama, no scale) and what its error does at a hole.

Given points ``a_i`` in frame A and the same points ``b_i`` measured in frame B, with weights
``w_i = 1/σ_i²``, find ``T_B_A = (R, t)`` minimising ``Σ w_i ‖R a_i + t − b_i‖²``:

    ā = Σ w a / Σ w,  b̄ = Σ w b / Σ w,  H = Σ w (a − ā)(b − b̄)ᵀ = U S Vᵀ
    R = V diag(1, 1, det(V Uᵀ)) Uᵀ   (det R = +1: never a reflection),  t = b̄ − R ā

Uncertainty, to first order for independent isotropic errors σ_i on either side: the fitted
transform is off by a small rotation δθ about the weighted centroid ``b̄`` and a shift δt with

    Cov(δθ) = (Σ w_i ([q_i]ᵀ[q_i]))⁻¹ = (Σ w_i (‖q_i‖² I − q_i q_iᵀ))⁻¹,   q_i = b_i − b̄
    Cov(δt) = I / Σ w_i,

so a point ``y`` (in B) mapped by it is off by ``δθ × (y − b̄) + δt`` with covariance
``[r]ₓ Cov(δθ) [r]ₓᵀ + I / Σ w``, ``r = y − b̄``. The further a hole is from the targets' centroid,
the more the rotation error is amplified there.

Pure numpy: no I/O, no clock.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RigidFit:
    """``T_B_A`` fitted from matched points, with residuals and the data for uncertainty."""

    T: np.ndarray
    """4×4, maps frame-A points into frame B."""
    residuals: np.ndarray
    """``(n, 3)``: ``T a_i − b_i`` in frame B, metres."""
    centroid_b: np.ndarray
    cov_rotation: np.ndarray
    """3×3 covariance of the small rotation error δθ, rad²."""
    weight_sum: float
    """``Σ 1/σ²``; the translation covariance is ``I / weight_sum``."""

    @property
    def rms_m(self) -> float:
        return float(np.sqrt(np.mean(np.sum(self.residuals**2, axis=1))))

    def point_covariance(self, points_b: np.ndarray) -> np.ndarray:
        """``(k, 3, 3)`` covariance (m²) of where points ``y`` (frame B) land, from the fit alone."""
        r = np.atleast_2d(points_b) - self.centroid_b
        X = _skew_many(r)
        return X @ self.cov_rotation @ np.transpose(X, (0, 2, 1)) + np.eye(3) / self.weight_sum


def _skew_many(r: np.ndarray) -> np.ndarray:
    out = np.zeros((r.shape[0], 3, 3))
    out[:, 0, 1], out[:, 0, 2] = -r[:, 2], r[:, 1]
    out[:, 1, 0], out[:, 1, 2] = r[:, 2], -r[:, 0]
    out[:, 2, 0], out[:, 2, 1] = -r[:, 1], r[:, 0]
    return out


def fit_rigid(points_a: np.ndarray, points_b: np.ndarray, sigma_m: np.ndarray) -> RigidFit:
    """Weighted Kabsch with det(R) = +1. Callers check count and geometry first."""
    a = np.asarray(points_a, dtype=np.float64)
    b = np.asarray(points_b, dtype=np.float64)
    w = 1.0 / np.asarray(sigma_m, dtype=np.float64) ** 2
    W = w.sum()
    a_bar = (w[:, None] * a).sum(axis=0) / W
    b_bar = (w[:, None] * b).sum(axis=0) / W
    H = (w[:, None] * (a - a_bar)).T @ (b - b_bar)
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(Vt.T @ U.T)) or 1.0
    R = Vt.T @ np.diag([1.0, 1.0, d]) @ U.T
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = b_bar - R @ a_bar
    residuals = a @ R.T + T[:3, 3] - b
    q = b - b_bar
    A = np.einsum("i,ij,ik->jk", w, q, q)
    A = np.eye(3) * np.trace(A) - A  # Σ w (‖q‖² I − q qᵀ)
    return RigidFit(
        T=T,
        residuals=residuals,
        centroid_b=b_bar,
        cov_rotation=np.linalg.inv(A),
        weight_sum=float(W),
    )


def line_spread_m(points: np.ndarray) -> float:
    """RMS distance of the points from their best-fit line: ``√((s2² + s3²)/n)`` of the centred set.

    Zero for collinear points; the rotation about that line is then undetermined.
    """
    p = np.asarray(points, dtype=np.float64)
    s = np.linalg.svd(p - p.mean(axis=0), compute_uv=False)
    return float(np.sqrt(np.sum(s[1:] ** 2) / len(p)))


def transform_points(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``T p`` for ``(k, 3)`` points."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    return p @ T[:3, :3].T + T[:3, 3]
