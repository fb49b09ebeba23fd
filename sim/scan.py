"""The face scan the simulated survey scanner hands over: a point cloud of the rock face in the
rig frame, with its noise, written as a PLY file as a real scanner's export is.

Points are drawn uniformly over the simulator's own rock (``sim/face.py``), ``n = A / s²`` of
them for a face of area ``A`` and a point spacing ``s``, each displaced by the scanner's noise,
σ per coordinate. The controller reads only the file (``controller/facescan.py``): it never sees
the mesh, the bumps or how they were made.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

from sim.face import RockFace


def face_scan(rock: RockFace, spacing_m: float, sigma_m: float, seed: int) -> np.ndarray:
    """``(n, 3)`` scanned points of the face (m, rig frame)."""
    rng = np.random.default_rng(seed)
    n = max(1, round(float(rock.mesh.area) / spacing_m**2))
    points, _ = trimesh.sample.sample_surface(rock.mesh, n, seed=rng)
    return np.asarray(points) + rng.normal(0.0, sigma_m, (n, 3))


def write_scan(path: Path, points_m: np.ndarray) -> Path:
    """A binary PLY point cloud (x, y, z in metres, rig frame)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    trimesh.PointCloud(points_m).export(str(path), file_type="ply")
    return path
