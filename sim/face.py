"""The rock face as a trimesh mesh built from the plan's collars, smooth or rough.

The face is a height field over a plane through the collars (normal ``n`` along the mean hole
axis, into the rock): the depth ``w(u, v)`` interpolates the collars' depths by inverse-distance
weighting, so the smooth face (Flekkefjord) passes through every planned collar. The rough face
(Trælen) adds random Gaussian bumps and hollows, seeded, whose flanks are steep enough in places
to make the feeder slide on contact. Queries cast rays against the mesh.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import trimesh

from sim.params import Face as FaceParams

FaceKind = Literal["smooth", "rough"]


@dataclass
class RockFace:
    mesh: trimesh.Trimesh
    normal: np.ndarray

    def hit(self, origin: np.ndarray, direction: np.ndarray) -> tuple[float, np.ndarray] | None:
        """Distance along ``direction`` to the first rock surface ahead of ``origin`` and the
        surface normal there (pointing out of the rock, towards the rig), or ``None``."""
        tri = int(self.mesh.ray.intersects_first(origin[None, :], direction[None, :])[0])
        if tri < 0:
            return None
        nrm = self.mesh.face_normals[tri]
        v0 = self.mesh.vertices[self.mesh.faces[tri, 0]]
        denom = float(direction @ nrm)
        if abs(denom) < 1e-12:
            return None
        if denom > 0:
            nrm = -nrm
            denom = -denom
        return float((v0 - origin) @ nrm / denom), nrm


def build_face(
    collars_m: np.ndarray, toes_m: np.ndarray, kind: FaceKind, params: FaceParams, seed: int
) -> RockFace:
    collars = np.atleast_2d(collars_m)
    n = (np.atleast_2d(toes_m) - collars).sum(axis=0)
    n /= np.linalg.norm(n)
    a = np.cross(n, [0.0, 0.0, 1.0])
    a /= np.linalg.norm(a)
    b = np.cross(n, a)
    c = collars.mean(axis=0)
    rel = collars - c
    uv_c = np.stack([rel @ a, rel @ b], axis=1)
    w_c = rel @ n
    lo = uv_c.min(axis=0) - params.margin_m
    hi = uv_c.max(axis=0) + params.margin_m
    us = np.arange(lo[0], hi[0] + params.grid_m, params.grid_m)
    vs = np.arange(lo[1], hi[1] + params.grid_m, params.grid_m)
    U, V = np.meshgrid(us, vs, indexing="ij")
    uv = np.stack([U.ravel(), V.ravel()], axis=1)
    d2 = np.sum((uv[:, None, :] - uv_c[None, :, :]) ** 2, axis=2)
    wts = 1.0 / np.maximum(d2, 1e-9)
    W = (wts @ w_c) / wts.sum(axis=1)
    if kind == "rough":
        rng = np.random.default_rng(seed)
        area = float(np.prod(hi - lo))
        k = rng.poisson(params.rough_bumps_per_m2 * area)
        centres = rng.uniform(lo, hi, (k, 2))
        amps = rng.uniform(-1.0, 1.0, k) * params.rough_amplitude_m
        widths = rng.uniform(*params.rough_width_m, k)
        for cen, amp, wid in zip(centres, amps, widths, strict=True):
            W += amp * np.exp(-np.sum((uv - cen) ** 2, axis=1) / (2 * wid * wid))
    verts = c + uv[:, :1] * a + uv[:, 1:] * b + W[:, None] * n
    nu, nv = len(us), len(vs)
    idx = np.arange(nu * nv).reshape(nu, nv)
    q00, q10, q01, q11 = (
        idx[:-1, :-1].ravel(),
        idx[1:, :-1].ravel(),
        idx[:-1, 1:].ravel(),
        idx[1:, 1:].ravel(),
    )
    faces = np.concatenate([np.stack([q00, q10, q11], 1), np.stack([q00, q11, q01], 1)])
    mesh = trimesh.Trimesh(vertices=verts, faces=faces, process=False)
    return RockFace(mesh, n)
