"""The machine's own geometry: the nominal boom with a seeded draw of manufacturing and wear errors.

A real boom is not its drawing. Per joint ``i`` of the chain (screw ``S_i = (ω_i, v_i)`` at home,
``v_i = −ω_i × p_i`` for a point ``p_i`` on a revolute axis), each drawn once per seed::

    axis direction   ω_i' = Rot(δφ_i) ω_i,     δφ_i ⊥ ω_i,  |δφ_i| ~ N(0, axis_direction_sigma_rad) per axis
    axis position    p_i' = p_i + δp_i,         δp_i ⊥ ω_i,  N(0, axis_position_sigma_m) per axis
    encoder zero     reading_i = θ_i + z_i,     z_i ~ N(0, zero_offset_sigma_rad) (or _m, prismatic)
    telescope scale  reading_3 = (1 + s) θ_3 + z_3,   s ~ N(0, telescope_scale_sigma)

with ``θ`` the true joint values. A prismatic axis gets the direction error only. The feed's
mounting (M of eq. 1) is left as drawn: its error is the last joints' in another form. The
numbers and their reasons are in ``sim/params.toml``'s ``[true_rig]``; ``ideal`` gives the
drawing itself (the tests that need it, ``--ideal-rig``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim.params import TrueRig


@dataclass(frozen=True)
class RigErrors:
    """One draw: the screws as built and what the encoders add to the true joints."""

    screws: np.ndarray
    """``(6, 6)``: the true screw axes in F_s at home."""
    zero_offsets: np.ndarray
    """``(6,)`` rad or m: reading − true value at zero scale error."""
    telescope_scale: float
    """``1 + s``: the boom telescope's reading per metre of true extension."""

    def readings(self, q_true: np.ndarray) -> np.ndarray:
        """What the encoders of joints 1–6 read at the true joints."""
        r = np.array(q_true[:6], dtype=np.float64) + self.zero_offsets
        r[2] += (self.telescope_scale - 1.0) * q_true[2]
        return r


def _perpendicular_pair(w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a = np.cross(w, [1.0, 0.0, 0.0] if abs(w[0]) < 0.9 else [0.0, 1.0, 0.0])
    a /= np.linalg.norm(a)
    return a, np.cross(w, a)


def _rotate(v: np.ndarray, axis_angle: np.ndarray) -> np.ndarray:
    """Rodrigues: ``v`` rotated by the rotation vector ``axis_angle``."""
    th = float(np.linalg.norm(axis_angle))
    if th < 1e-15:
        return v.copy()
    k = axis_angle / th
    return v * np.cos(th) + np.cross(k, v) * np.sin(th) + k * (k @ v) * (1 - np.cos(th))


def draw_errors(
    screws: np.ndarray, origins: np.ndarray, kinds: list[str], p: TrueRig, seed: int
) -> RigErrors:
    """The draw for ``seed`` (independent of every other random stream of the simulator)."""
    rng = np.random.default_rng([0x7121, seed])
    out = np.array(screws, dtype=np.float64)
    offsets = np.zeros(len(kinds))
    for i, kind in enumerate(kinds):
        w, v = out[i, :3], out[i, 3:]
        if kind == "revolute":
            a, b = _perpendicular_pair(w)
            w2 = _rotate(w, p.axis_direction_sigma_rad * (rng.normal() * a + rng.normal() * b))
            w2 /= np.linalg.norm(w2)
            a2, b2 = _perpendicular_pair(w2)
            p2 = origins[i] + p.axis_position_sigma_m * (rng.normal() * a2 + rng.normal() * b2)
            out[i] = np.concatenate([w2, -np.cross(w2, p2)])
            offsets[i] = rng.normal(0.0, p.zero_offset_sigma_rad)
        else:
            a, b = _perpendicular_pair(v)
            v2 = _rotate(v, p.axis_direction_sigma_rad * (rng.normal() * a + rng.normal() * b))
            out[i] = np.concatenate([np.zeros(3), v2 / np.linalg.norm(v2)])
            offsets[i] = rng.normal(0.0, p.zero_offset_sigma_m)
    scale = 1.0 + rng.normal(0.0, p.telescope_scale_sigma)
    return RigErrors(out, offsets, float(scale))


def ideal(screws: np.ndarray) -> RigErrors:
    """The drawing itself: no error anywhere."""
    return RigErrors(np.array(screws, dtype=np.float64), np.zeros(len(screws)), 1.0)
