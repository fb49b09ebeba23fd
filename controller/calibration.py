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

Poses also measured with the feed pressed at its drilling force (:func:`pressing_poses`) give
the feed's turn under load, ``δ = (a_p h + b_p) û + (a_y l + b_y) ẑ``
(:meth:`~controller.rig_model.RigModel.feed_tilt_rad`), by linear least squares of the measured
turns (:func:`identify_feed_tilt`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from controller.errors import CalibrationError
from controller.kinematics import fk
from controller.reach import check_holes
from controller.rig_model import RigModel, droop_rad, turned
from controller.workspace import fit_face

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
    loaded_targets_m: np.ndarray | None = None
    """``(k, 3)``: the same targets with the feed pressed at its drilling feed force against a
    block at its front (``None``: not measured at this pose)."""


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
    feed_tilt: FeedTilt | None = None
    """The feed's turn under the feed force, where poses were measured loaded."""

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
            w2 = turned(w, ta * a + tb * b)
            w2 /= np.linalg.norm(w2)
            p = origins[i] + x[k] * a + x[k + 1] * b
            p -= (p - origins[i]) @ w2 * w2  # stay ⊥ to the new axis: a shift, not a slide
            k += 2
            screws[i] = np.concatenate([w2, -np.cross(w2, p)])
            origins[i] = p
        else:
            v = screws[i, 3:]
            a, b = perpendiculars(v)
            v2 = turned(v, ta * a + tb * b)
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
    tilt = identify_feed_tilt(rig, geometry(rig, x), data, sigma_m, points_fs)
    return Calibration(
        names, x, sigma, float(np.sqrt(np.mean(dist**2))), float(dist.max()), len(data), cond, tilt
    )


FEED_TILT_NAMES = ("feed_tilt.a_p", "feed_tilt.b_p", "feed_tilt.a_y", "feed_tilt.b_y")
MIN_LOADED_POSES = 4
MAX_TILT_CONDITION = 1e3
"""Of the turn's four columns, each scaled to unit length: a fit worse than this is refused
(poses all at one height, say, leave ``a_p`` and ``b_p`` apart by noise only)."""


@dataclass(frozen=True)
class FeedTilt:
    """``(a_p, b_p, a_y, b_y)`` of :meth:`~controller.rig_model.RigModel.feed_tilt_rad`, their
    standard deviations and the fit's rms (rad)."""

    values: np.ndarray
    sigma: np.ndarray
    residual_rms_rad: float
    poses: int


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The rotation vector (rad) of the best rigid fit taking points ``a`` onto ``b`` (Kabsch:
    the SVD of the centred cross-covariance)."""
    a0, b0 = a - a.mean(axis=0), b - b.mean(axis=0)
    u, _, vt = np.linalg.svd(a0.T @ b0)
    sign = np.sign(np.linalg.det(vt.T @ u.T))
    R = vt.T @ np.diag([1.0, 1.0, sign]) @ u.T
    th = math.acos(max(-1.0, min(1.0, (np.trace(R) - 1.0) / 2.0)))
    axis = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    n = float(np.linalg.norm(axis))
    return np.zeros(3) if n < 1e-15 else th * axis / n


def identify_feed_tilt(
    rig: RigModel, g: BoomGeometry, data: list[Measurement], sigma_m: float, points_fs: np.ndarray
) -> FeedTilt | None:
    """Linear least squares of ``(a_p, b_p, a_y, b_y)`` from the poses measured loaded: at each,
    the turn ``ρ`` of the targets from unloaded to loaded (:func:`rotation_between`) against the
    model's ``δ = (a_p h + b_p) û + (a_y l + b_y) ẑ``, with ``x̂``, the front, ``h`` and ``l``
    from the calibrated model ``g`` at the readings (two equations a pose: the components
    across the feed). ``None`` with no
    loaded pose; :class:`CalibrationError` with too few, or with poses that do not vary the
    front's height and offset enough to tell the terms apart."""
    loaded = [m for m in data if m.loaded_targets_m is not None]
    if not loaded:
        return None
    centred = points_fs - points_fs.mean(axis=0)
    if len(points_fs) < 3 or np.linalg.svd(centred, compute_uv=False)[1] < 0.05:
        raise CalibrationError(
            "the feed's turn under load needs at least three targets on the feed beam, not on "
            "one line (two fix no roll about the line between them)"
        )
    if len(loaded) < MIN_LOADED_POSES:
        raise CalibrationError(
            f"{len(loaded)} poses measured loaded: the feed's turn under load needs at least "
            f"{MIN_LOADED_POSES}"
        )
    z = np.array([0.0, 0.0, 1.0])
    rows, rhs = [], []
    on_axis = np.array([[rig.feeder.slew_to_front_m, 0.0, 0.0], [0.0, 0.0, 0.0]])
    for m in loaded:
        front, p = predict(rig, g, m.readings, on_axis)
        x = (front - p) / np.linalg.norm(front - p)
        u = np.cross(z, x)
        if np.linalg.norm(u) < 0.1:  # a feed within 6° of vertical: no "across" to speak of
            continue
        u /= np.linalg.norm(u)
        rel = front - g.origins[1]  # the lift's pivot as calibrated, as the rig file will have it
        h, lat = float(rel @ z), float(rel @ u)
        # the two components across the feed (its roll is neither modelled nor well measured:
        # the targets sit a few decimetres off its axis)
        B = np.vstack([u, np.cross(x, u)])
        rows.append(B @ np.column_stack([h * u, u, lat * z, z]))
        assert m.loaded_targets_m is not None
        rhs.append(B @ rotation_between(m.targets_m, m.loaded_targets_m))
    A, b = np.vstack(rows), np.concatenate(rhs)
    s = np.linalg.svd(A / np.linalg.norm(A, axis=0), compute_uv=False)
    if not s[-1] > 0 or s[0] / s[-1] > MAX_TILT_CONDITION:
        raise CalibrationError(
            "the poses measured loaded do not tell the feed's turn under load apart (condition "
            f"{s[0] / s[-1] if s[-1] > 0 else math.inf:.3g} > {MAX_TILT_CONDITION:.0e}): vary "
            "the front's height and its offset across the feed"
        )
    x_fit, *_ = np.linalg.lstsq(A, b, rcond=None)
    res = b - A @ x_fit
    # the fit's scatter, or at least the turn's own noise: two measurements (free and loaded)
    # of targets 3 m apart, each point to sigma_m
    var = max(float(res @ res) / max(len(b) - 4, 1), 2.0 * (sigma_m / 3.0) ** 2)
    cov = np.linalg.inv(A.T @ A) * var
    rms = float(np.sqrt(np.mean(res**2)))
    return FeedTilt(x_fit, np.sqrt(np.diag(cov)), rms, len(loaded))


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
    names, sigmas = list(cal.names), list(cal.sigma)
    tilt = cal.feed_tilt
    if tilt is not None:
        names += FEED_TILT_NAMES
        sigmas += list(tilt.sigma)
    sig = ", ".join(f'"{n}" = {s:.3g}' for n, s in zip(names, sigmas, strict=True))
    tilt_line = (
        "# feed_tilt: not measured (no pose measured loaded); the feed force's bend is not aimed for\n"
        if tilt is None
        else f"feed_tilt = {_fmt(tilt.values)}  # {tilt.poses} poses loaded, rms "
        f"{tilt.residual_rms_rad * 1000:.2f} mrad\n"
    )
    return (
        body
        + "\n# What `jumbo calibrate` identified (controller/calibration.py); the screws and origins\n"
        + "# above are the calibrated ones. theta = (reading - zero) / scale; droop (c1 .. c4);\n"
        + "# feed_tilt (a_p, b_p, a_y, b_y): the feed's turn under the drilling feed force.\n"
        + "[calibration]\n"
        + f"zero = {_fmt(g.zero)}\n"
        + f"scale = {_fmt(g.scale)}\n"
        + f"droop = {_fmt(g.droop)}\n"
        + tilt_line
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


def pressing_poses(
    rig: RigModel, collars_m: np.ndarray, toes_m: np.ndarray, back_m: float, grid: int = 4
) -> list[np.ndarray]:
    """Poses like drilling ones for measuring the feed loaded: the feed along the round's mean
    axis at the approach's standoff from points of a ``grid × grid`` over the collars' extent
    on their mean plane, moved ``back_m`` back along it (0: the boom where it stands before a
    hole there), by IK of the drawing; the points it cannot reach are left out. The feed's turn
    under load depends on where the front is: it is measured where the round will drill, not at
    the designed poses."""
    face = fit_face(collars_m, toes_m)
    (a, b), n, c = face.basis, face.normal, face.centre
    us = np.linspace(face.collars_uv[:, 0].min(), face.collars_uv[:, 0].max(), grid)
    vs = np.linspace(face.collars_uv[:, 1].min(), face.collars_uv[:, 1].max(), grid)
    pts = np.array([c + u * a + v * b - back_m * n for u in us for v in vs])
    reach = check_holes(rig, [str(i) for i in range(len(pts))], pts, pts + n)
    return [np.array(r.joints) for r in reach if r.reachable]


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
