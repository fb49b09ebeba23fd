"""Kinematic calibration of the boom: POE parameters and gravity droop from measured targets.

At commissioning the boom is driven through a designed set of poses; at each, the joint readings
``r`` are recorded and a total station (or scanner) measures ``k ≥ 2`` targets fixed on the feed
beam at known points ``t_j`` of F_fs. The model (Okamura & Park 1996, product of exponentials):

    θ_i = (r_i − z_i) / s_i                 encoder zero z_i; scale s_i (boom telescope only, else 1)
    θ_2' = θ_2 + (c_1 L + c_2 L²) cos θ_2 + c_3 cos(θ_2 + θ_5)   gravity: the boom's own weight
    θ_5' = θ_5 + c_4 cos(θ_2 + θ_5)                             and the feed's, L = L_0 + θ_3 (m)
    T(θ') = Π e^{[S_i'] θ_i'} M             S_i' the screw i with its axis tilted by (α_i, β_i)
                                            and, for a revolute joint, moved by (a_i, b_i)
    p_j = T(θ') t_j                          the targets in F_s

Per revolute joint: z, α, β, a, b; the prismatic joint: z, α, β, s; and c_1 … c_4: 33 numbers
from ``3 k`` equations per pose. They are found by nonlinear least squares (SciPy's
``least_squares``, trust region), each column scaled by its prior size, with the measurement
σ as the residual's unit. Their covariance is ``σ² (JᵀJ)⁻¹`` at the solution (J the Jacobian of
the residuals in metres). Data whose scaled Jacobian has a condition number over
``MAX_CONDITION`` is refused, naming the parameters of the least-determined combination: the
poses do not tell those apart. M (the feed's mounting) is taken as drawn: its error is that of
the last joints in another form.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from controller.errors import CalibrationError
from controller.kinematics import fk
from controller.rig_model import RigModel, droop_rad

MAX_CONDITION = 1e6
"""Of the Jacobian with each column scaled by its parameter's prior size."""
PRIOR = {"z_rad": 0.002, "z_m": 0.002, "tilt": 0.001, "shift": 0.005, "scale": 0.002, "c": 1e-4}
"""Expected sizes (the column scales; not a prior in the estimate)."""


@dataclass(frozen=True)
class Measurement:
    """One pose: the joint readings (rad and m) and the targets measured in F_s (m)."""

    readings: np.ndarray
    """``(6,)``."""
    targets_m: np.ndarray
    """``(k, 3)``, in the order of the target points on the feed."""


@dataclass(frozen=True)
class Calibration:
    """The identified parameters, their standard deviations and the fit."""

    names: tuple[str, ...]
    values: np.ndarray
    sigma: np.ndarray
    residual_rms_m: float
    residual_max_m: float
    poses: int
    condition: float

    def value(self, name: str) -> float:
        return float(self.values[self.names.index(name)])

    def std(self, name: str) -> float:
        return float(self.sigma[self.names.index(name)])


def parameter_names(rig: RigModel) -> tuple[str, ...]:
    out: list[str] = []
    for j in rig.joints:
        out += [f"{j.name}.zero", f"{j.name}.tilt_a", f"{j.name}.tilt_b"]
        out += [f"{j.name}.shift_a", f"{j.name}.shift_b"] if j.type == "revolute" else []
        out += [f"{j.name}.scale"] if j.type == "prismatic" else []
    return (*out, "droop.c1", "droop.c2", "droop.c3", "droop.c4")


def _scales(rig: RigModel) -> np.ndarray:
    out: list[float] = []
    for j in rig.joints:
        out += [
            PRIOR["z_rad"] if j.type == "revolute" else PRIOR["z_m"],
            PRIOR["tilt"],
            PRIOR["tilt"],
        ]
        out += [PRIOR["shift"]] * 2 if j.type == "revolute" else [PRIOR["scale"]]
    return np.array([*out, PRIOR["c"], PRIOR["c"], 10 * PRIOR["c"], 10 * PRIOR["c"]])


def perpendiculars(w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors ⊥ ``w`` and each other: the directions of a tilt or a shift."""
    a = np.cross(w, [1.0, 0.0, 0.0] if abs(w[0]) < 0.9 else [0.0, 1.0, 0.0])
    a /= np.linalg.norm(a)
    return a, np.cross(w, a)


def _rotate(v: np.ndarray, rotvec: np.ndarray) -> np.ndarray:
    th = float(np.linalg.norm(rotvec))
    if th < 1e-15:
        return v.copy()
    k = rotvec / th
    return v * math.cos(th) + np.cross(k, v) * math.sin(th) + k * (k @ v) * (1 - math.cos(th))


@dataclass(frozen=True)
class BoomGeometry:
    """The kinematic model a parameter vector gives: screws, encoder model, droop."""

    screws: np.ndarray
    origins: np.ndarray
    zero: np.ndarray
    scale: np.ndarray
    droop: tuple[float, float, float, float]


def geometry(rig: RigModel, x: np.ndarray) -> BoomGeometry:
    """The screws, encoder zeros and scales, and droop coefficients of parameter vector ``x``."""
    screws = np.array(rig.screws_s, dtype=np.float64)
    origins = np.array(rig.origins_s, dtype=np.float64)
    n = len(rig.joints)
    zero, scale = np.zeros(n), np.ones(n)
    k = 0
    for i, j in enumerate(rig.joints):
        zero[i], ta, tb = x[k], x[k + 1], x[k + 2]
        k += 3
        if j.type == "revolute":
            w = screws[i, :3]
            a, b = perpendiculars(w)
            w2 = _rotate(w, ta * a + tb * b)
            w2 /= np.linalg.norm(w2)
            p = origins[i] + x[k] * a + x[k + 1] * b
            p -= (p - origins[i]) @ w2 * w2  # stay ⊥ to the new axis: a shift, not a slide
            k += 2
            screws[i] = np.concatenate([w2, -np.cross(w2, p)])
            origins[i] = p
        else:
            v = screws[i, 3:]
            a, b = perpendiculars(v)
            v2 = _rotate(v, ta * a + tb * b)
            screws[i] = np.concatenate([np.zeros(3), v2 / np.linalg.norm(v2)])
            scale[i] = 1.0 + x[k]
            k += 1
    c1, c2, c3, c4 = (float(v) for v in x[k : k + 4])
    return BoomGeometry(screws, origins, zero, scale, (c1, c2, c3, c4))


def predict(
    rig: RigModel, g: BoomGeometry, readings: np.ndarray, points_fs: np.ndarray
) -> np.ndarray:
    """The target points in F_s at these readings, by the model ``g``."""
    q = (np.asarray(readings, dtype=np.float64) - g.zero) / g.scale
    d2, d5 = droop_rad(rig.boom_length_m, g.droop, q)
    q[1] += d2
    q[4] += d5
    T = fk(g.screws, np.ascontiguousarray(rig.M), q)
    return points_fs @ T[:3, :3].T + T[:3, 3]


def _residuals(
    rig: RigModel, data: list[Measurement], points_fs: np.ndarray, x: np.ndarray
) -> np.ndarray:
    g = geometry(rig, x)
    return np.concatenate(
        [(predict(rig, g, m.readings, points_fs) - m.targets_m).ravel() for m in data]
    )


def identify(
    rig: RigModel, data: list[Measurement], points_fs: np.ndarray, sigma_m: float
) -> Calibration:
    """Least squares of every parameter from the measured poses; :class:`CalibrationError` for
    data that cannot determine them (too few poses, or poses that do not tell them apart)."""
    names = parameter_names(rig)
    points_fs = np.asarray(points_fs, dtype=np.float64)
    if points_fs.ndim != 2 or points_fs.shape[0] < 2:
        raise CalibrationError("calibration needs at least two targets on the feed beam")
    if len(data) * points_fs.size < len(names):
        raise CalibrationError(
            f"{len(data)} poses of {len(points_fs)} targets give {len(data) * points_fs.size} "
            f"equations for {len(names)} parameters"
        )
    scale = _scales(rig)

    def f(u: np.ndarray) -> np.ndarray:
        return _residuals(rig, data, points_fs, u * scale)

    sol = least_squares(f, np.zeros(len(names)), method="trf", x_scale=1.0, xtol=1e-12, ftol=1e-12)
    J = sol.jac  # of u: the columns already scaled
    s = np.linalg.svd(J, compute_uv=False)
    cond = float(s[0] / s[-1]) if s[-1] > 0 else math.inf
    if not cond <= MAX_CONDITION:
        _, _, vt = np.linalg.svd(J)
        weak = np.argsort(-np.abs(vt[-1]))[:3]
        raise CalibrationError(
            f"the poses do not determine the parameters (condition {cond:.3g} > "
            f"{MAX_CONDITION:.0e}): they cannot tell apart {', '.join(names[i] for i in weak)}"
        )
    x = sol.x * scale
    r = sol.fun
    cov_u = np.linalg.inv(J.T @ J) * sigma_m**2
    sigma = np.sqrt(np.diag(cov_u)) * scale
    dist = np.linalg.norm(r.reshape(-1, 3), axis=1)
    return Calibration(
        names, x, sigma, float(np.sqrt(np.mean(dist**2))), float(dist.max()), len(data), cond
    )


def _fmt(values: np.ndarray | tuple[float, ...]) -> str:
    return "[" + ", ".join(f"{float(v):.9g}" for v in values) + "]"


def calibrated_rig_text(text: str, rig: RigModel, cal: Calibration, source: str) -> str:
    """The rig file ``text`` with its joints' screws and origins replaced by the calibrated ones
    and a ``[calibration]`` table (encoder model, droop, uncertainties, fit) appended."""
    import re

    g = geometry(rig, cal.values)
    lines = text.splitlines()
    k_screw = k_origin = 0
    for n, line in enumerate(lines):
        if line.startswith("screw = ") and k_screw < len(rig.joints):
            lines[n] = f"screw = {_fmt(g.screws[k_screw])}  # calibrated"
            k_screw += 1
        elif line.startswith("origin_m = ") and k_origin < len(rig.joints):
            lines[n] = f"origin_m = {_fmt(g.origins[k_origin])}  # calibrated"
            k_origin += 1
    if k_screw != len(rig.joints) or k_origin != len(rig.joints):
        raise CalibrationError("the rig file's joints are not one screw and origin_m line each")
    body = "\n".join(lines)
    body = re.sub(r"(?ms)^\[calibration\].*?(?=^\[|\Z)", "", body).rstrip() + "\n"
    sig = ", ".join(f'"{n}" = {s:.3g}' for n, s in zip(cal.names, cal.sigma, strict=True))
    return (
        body
        + "\n# What `jumbo calibrate` identified (controller/calibration.py); the screws and origins\n"
        + "# above are the calibrated ones. theta = (reading - zero) / scale; droop (c1 .. c4).\n"
        + "[calibration]\n"
        + f"zero = {_fmt(g.zero)}\n"
        + f"scale = {_fmt(g.scale)}\n"
        + f"droop = {_fmt(g.droop)}\n"
        + f"poses = {cal.poses}\n"
        + f"residual_rms_m = {cal.residual_rms_m:.6g}\n"
        + f"source = {_toml_string(source)}\n"
        + f"sigma = {{{sig}}}\n"
    )


def _toml_string(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


TARGETS_ON_FEED_M = np.array([[0.5, 0.25, 0.15], [2.0, 0.0, 0.35], [3.5, -0.25, 0.15]])
"""Where the calibration targets sit on the feed beam, in F_fs (m): off its axis, so the feed's
roll shows, and spread along it, so its direction does."""


def design_poses(
    rig: RigModel,
    n: int = 24,
    candidates: int = 400,
    seed: int = 0,
    keep: Callable[[np.ndarray], bool] | None = None,
    points_fs: np.ndarray = TARGETS_ON_FEED_M,
) -> list[np.ndarray]:
    """``n`` poses chosen greedily for the information they give (D-optimal: each the candidate
    that most raises ``log det(JᵀJ)`` of the scaled Jacobian), from seeded candidates inside the
    middle 80 % of every joint's range that ``keep`` accepts (clear of the rock)."""
    rng = np.random.default_rng([0xCA1, seed])
    lo, hi = rig.q_min, rig.q_max
    scale = _scales(rig)
    x0 = np.zeros(len(scale))
    pool: list[tuple[np.ndarray, np.ndarray]] = []
    tries = 0
    while len(pool) < candidates and tries < 20 * candidates:
        tries += 1
        q = lo + (hi - lo) * (0.1 + 0.8 * rng.random(len(lo)))
        if keep is not None and not keep(q):
            continue
        g0 = predict(rig, geometry(rig, x0), q, points_fs).ravel()
        J = np.empty((g0.size, len(scale)))
        for k in range(len(scale)):
            dx = x0.copy()
            dx[k] = 1e-3 * scale[k]
            J[:, k] = (predict(rig, geometry(rig, dx), q, points_fs).ravel() - g0) / 1e-3
        pool.append((q, J))
    if len(pool) < n:
        raise CalibrationError(f"only {len(pool)} candidate poses are clear of the rock; {n} asked")
    info = np.eye(len(scale)) * 1e-9
    chosen: list[np.ndarray] = []
    for _ in range(n):
        best = max(
            range(len(pool)),
            key=lambda i: np.linalg.slogdet(info + pool[i][1].T @ pool[i][1])[1],
        )
        q, J = pool.pop(best)
        info = info + J.T @ J
        chosen.append(q)
    return chosen


def travel_order(rig: RigModel, poses: list[np.ndarray], start: np.ndarray) -> list[np.ndarray]:
    """The poses in a short order from ``start``: each next the nearest in joint space, each
    joint measured in fractions of its range (a greedy tour; the measurements do not care)."""
    span = rig.q_max - rig.q_min
    left = list(poses)
    here, out = np.asarray(start, dtype=np.float64), []
    while left:
        k = min(range(len(left)), key=lambda i: float(np.abs((left[i] - here) / span).max()))
        here = left.pop(k)
        out.append(here)
    return out
