"""Forward kinematics and the space Jacobian of a serial chain in Product-of-Exponentials form.

Frames: every pose here is ``T_rig_<frame>``: it maps points of the named frame into the rig's
space frame F_s (on the ground between the stabiliser legs; x forward, y left, z up).
``screws_s`` is the ``(n, 6)`` array of screw axes in F_s at home, ``M`` the home pose of the
end-effector (the feeder slew frame F_fs), ``q`` the joint values (rad for revolute, m for
prismatic), all in the paper's joint order.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from controller.kinematics.se3 import adjoint_apply_into, exp6_into, mul_se3_into


@njit(cache=True)
def fk_and_jacobian_into(
    screws_s: np.ndarray, M: np.ndarray, q: np.ndarray, T_out: np.ndarray, J_out: np.ndarray
) -> None:
    """Write ``T(θ)`` (eq. 1) into ``T_out`` and ``J_s(θ)`` (eqs. 14–15) into ``J_out``.

    ``J_s1 = S1`` and ``J_si = Ad_{e^{[S1]θ1} ⋯ e^{[S(i−1)]θ(i−1)}} S_i``: the accumulated product
    is the one eq. 1 needs, so both come from one pass over the chain.
    """
    n = screws_s.shape[0]
    acc = np.eye(4)
    step = np.empty((4, 4))
    tmp = np.empty((4, 4))
    col = np.empty(6)
    for i in range(n):
        adjoint_apply_into(acc, screws_s[i], col)
        for r in range(6):
            J_out[r, i] = col[r]
        exp6_into(screws_s[i], q[i], step)
        mul_se3_into(acc, step, tmp)
        acc[:, :] = tmp
    mul_se3_into(acc, M, T_out)


@njit(cache=True)
def fk_and_jacobian(screws_s: np.ndarray, M: np.ndarray, q: np.ndarray) -> tuple:
    """``(T(θ), J_s(θ))``: eq. 1 and eqs. 14–15 in one pass (see :func:`fk_and_jacobian_into`)."""
    T = np.empty((4, 4))
    J = np.empty((6, screws_s.shape[0]))
    fk_and_jacobian_into(screws_s, M, q, T, J)
    return T, J


@njit(cache=True)
def fk(screws_s: np.ndarray, M: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Paper eq. 1: ``T(θ) = e^{[S1]θ1} e^{[S2]θ2} ⋯ e^{[Sn]θn} M`` (``T_rig_fs``)."""
    return fk_and_jacobian(screws_s, M, q)[0]


@njit(cache=True)
def jacobian_space(screws_s: np.ndarray, q: np.ndarray) -> np.ndarray:
    """The space Jacobian ``J_s(θ)`` (6×n), paper eqs. 14–15; ``V_s = J_s θ̇`` (eq. 13)."""
    return fk_and_jacobian(screws_s, np.eye(4), q)[1]


@njit(cache=True)
def link_poses(
    screws_s: np.ndarray, M: np.ndarray, q: np.ndarray, origins_s: np.ndarray
) -> np.ndarray:
    """Poses of the base, of every joint frame, and of the end-effector, for drawing the boom.

    Joint ``i``'s frame sits at home at ``origins_s[i]`` (a point on its axis) with the rig's
    orientation, and moves with joints ``1..i``:
    ``T_rig_i(θ) = e^{[S1]θ1} ⋯ e^{[Si]θi} · Trans(origin_i)``.
    Returns an ``(n + 2, 4, 4)`` array: base (identity), joints 1..n, then ``T(θ)`` of eq. 1.
    """
    n = screws_s.shape[0]
    out = np.zeros((n + 2, 4, 4))
    out[0] = np.eye(4)
    acc = np.eye(4)
    step = np.empty((4, 4))
    tmp = np.empty((4, 4))
    home = np.eye(4)
    for i in range(n):
        exp6_into(screws_s[i], q[i], step)
        mul_se3_into(acc, step, tmp)
        acc[:, :] = tmp
        home[0, 3] = origins_s[i, 0]
        home[1, 3] = origins_s[i, 1]
        home[2, 3] = origins_s[i, 2]
        mul_se3_into(acc, home, tmp)
        out[i + 1] = tmp
    mul_se3_into(acc, M, tmp)
    out[n + 1] = tmp
    return out


@njit(cache=True)
def link_poses_many(
    screws_s: np.ndarray, M: np.ndarray, q: np.ndarray, origins_s: np.ndarray
) -> np.ndarray:
    """:func:`link_poses` at each row of ``q`` (N×n): an ``(N, n + 2, 4, 4)`` array."""
    out = np.empty((q.shape[0], screws_s.shape[0] + 2, 4, 4))
    for k in range(q.shape[0]):
        out[k] = link_poses(screws_s, M, np.ascontiguousarray(q[k]), origins_s)
    return out
