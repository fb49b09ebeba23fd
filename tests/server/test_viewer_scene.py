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
from server.colours import HOLE_FILLS, hole_shown, rgb
from server.viewer import boom_mesh, boom_points, face_slab, framing, hole_colour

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


@given(
    status=st.sampled_from(
        ["planned", "drilling", "drilled", "skipped", "excluded", "unreachable"]
    ),
    e_m=st.none() | st.floats(0, 0.5),
    tolerance_m=st.floats(0.005, 0.2),
    verdict=st.sampled_from([None, "within", "at risk", "out"]),
)
def test_a_hole_is_shown_by_its_e_against_its_tolerance_else_by_its_status(
    status: str, e_m: float | None, tolerance_m: float, verdict: str | None
) -> None:
    shown = hole_shown(status, e_m, tolerance_m, verdict)
    if e_m is None:
        assert shown == status  # drilled with no e: its own grey, never green
    elif e_m > tolerance_m:
        assert shown == "out"  # a drilled hole at 12 cm is red, whatever was said at contact
    else:
        assert shown == ("at risk" if verdict == "at risk" else "within")
    assert hole_colour(status, e_m, tolerance_m, verdict) == rgb(HOLE_FILLS[shown])


def test_the_console_has_the_same_palette() -> None:
    wire = (Path(__file__).resolve().parents[2] / "web" / "wire.js").read_text()
    for name, hex_colour in HOLE_FILLS.items():
        assert f'"{name}": "{hex_colour}"' in wire
    assert rgb("#1a7f37") == (26, 127, 55)
