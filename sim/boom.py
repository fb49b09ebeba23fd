"""The simulator's own kinematics of the boom: the truth the controller's model approximates.

It reads the rig file as data (the same TOML the controller uses) and adds what the controller
does not know: the boom droops under gravity, an extra lift rotation
``δθ2 = k (L / L_ref)² cos θ2`` with ``L`` the boom's length from the lift pivot. Plain numpy PoE
(``T = Π e^{[S_i]θ_i} M``), no controller code.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from importlib.resources import files
from pathlib import Path

import numpy as np

from sim.params import Deflection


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

    def droop_rad(self, q: np.ndarray) -> float:
        L = self.home_boom_length_m + q[2]
        return (
            self.deflection.boom_rad_at_7m
            * (L / self.deflection.reference_length_m) ** 2
            * float(np.cos(q[1]))
        )

    def pose(self, q: np.ndarray) -> np.ndarray:
        """True ``T_rig_fs`` for joints 1–6, droop included."""
        qt = np.array(q[:6], dtype=np.float64)
        qt[1] += self.droop_rad(qt)
        T = np.eye(4)
        for S, th in zip(self.screws, qt, strict=True):
            T = T @ _exp(S, float(th))
        return T @ self.M


def load_boom(deflection: Deflection, path: str | Path | None = None) -> Boom:
    data = tomllib.loads(Path(path or rig_file_path()).read_text(encoding="utf-8"))
    joints = data["joints"]
    tel = data["feeder_telescope"]
    M = np.eye(4)
    M[:3, :3] = np.array(data["home"]["rotation"])
    M[:3, 3] = data["home"]["position_m"]
    origins = np.array([j["origin_m"] for j in joints])
    return Boom(
        screws=np.array([j["screw"] for j in joints], dtype=np.float64),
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
    )
