"""The simulator's own kinematics of the boom: the truth the controller's model approximates.

It reads the rig file as data (the drawing: the same TOML the controller starts from) and adds
what the controller does not know: the machine as built (``sim/truth.py``: axes off their
drawn place and direction, encoder zeros, the telescope's scale), the boom and the feed
droop under gravity (:meth:`Boom.droop_rad`, with ``L`` the boom's length from the lift pivot),
and its yield under the feed force while drilling (:meth:`Boom.loaded_pose`).
Plain numpy PoE (``T = Π e^{[S_i]θ_i} M``), no controller code.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from importlib.resources import files
from pathlib import Path

import numpy as np

from sim.params import Deflection, TrueRig
from sim.truth import RigErrors, draw_errors, ideal


def rig_file_path() -> Path:
    return Path(str(files("controller") / "rigs" / "zeta_x.toml"))


def _exp(S: np.ndarray, th: float) -> np.ndarray:
    w, v = S[:3], S[3:]
    T = np.eye(4)
    if np.linalg.norm(w) < 1e-12:
        T[:3, 3] = v * th
        return T
    W = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
    R = np.eye(3) + np.sin(th) * W + (1 - np.cos(th)) * W @ W
    T[:3, :3] = R
    T[:3, 3] = (np.eye(3) * th + (1 - np.cos(th)) * W + (th - np.sin(th)) * W @ W) @ v
    return T


@dataclass(frozen=True)
class Boom:
    screws: np.ndarray
    M: np.ndarray
    q_min: np.ndarray
    """Joints 1–7."""
    q_max: np.ndarray
    valve_velocity_max: np.ndarray
    slew_to_front_m: float
    stroke_m: float
    home_boom_length_m: float
    deflection: Deflection
    errors: RigErrors
    """The machine as built; ``screws`` above are the drawing's."""

    def readings(self, q_true: np.ndarray) -> np.ndarray:
        """Encoder readings of joints 1–6 (before noise and counts) at the true joints."""
        return self.errors.readings(q_true)

    def droop_rad(self, q: np.ndarray) -> tuple[float, float]:
        """Extra rotations of the boom lift and the feeder lift under gravity: the boom a
        cantilever under its own weight (end slope ∝ L³), the feed a load at its end whose
        moment grows with the boom's length and how level the feed is::

            δθ2 = k_b (L/L_ref)³ cos θ2 + k_f (L/L_ref) cos(θ2 + θ5),   δθ5 = k_5 cos(θ2 + θ5)
        """
        d = self.deflection
        L = (self.home_boom_length_m + q[2]) / d.reference_length_m
        feed_level = float(np.cos(q[1] + q[4]))
        boom = d.boom_rad_at_7m * L**3 * float(np.cos(q[1])) + d.feed_weight_rad * L * feed_level
        return boom, d.feeder_lift_rad * feed_level

    def _drooped(self, q: np.ndarray) -> np.ndarray:
        qt = np.array(q[:6], dtype=np.float64)
        d2, d5 = self.droop_rad(qt)
        qt[1] += d2
        qt[4] += d5
        return qt

    def pose(self, q: np.ndarray) -> np.ndarray:
        """True ``T_rig_fs`` for joints 1–6, droop included."""
        T = np.eye(4)
        for S, th in zip(self.errors.screws, self._drooped(q), strict=True):
            T = T @ _exp(S, float(th))
        return T @ self.M

    def loaded_pose(self, q: np.ndarray, front_m: np.ndarray) -> np.ndarray:
        """True ``T_rig_fs`` under the feed force ``F`` with the front held at ``front_m``. The
        force on the front, ``f = −F x̂``, is a moment about the slew's and the boom lift's axes
        (ŵ_j through r_j, where they stand at ``q``), which they yield to; the rest of the boom
        is carried along, and the feed beam pivots about the held front::

            τ_j = ŵ_j · ((front − r_j) × f),   δθ_j = c_j τ_j
            δp = Σ_j δθ_j ŵ_j × (p − r_j),      x̂' = (front − p − δp) / |front − p − δp|

        (``front`` taken on the feed's axis: a front that slid took the feed with it), and the
        pose is turned about ``front_m`` by the least rotation taking x̂ to x̂'."""
        T = self.pose(q)
        d = self.deflection
        c = (d.slew_compliance_rad_per_kNm, d.lift_compliance_rad_per_kNm)
        if d.feed_force_kN == 0.0 or not any(c):
            return T
        x, p = T[:3, 0], T[:3, 3]
        on_axis = p + float((front_m - p) @ x) * x  # a slid front: the feed slid with it
        f = -d.feed_force_kN * x
        qd = self._drooped(q)
        A = np.eye(4)  # the product of the joints before joint j
        dp = np.zeros(3)
        for j, c_j in enumerate(c):
            S = self.errors.screws[j]
            w = A[:3, :3] @ S[:3]
            r = A[:3, :3] @ np.cross(S[:3], S[3:]) + A[:3, 3]  # a point on the axis
            tau = float(w @ np.cross(on_axis - r, f))
            dp += c_j * tau * np.cross(w, p - r)
            A = A @ _exp(S, float(qd[j]))
        x2 = on_axis - p - dp
        x2 /= np.linalg.norm(x2)
        axis = np.cross(x, x2)
        s, cos = float(np.linalg.norm(axis)), float(x @ x2)
        if s < 1e-15:
            return T
        k = axis / s
        K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
        R = np.eye(3) + s * K + (1 - cos) * K @ K
        out = T.copy()
        out[:3, :3] = R @ T[:3, :3]
        out[:3, 3] = front_m + R @ (p - front_m)
        return out


def load_boom(
    deflection: Deflection,
    path: str | Path | None = None,
    true_rig: TrueRig | None = None,
    true_rig_seed: int | None = None,
) -> Boom:
    """The boom of the rig file; built with the errors of ``true_rig`` drawn for
    ``true_rig_seed``, or exactly as drawn when either is ``None`` (an ideal rig: nor does it
    yield under the feed force)."""
    data = tomllib.loads(Path(path or rig_file_path()).read_text(encoding="utf-8"))
    joints = data["joints"]
    tel = data["feeder_telescope"]
    M = np.eye(4)
    M[:3, :3] = np.array(data["home"]["rotation"])
    M[:3, 3] = data["home"]["position_m"]
    origins = np.array([j["origin_m"] for j in joints])
    screws = np.array([j["screw"] for j in joints], dtype=np.float64)
    if true_rig is None or true_rig_seed is None:
        errors = ideal(screws)
        # the ideal rig is the machine before its yield under the feed was simulated
        deflection = deflection.model_copy(update={"feed_force_kN": 0.0})
    else:
        errors = draw_errors(screws, origins, [j["type"] for j in joints], true_rig, true_rig_seed)
    return Boom(
        screws=screws,
        M=M,
        q_min=np.array([j["min"] for j in joints] + [tel["min"]]),
        q_max=np.array([j["max"] for j in joints] + [tel["max"]]),
        valve_velocity_max=np.array(
            [j["valve_velocity_max"] for j in joints] + [tel["valve_velocity_max"]]
        ),
        slew_to_front_m=float(data["feeder"]["slew_to_front_m"]),
        stroke_m=float(data["feeder"]["rock_drill_stroke_m"]),
        home_boom_length_m=float(np.linalg.norm(origins[4][[0, 2]] - origins[1][[0, 2]])),
        deflection=deflection,
        errors=errors,
    )
