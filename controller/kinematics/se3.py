"""Rigid-body algebra on SE(3): skew, exponential, logarithm, adjoint, inverse.

Conventions follow Lynch and Park, *Modern Robotics* (2017), which the paper cites: a twist is
``V = (ω, v)`` with the angular part first, ``[V] = [[ [ω], v ], [0, 0]]``, and a screw axis ``S``
is a unit twist (``|ω| = 1`` for a revolute joint, ``ω = 0, |v| = 1`` for a prismatic one).

Every function is compiled with numba (``nopython``), so the inverse-kinematics loop that calls
them runs without the interpreter; they take and return plain ``float64`` numpy arrays and can be
called from Python exactly like numpy code. The ``*_into`` forms write into a caller's array so
the solver loop allocates nothing; the plain forms wrap them. None reads a clock or does I/O.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def skew(w: np.ndarray) -> np.ndarray:
    """``[w]``: the 3×3 skew-symmetric matrix with ``[w] x = w × x``.

    Example: ``skew([1, 2, 3]) = [[0, -3, 2], [3, 0, -1], [-2, 1, 0]]``.
    """
    out = np.zeros((3, 3))
    out[0, 1] = -w[2]
    out[0, 2] = w[1]
    out[1, 0] = w[2]
    out[1, 2] = -w[0]
    out[2, 0] = -w[1]
    out[2, 1] = w[0]
    return out


@njit(cache=True)
def exp6_into(S: np.ndarray, theta: float, out: np.ndarray) -> None:
    """Write ``e^{[S]θ}`` into the 4×4 ``out``; see :func:`exp6`."""
    w0, w1, w2 = S[0], S[1], S[2]
    v0, v1, v2 = S[3], S[4], S[5]
    out[3, 0] = 0.0
    out[3, 1] = 0.0
    out[3, 2] = 0.0
    out[3, 3] = 1.0
    if w0 * w0 + w1 * w1 + w2 * w2 < 1e-12:
        for i in range(3):
            for j in range(3):
                out[i, j] = 1.0 if i == j else 0.0
        out[0, 3] = v0 * theta
        out[1, 3] = v1 * theta
        out[2, 3] = v2 * theta
        return
    s = math.sin(theta)
    c1 = 1.0 - math.cos(theta)
    ts = theta - s
    # [ω]² = ω ωᵀ − I for a unit ω.
    a00 = w0 * w0 - 1.0
    a11 = w1 * w1 - 1.0
    a22 = w2 * w2 - 1.0
    a01 = w0 * w1
    a02 = w0 * w2
    a12 = w1 * w2
    out[0, 0] = 1.0 + c1 * a00
    out[0, 1] = -s * w2 + c1 * a01
    out[0, 2] = s * w1 + c1 * a02
    out[1, 0] = s * w2 + c1 * a01
    out[1, 1] = 1.0 + c1 * a11
    out[1, 2] = -s * w0 + c1 * a12
    out[2, 0] = -s * w1 + c1 * a02
    out[2, 1] = s * w0 + c1 * a12
    out[2, 2] = 1.0 + c1 * a22
    # G(θ) v with G = I θ + (1 − cos θ)[ω] + (θ − sin θ)[ω]².
    out[0, 3] = theta * v0 + c1 * (-w2 * v1 + w1 * v2) + ts * (a00 * v0 + a01 * v1 + a02 * v2)
    out[1, 3] = theta * v1 + c1 * (w2 * v0 - w0 * v2) + ts * (a01 * v0 + a11 * v1 + a12 * v2)
    out[2, 3] = theta * v2 + c1 * (-w1 * v0 + w0 * v1) + ts * (a02 * v0 + a12 * v1 + a22 * v2)


@njit(cache=True)
def exp6(S: np.ndarray, theta: float) -> np.ndarray:
    """``e^{[S]θ}`` for a screw axis ``S = (ω, v)`` and joint value ``θ`` (rad or m).

    Revolute (``|ω| = 1``), Rodrigues' formula and Modern Robotics eq. 3.88::

        R = I + sin θ [ω] + (1 − cos θ) [ω]²
        p = (I θ + (1 − cos θ) [ω] + (θ − sin θ) [ω]²) v

    Prismatic (``ω = 0``): ``R = I``, ``p = v θ``.

    Example: ``S = (0, 0, 1, 0, 0, 0)``, ``θ = π/2`` is a quarter turn about ``z`` through the
    origin: ``R = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]``, ``p = 0``.
    """
    out = np.empty((4, 4))
    exp6_into(S, theta, out)
    return out


@njit(cache=True)
def mul_se3_into(A: np.ndarray, B: np.ndarray, out: np.ndarray) -> None:
    """``out = A B`` for rigid transforms (bottom rows ``0 0 0 1``); ``out`` may not alias."""
    for i in range(3):
        a0 = A[i, 0]
        a1 = A[i, 1]
        a2 = A[i, 2]
        out[i, 0] = a0 * B[0, 0] + a1 * B[1, 0] + a2 * B[2, 0]
        out[i, 1] = a0 * B[0, 1] + a1 * B[1, 1] + a2 * B[2, 1]
        out[i, 2] = a0 * B[0, 2] + a1 * B[1, 2] + a2 * B[2, 2]
        out[i, 3] = a0 * B[0, 3] + a1 * B[1, 3] + a2 * B[2, 3] + A[i, 3]
    out[3, 0] = 0.0
    out[3, 1] = 0.0
    out[3, 2] = 0.0
    out[3, 3] = 1.0


@njit(cache=True)
def inv_mul_se3_into(A: np.ndarray, B: np.ndarray, out: np.ndarray) -> None:
    """``out = A⁻¹ B = [[Rₐᵀ R_b, Rₐᵀ (p_b − pₐ)], [0, 1]]`` without forming ``A⁻¹``."""
    for i in range(3):
        for j in range(3):
            out[i, j] = A[0, i] * B[0, j] + A[1, i] * B[1, j] + A[2, i] * B[2, j]
        out[i, 3] = (
            A[0, i] * (B[0, 3] - A[0, 3])
            + A[1, i] * (B[1, 3] - A[1, 3])
            + A[2, i] * (B[2, 3] - A[2, 3])
        )
    out[3, 0] = 0.0
    out[3, 1] = 0.0
    out[3, 2] = 0.0
    out[3, 3] = 1.0


@njit(cache=True)
def inv_se3(T: np.ndarray) -> np.ndarray:
    """``T⁻¹ = [[Rᵀ, −Rᵀ p], [0, 1]]`` for ``T = [[R, p], [0, 1]]``."""
    out = np.empty((4, 4))
    inv_mul_se3_into(T, np.eye(4), out)
    return out


@njit(cache=True)
def adjoint_apply_into(T: np.ndarray, V: np.ndarray, out: np.ndarray) -> None:
    """``out = Ad_T V = (R ω, p × (R ω) + R v)``: eq. 12 applied without the 6×6 matrix."""
    rw0 = T[0, 0] * V[0] + T[0, 1] * V[1] + T[0, 2] * V[2]
    rw1 = T[1, 0] * V[0] + T[1, 1] * V[1] + T[1, 2] * V[2]
    rw2 = T[2, 0] * V[0] + T[2, 1] * V[1] + T[2, 2] * V[2]
    p0 = T[0, 3]
    p1 = T[1, 3]
    p2 = T[2, 3]
    out[0] = rw0
    out[1] = rw1
    out[2] = rw2
    out[3] = p1 * rw2 - p2 * rw1 + T[0, 0] * V[3] + T[0, 1] * V[4] + T[0, 2] * V[5]
    out[4] = p2 * rw0 - p0 * rw2 + T[1, 0] * V[3] + T[1, 1] * V[4] + T[1, 2] * V[5]
    out[5] = p0 * rw1 - p1 * rw0 + T[2, 0] * V[3] + T[2, 1] * V[4] + T[2, 2] * V[5]


@njit(cache=True)
def adjoint(T: np.ndarray) -> np.ndarray:
    """The 6×6 adjoint (paper eq. 12): ``Ad_T = [[R, 0], [[p] R, R]]``.

    It maps a twist in the frame of ``T`` to the frame ``T`` is expressed in:
    ``V_s = Ad_T V_b`` (paper eq. 10).
    """
    out = np.zeros((6, 6))
    P = skew(T[:3, 3])
    for i in range(3):
        for j in range(3):
            out[i, j] = T[i, j]
            out[3 + i, 3 + j] = T[i, j]
            out[3 + i, j] = P[i, 0] * T[0, j] + P[i, 1] * T[1, j] + P[i, 2] * T[2, j]
    return out


@njit(cache=True)
def log6_into(T: np.ndarray, out: np.ndarray) -> None:
    """Write the twist ``log(T)`` into the 6-vector ``out``; see :func:`log6`."""
    tr = T[0, 0] + T[1, 1] + T[2, 2]
    cos_t = min(1.0, max(-1.0, (tr - 1.0) / 2.0))
    # The angle from both sine and cosine stays accurate near 0 and near π.
    sw0 = T[2, 1] - T[1, 2]
    sw1 = T[0, 2] - T[2, 0]
    sw2 = T[1, 0] - T[0, 1]
    sin_t = 0.5 * math.sqrt(sw0 * sw0 + sw1 * sw1 + sw2 * sw2)
    theta = math.atan2(sin_t, cos_t)
    p0 = T[0, 3]
    p1 = T[1, 3]
    p2 = T[2, 3]
    if theta < 1e-9:
        out[0] = 0.0
        out[1] = 0.0
        out[2] = 0.0
        out[3] = p0
        out[4] = p1
        out[5] = p2
        return
    if sin_t > 1e-6 or cos_t > 0.0:
        k = 1.0 / (2.0 * sin_t)
        w0 = sw0 * k
        w1 = sw1 * k
        w2 = sw2 * k
    else:
        # θ ≈ π: R + I = 2 ω ωᵀ; the column with the largest diagonal is best conditioned.
        i = 0
        if T[1, 1] > T[i, i]:
            i = 1
        if T[2, 2] > T[i, i]:
            i = 2
        c0 = T[0, i] + (1.0 if i == 0 else 0.0)
        c1 = T[1, i] + (1.0 if i == 1 else 0.0)
        c2 = T[2, i] + (1.0 if i == 2 else 0.0)
        n = math.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
        w0 = c0 / n
        w1 = c1 / n
        w2 = c2 / n
        if w0 * sw0 + w1 * sw1 + w2 * sw2 < 0.0:
            w0 = -w0
            w1 = -w1
            w2 = -w2
    # v θ = G⁻¹(θ) p θ with G⁻¹ = I/θ − [ω]/2 + (1/θ − cot(θ/2)/2) [ω]².
    # Series below 1e-3 rad, where the difference of two large terms would cancel.
    g = (
        theta / 12.0 + theta**3 / 720.0
        if theta < 1e-3
        else 1.0 / theta - 0.5 / math.tan(theta / 2.0)
    )
    wp = w0 * p0 + w1 * p1 + w2 * p2
    # [ω] p = ω × p;  [ω]² p = ω (ω · p) − p.
    x0 = w1 * p2 - w2 * p1
    x1 = w2 * p0 - w0 * p2
    x2 = w0 * p1 - w1 * p0
    out[0] = w0 * theta
    out[1] = w1 * theta
    out[2] = w2 * theta
    out[3] = (p0 / theta - 0.5 * x0 + g * (w0 * wp - p0)) * theta
    out[4] = (p1 / theta - 0.5 * x1 + g * (w1 * wp - p1)) * theta
    out[5] = (p2 / theta - 0.5 * x2 + g * (w2 * wp - p2)) * theta


@njit(cache=True)
def log6(T: np.ndarray) -> np.ndarray:
    """The twist ``V = (ω θ, v θ)`` with ``e^{[V]} = T`` (paper eq. 7; Modern Robotics §3.3.3.2).

    With ``cos θ = (tr R − 1)/2``::

        [ω] θ = θ / (2 sin θ) (R − Rᵀ)
        v θ   = (I/θ − [ω]/2 + (1/θ − cot(θ/2)/2) [ω]²) p · θ

    For ``θ → 0`` it returns ``(0, p)``; for ``θ → π`` the axis comes from ``R + I``.
    Example: ``log6(exp6(S, θ)) = S θ`` for ``|θ| < π``.
    """
    out = np.empty(6)
    log6_into(T, out)
    return out
