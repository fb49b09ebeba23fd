"""The as-drilled survey the simulator's truth gives, as a LiDAR surveyor would hand it over.

Each drilled hole's true collar (and toe, marked ``measured``) is matched to the nearest planned
collar within 0.5 m, as a surveyor matches scanned collars to the plan; optional scanner noise.
Written in the as-drilled JSON format (``"kind": "as-drilled"``).
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np

from sim.rig import DrilledHoleTruth

MATCH_RADIUS_M = 0.5


def as_drilled(
    holes: list[DrilledHoleTruth],
    plan_ids: list[str],
    plan_collars_m: np.ndarray,
    noise_sigma_m: float = 0.0,
    seed: int = 0,
    name: str = "simulated as-drilled survey",
) -> dict[str, Any]:
    rng = np.random.default_rng(seed)
    out = []
    used: set[str] = set()
    for k, h in enumerate(holes):
        d = np.linalg.norm(plan_collars_m - h.collar_m, axis=1)
        order = np.argsort(d)
        hid = next(
            (plan_ids[i] for i in order if d[i] <= MATCH_RADIUS_M and plan_ids[i] not in used),
            f"unmatched-{k + 1}",
        )
        used.add(hid)
        noise = rng.normal(0.0, noise_sigma_m, 6) if noise_sigma_m > 0 else np.zeros(6)
        out.append(
            {
                "id": hid,
                "collar": (h.collar_m + noise[:3]).round(5).tolist(),
                "toe": (h.toe_m + noise[3:]).round(5).tolist(),
                "toe_source": "measured",
            }
        )
    return {"version": 1, "kind": "as-drilled", "name": name, "frame": "rig", "holes": out}


def dumps(doc: dict[str, Any]) -> str:
    return json.dumps(doc, indent=2, ensure_ascii=False) + "\n"


def measure_points(
    pose: np.ndarray, points_fs: np.ndarray, sigma_m: float, rng: np.random.Generator
) -> np.ndarray:
    """A total station's measurement of targets fixed on the feed beam: their true positions in
    F_s (``pose`` the machine's true ``T_rig_fs``) with its noise, σ per coordinate."""
    pts = np.asarray(points_fs, dtype=np.float64) @ pose[:3, :3].T + pose[:3, 3]
    return pts + rng.normal(0.0, sigma_m, pts.shape) if sigma_m > 0 else pts
