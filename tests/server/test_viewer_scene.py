"""The 3D view's scene: the boom, feeder and face as closed meshes where the kinematics put
them, the camera framed on them, holes coloured as the face view colours them."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

from controller.rig_model import parse_rig
from server.viewer import COLOURS, boom_mesh, boom_points, face_slab, framing, hole_colour

RIG = parse_rig(
    (Path(__file__).resolve().parents[2] / "controller" / "rigs" / "zeta_x.toml").read_text()
)
CTX = SimpleNamespace(rig=RIG)


@settings(max_examples=40, deadline=None)
@given(
    q=st.lists(st.floats(-0.4, 0.4), min_size=len(RIG.screws_s), max_size=len(RIG.screws_s)),
    q7=st.floats(0.0, 1.0),
)
def test_the_boom_mesh_reaches_from_the_base_to_the_feeder_front(q: list[float], q7: float) -> None:
    pts = boom_points(CTX, np.array(q), q7)  # type: ignore[arg-type]
    verts, faces = boom_mesh(pts)
    mesh = trimesh.Trimesh(verts, faces, process=False)
    assert mesh.volume > 0.05  # parts with volume, not lines
    lo, hi = mesh.bounds
    for p in (pts[0], pts[-1]):  # the base and the feeder front are inside the drawn boom
        assert np.all(p >= lo - 0.2) and np.all(p <= hi + 0.2)
    front = pts[-1]
    assert np.min(np.linalg.norm(mesh.vertices - front, axis=1)) < 0.3


def test_the_face_slab_holds_every_collar_and_the_camera_sees_boom_and_face() -> None:
    collars = np.array([[11.0, y, z] for y in (-2.0, 0.0, 2.0) for z in (0.5, 2.5, 4.5)])
    toes = collars + [5.0, 0.0, 0.0]
    slab = face_slab(collars, toes)
    assert slab.volume > 0
    assert np.all(np.abs(slab.nearest.signed_distance(collars)) < 0.03)  # on the slab
    position, look = framing(collars)
    assert position[0] < 0 and position[2] > look[2]  # behind the rig and above
    assert 0 < look[0] < collars[:, 0].mean()  # between the rig and the face
    assert np.linalg.norm(position - look) < 12  # close: the boom is not a thin stick


def test_holes_are_coloured_by_their_e_against_the_tolerance() -> None:
    assert hole_colour("planned", None, 0.03, None) == COLOURS["planned"]
    assert hole_colour("drilling", None, 0.03, None) == COLOURS["drilling"]
    assert hole_colour("drilled", 0.029, 0.03, "within") == COLOURS["within"]
    assert hole_colour("drilled", 0.02, 0.03, "at risk") == COLOURS["at risk"]
    assert hole_colour("drilled", 0.12, 0.03, "within") == COLOURS["out"]  # drilled is not green
