"""The controller's own model of the rock face, and the check that no move brings the feed into it.

The face is modelled from the plan's collars (rig frame): a plane through them with normal ``n``
along the mean hole axis (pointing into the rock), plus the collars' offsets from that plane
interpolated between holes by inverse-distance weighting (power 2), so the surface passes through
every collar. The clearance of a point ``p`` is the face depth there minus the point's depth:

    clearance(p) = (d_face(u, v) − n · (p − c))         u, v: coordinates of p in the plane

Every trajectory is sampled (every 0.05 s) before it runs; at each sample the feeder front
(``p_fs + (slew_to_front + θ7) x̂``) and the boom tip must keep ``clearance ≥ margin``. This is the
paper's "predefined workspace". The face the rig really meets may differ (a rough face): the
margin and the approach clearance cover that, and contact during a move stops the boom.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controller.kinematics import link_poses_many
from controller.rig_model import RigModel, front_of
from controller.trajectory import JointMove


@dataclass(frozen=True)
class FaceModel:
    centre: np.ndarray
    normal: np.ndarray
    """Unit, from the rig into the rock."""
    basis: np.ndarray
    """2×3: the plane's in-plane axes."""
    collars_uv: np.ndarray
    offsets_m: np.ndarray
    """Collar depth along ``normal`` relative to the plane, m."""

    def depth_at(self, uv: np.ndarray) -> np.ndarray:
        d2 = np.sum((uv[:, None, :] - self.collars_uv[None, :, :]) ** 2, axis=2)
        w = 1.0 / np.maximum(d2, 1e-12)
        exact = d2 < 1e-12
        w = np.where(exact.any(axis=1, keepdims=True), exact.astype(float), w)
        return (w @ self.offsets_m) / w.sum(axis=1)

    def clearance_m(self, points: np.ndarray) -> np.ndarray:
        """Distance (m, along ``normal``) from each point back to the face; negative: inside rock."""
        p = np.atleast_2d(points) - self.centre
        uv = p @ self.basis.T
        return self.depth_at(uv) - p @ self.normal


def fit_face(collars_m: np.ndarray, toes_m: np.ndarray) -> FaceModel:
    collars = np.atleast_2d(np.asarray(collars_m, dtype=np.float64))
    axes = np.atleast_2d(toes_m) - collars
    n = axes.sum(axis=0)
    n /= np.linalg.norm(n)
    c = collars.mean(axis=0)
    a = np.cross(n, [0.0, 0.0, 1.0])
    a = a / np.linalg.norm(a) if np.linalg.norm(a) > 1e-9 else np.array([0.0, 1.0, 0.0])
    b = np.cross(n, a)
    basis = np.stack([a, b])
    rel = collars - c
    return FaceModel(c, n, basis, rel @ basis.T, rel @ n)


def feed_points(rig: RigModel, q: np.ndarray, q7_m: float) -> np.ndarray:
    """Points that must stay clear of the rock: feeder front, F_fs origin, boom tip (joint 5)."""
    return feed_points_many(rig, np.asarray(q, dtype=np.float64)[None, :], np.array([q7_m]))[0]


def feed_points_many(rig: RigModel, q: np.ndarray, q7_m: np.ndarray) -> np.ndarray:
    """:func:`feed_points` at each row of ``q`` (N×n) with its telescope extension ``q7_m[k]``:
    an (N, 3, 3) array, the drooped boom's (a calibrated rig), as the feeder front's."""
    poses = link_poses_many(rig.screws_s, rig.M, rig.loaded(q), rig.origins_s)
    T = poses[:, -1]
    front = front_of(T, rig.feeder.slew_to_front_m, q7_m)
    return np.stack([front, T[:, :3, 3], poses[:, 5, :3, 3]], axis=1)


def sample_times(duration_s: float, step_s: float) -> np.ndarray:
    """Every ``step_s`` from 0, and the end."""
    return np.append(np.arange(0.0, duration_s, step_s), duration_s)


def _clearances(rig: RigModel, face: FaceModel, q: np.ndarray, q7_m: np.ndarray) -> np.ndarray:
    """The least clearance of the feed points at each row of ``q``."""
    points = feed_points_many(rig, q, q7_m)
    return face.clearance_m(points.reshape(-1, 3)).reshape(len(q), -1).min(axis=1)


def move_clearance(
    rig: RigModel, face: FaceModel, move: JointMove, q7_m: float, step_s: float = 0.05
) -> tuple[float, float]:
    """Smallest clearance (m) of the feed points over the move, and when (s)."""
    ts = sample_times(move.duration_s, step_s)
    q, _ = move.samples(ts)
    clear = _clearances(rig, face, q, np.full(len(ts), q7_m))
    k = int(np.argmin(clear))
    return float(clear[k]), float(ts[k])


def retracting_clearance(
    rig: RigModel,
    face: FaceModel,
    moves: list[JointMove],
    q7_m: float,
    rock_drill_m: float,
    q7_m_s: float,
    rock_drill_m_s: float,
    step_s: float = 0.05,
) -> float:
    """Smallest clearance (m) of the feed points while a move starts with the feed still out.

    The bit's tip is ``θ7 + r`` beyond the feeder front's place at zero extension, each axis
    coming back at its own speed at least: at time t into the moves it is out by

        e(t) = max(0, θ7 − v7 t) + max(0, r − v_r t),

    and the feed points are taken with that extension. Only the time while it is out is looked
    at: from there on the moves' own check at zero extension (:func:`move_clearance`) holds.
    """
    worst, t0 = np.inf, 0.0
    t_out = max(q7_m / q7_m_s, rock_drill_m / rock_drill_m_s)
    for move in moves:
        ts = sample_times(move.duration_s, step_s)
        tt = t0 + ts
        out = tt <= t_out
        if out.any():
            q, _ = move.samples(ts[out])
            tt = tt[out]
            out_m = np.maximum(0.0, q7_m - q7_m_s * tt) + np.maximum(
                0.0, rock_drill_m - rock_drill_m_s * tt
            )
            worst = min(worst, float(_clearances(rig, face, q, out_m).min()))
        if not out.all():
            return float(worst)
        t0 += move.duration_s
    return float(worst)
