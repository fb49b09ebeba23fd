"""Damped least-squares Newton–Raphson inverse kinematics (paper section 4, eqs. 2–16).

One iteration, with ``T(θ)`` from eq. 1 and ``T_hole`` the target pose ``T_rig_fs``::

    [V_b] = log(T(θ_i)⁻¹ T_hole)                          (6, 7)
    V_s   = Ad_{T(θ_i)} V_b                               (10)
    θ_i+1 = θ_i + J_sᵀ (J_s J_sᵀ + λ² I)⁻¹ V_s            (5, 16)

The paper stops on the space twist, ``‖ω_s‖ < ε_ω`` and ``‖v_s‖ < ε_v`` (eqs. 3–4). ``v_s`` is the
velocity of the point of the moving body at the rig origin, so at a hole 10 m away it carries about
ten times the angular error; a driller cares about the collar. The default stop is therefore stated
at the hole: the collar point (on the feed axis, ``standoff_m`` ahead of the feeder slew frame)
within ``collar_tol_m``, the feed axis within ``axis_tol_rad`` and the roll about it within
``roll_tol_rad``. ``StopRule.TWIST`` gives the paper's test unchanged.

The loop is compiled with numba and never raises: it returns a status code, and the Python wrapper
turns it into an :class:`IKResult`.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from controller.kinematics.chain import fk_and_jacobian_into
from controller.kinematics.dense import cholesky_solve_into
from controller.kinematics.se3 import adjoint_apply_into, inv_mul_se3_into, log6_into

STATUS_CONVERGED = 0
STATUS_MAX_ITERATIONS = 1
STATUS_NON_FINITE = 2

STATUS_REASONS = {
    STATUS_CONVERGED: "converged",
    STATUS_MAX_ITERATIONS: "did not converge within the iteration limit",
    STATUS_NON_FINITE: "numerical failure (non-finite step)",
}


class StopRule(enum.IntEnum):
    """Which termination test the solver applies."""

    COLLAR = 0
    """Collar position (m), feed-axis angle (rad) and roll (rad) at the hole: what a driller means."""
    TWIST = 1
    """The paper's eqs. 3–4 on the space twist: ``‖ω_s‖ < ε_ω`` and ``‖v_s‖ < ε_v``."""


@dataclass(frozen=True)
class IKSettings:
    """Solver parameters; the defaults live in the rig file's ``[ik]`` table."""

    damping: float = 1e-3
    """λ of eq. 16 (units of the Jacobian's entries: 1 for rotations, m for translations)."""
    max_iterations: int = 50
    stop: StopRule = StopRule.COLLAR
    collar_tol_m: float = 1e-4
    axis_tol_rad: float = 1e-5
    roll_tol_rad: float = 1e-4
    eps_omega: float = 1e-6
    """ε_ω of eq. 3, rad."""
    eps_v: float = 1e-5
    """ε_v of eq. 4, m."""


@dataclass(frozen=True)
class IKResult:
    """Outcome of one solve; ``q`` is the last iterate whether or not it converged."""

    converged: bool
    q: np.ndarray
    iterations: int
    collar_error_m: float
    axis_error_rad: float
    roll_error_rad: float
    omega_s_norm: float
    v_s_norm: float
    reason: str


@njit(cache=True)
def _pose_errors(T: np.ndarray, T_target: np.ndarray, standoff_m: float) -> tuple:
    """Collar error (m), feed-axis angle (rad) and roll about the axis (rad) of ``T`` vs target.

    Collar point ``c = p + d x̂`` with ``x̂`` the feed axis (first column of ``R``) and ``d`` the
    standoff. Axis angle ``atan2(‖x̂ × x̂_t‖, x̂ · x̂_t)``; roll ``atan2(ẑ · ŷ_t, ŷ · ŷ_t)``.
    """
    collar2 = 0.0
    for i in range(3):
        d = (T[i, 3] + standoff_m * T[i, 0]) - (T_target[i, 3] + standoff_m * T_target[i, 0])
        collar2 += d * d
    cx = T[1, 0] * T_target[2, 0] - T[2, 0] * T_target[1, 0]
    cy = T[2, 0] * T_target[0, 0] - T[0, 0] * T_target[2, 0]
    cz = T[0, 0] * T_target[1, 0] - T[1, 0] * T_target[0, 0]
    dot_x = T[0, 0] * T_target[0, 0] + T[1, 0] * T_target[1, 0] + T[2, 0] * T_target[2, 0]
    axis = math.atan2(math.sqrt(cx * cx + cy * cy + cz * cz), dot_x)
    y_y = T[0, 1] * T_target[0, 1] + T[1, 1] * T_target[1, 1] + T[2, 1] * T_target[2, 1]
    z_y = T[0, 2] * T_target[0, 1] + T[1, 2] * T_target[1, 1] + T[2, 2] * T_target[2, 1]
    roll = abs(math.atan2(z_y, y_y))
    return math.sqrt(collar2), axis, roll


@njit(cache=True)
def solve_kernel(
    screws_s: np.ndarray,
    M: np.ndarray,
    T_target: np.ndarray,
    q0: np.ndarray,
    standoff_m: float,
    damping: float,
    max_iterations: int,
    stop: int,
    collar_tol_m: float,
    axis_tol_rad: float,
    roll_tol_rad: float,
    eps_omega: float,
    eps_v: float,
) -> tuple:
    """The compiled Newton–Raphson loop. Returns ``(q, iterations, status, errors[5])``.

    ``errors`` = collar (m), axis (rad), roll (rad), ``‖ω_s‖``, ``‖v_s‖`` at the returned ``q``.
    """
    n = screws_s.shape[0]
    q = q0.copy()
    errors = np.full(5, np.nan)
    lam2 = damping * damping
    status = STATUS_MAX_ITERATIONS
    iterations = 0
    T = np.empty((4, 4))
    J = np.empty((6, n))
    T_err = np.empty((4, 4))
    V_b = np.empty(6)
    V_s = np.empty(6)
    A = np.empty((6, 6))
    L = np.empty((6, 6))
    x = np.empty(6)
    for it in range(max_iterations + 1):
        fk_and_jacobian_into(screws_s, M, q, T, J)
        inv_mul_se3_into(T, T_target, T_err)
        log6_into(T_err, V_b)
        adjoint_apply_into(T, V_b, V_s)
        w2 = V_s[0] ** 2 + V_s[1] ** 2 + V_s[2] ** 2
        v2 = V_s[3] ** 2 + V_s[4] ** 2 + V_s[5] ** 2
        collar, axis, roll = _pose_errors(T, T_target, standoff_m)
        errors[0] = collar
        errors[1] = axis
        errors[2] = roll
        errors[3] = math.sqrt(w2)
        errors[4] = math.sqrt(v2)
        iterations = it
        if not (math.isfinite(w2) and math.isfinite(v2) and math.isfinite(collar)):
            status = STATUS_NON_FINITE
            break
        if stop == 0:
            done = collar <= collar_tol_m and axis <= axis_tol_rad and roll <= roll_tol_rad
        else:
            done = errors[3] < eps_omega and errors[4] < eps_v
        if done:
            status = STATUS_CONVERGED
            break
        if it == max_iterations:
            break
        # Eq. 16: Δθ = Jᵀ (J Jᵀ + λ² I)⁻¹ V_s, solved by Cholesky rather than by an inverse.
        for i in range(6):
            for j in range(i + 1):
                acc = 0.0
                for r in range(n):
                    acc += J[i, r] * J[j, r]
                A[i, j] = acc
                A[j, i] = acc
            A[i, i] += lam2
        if not cholesky_solve_into(A, V_s, L, x):
            status = STATUS_NON_FINITE
            break
        for r in range(n):
            acc = 0.0
            for i in range(6):
                acc += J[i, r] * x[i]
            q[r] += acc
    return q, iterations, status, errors


@njit(cache=True)
def solve_many_kernel(
    screws_s: np.ndarray,
    M: np.ndarray,
    T_targets: np.ndarray,
    seeds: np.ndarray,
    standoffs_m: np.ndarray,
    damping: float,
    max_iterations: int,
    stop: int,
    collar_tol_m: float,
    axis_tol_rad: float,
    roll_tol_rad: float,
    eps_omega: float,
    eps_v: float,
) -> tuple:
    """``solve_kernel`` over ``k`` targets; if a seed fails, retry from the previous solution.

    Returns ``(q (k, n), iterations (k,), status (k,), errors (k, 5))``.
    """
    k = T_targets.shape[0]
    n = screws_s.shape[0]
    q_out = np.zeros((k, n))
    it_out = np.zeros(k, dtype=np.int64)
    st_out = np.zeros(k, dtype=np.int64)
    err_out = np.zeros((k, 5))
    have_prev = False
    prev = np.zeros(n)
    for h in range(k):
        q, it, st, err = solve_kernel(
            screws_s,
            M,
            T_targets[h],
            seeds[h],
            standoffs_m[h],
            damping,
            max_iterations,
            stop,
            collar_tol_m,
            axis_tol_rad,
            roll_tol_rad,
            eps_omega,
            eps_v,
        )
        if st != STATUS_CONVERGED and have_prev:
            q2, it2, st2, err2 = solve_kernel(
                screws_s,
                M,
                T_targets[h],
                prev,
                standoffs_m[h],
                damping,
                max_iterations,
                stop,
                collar_tol_m,
                axis_tol_rad,
                roll_tol_rad,
                eps_omega,
                eps_v,
            )
            it2 += it
            if st2 == STATUS_CONVERGED:
                q, it, st, err = q2, it2, st2, err2
        if st == STATUS_CONVERGED:
            prev = q.copy()
            have_prev = True
        q_out[h] = q
        it_out[h] = it
        st_out[h] = st
        err_out[h] = err
    return q_out, it_out, st_out, err_out


def _settings_args(s: IKSettings) -> tuple:
    return (
        float(s.damping),
        int(s.max_iterations),
        int(s.stop),
        float(s.collar_tol_m),
        float(s.axis_tol_rad),
        float(s.roll_tol_rad),
        float(s.eps_omega),
        float(s.eps_v),
    )


def solve_ik(
    screws_s: np.ndarray,
    M: np.ndarray,
    T_target: np.ndarray,
    q0: np.ndarray,
    standoff_m: float = 0.0,
    settings: IKSettings | None = None,
) -> IKResult:
    """Solve ``T(θ) = T_target`` from the seed ``q0``; never raises for a bad target.

    ``standoff_m`` places the collar point used by :attr:`StopRule.COLLAR` on the feed axis.
    Joint limits are not applied here (see :func:`controller.reach.check_holes`).
    """
    s = settings or IKSettings()
    q, it, st, err = solve_kernel(
        np.ascontiguousarray(screws_s, dtype=np.float64),
        np.ascontiguousarray(M, dtype=np.float64),
        np.ascontiguousarray(T_target, dtype=np.float64),
        np.ascontiguousarray(q0, dtype=np.float64),
        float(standoff_m),
        *_settings_args(s),
    )
    return IKResult(
        converged=bool(st == STATUS_CONVERGED),
        q=q,
        iterations=int(it),
        collar_error_m=float(err[0]),
        axis_error_rad=float(err[1]),
        roll_error_rad=float(err[2]),
        omega_s_norm=float(err[3]),
        v_s_norm=float(err[4]),
        reason=STATUS_REASONS[int(st)],
    )


NOGIL_BATCH = 32
"""Targets from which :func:`solve_ik_many` lets go of the GIL while it solves (a ``check`` or a
start's pricing, in the controller's Zenoh thread: 2000 holes next to the rig held it 23–28 ms
at a stretch, and the control loop's thread waited). A smaller batch keeps it: the loop's own
one-hole IK, letting go, would have to win the GIL back from a thread busy in Python, up to its
5 ms switch interval."""


@njit(cache=True, nogil=True)
def solve_many_kernel_nogil(
    screws_s: np.ndarray,
    M: np.ndarray,
    T_targets: np.ndarray,
    seeds: np.ndarray,
    standoffs_m: np.ndarray,
    damping: float,
    max_iterations: int,
    stop: int,
    collar_tol_m: float,
    axis_tol_rad: float,
    roll_tol_rad: float,
    eps_omega: float,
    eps_v: float,
) -> tuple:
    """:func:`solve_many_kernel`, the GIL let go while it runs (a function of its own: two
    dispatchers of one function would share numba's cache file)."""
    return solve_many_kernel(
        screws_s,
        M,
        T_targets,
        seeds,
        standoffs_m,
        damping,
        max_iterations,
        stop,
        collar_tol_m,
        axis_tol_rad,
        roll_tol_rad,
        eps_omega,
        eps_v,
    )


def solve_ik_many(
    screws_s: np.ndarray,
    M: np.ndarray,
    T_targets: np.ndarray,
    seeds: np.ndarray,
    standoffs_m: np.ndarray,
    settings: IKSettings | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Vectorised :func:`solve_ik`: arrays ``(q, iterations, status, errors)`` for ``k`` targets
    (from :data:`NOGIL_BATCH` targets, the GIL let go while it solves)."""
    s = settings or IKSettings()
    big = len(T_targets) >= NOGIL_BATCH
    kernel = solve_many_kernel_nogil if big else solve_many_kernel
    out: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] = kernel(
        np.ascontiguousarray(screws_s, dtype=np.float64),
        np.ascontiguousarray(M, dtype=np.float64),
        np.ascontiguousarray(T_targets, dtype=np.float64),
        np.ascontiguousarray(seeds, dtype=np.float64),
        np.ascontiguousarray(standoffs_m, dtype=np.float64),
        *_settings_args(s),
    )
    return out
