"""The live 3D view of one rig (viser), drawn from the controller's state and the round's holes.

One viser server per rig on 127.0.0.1 (a free port); the browser reaches it only through the
server's ``/viewer/<rig_id>/`` proxy, behind the login. viser's own port answers only requests
that carry this viewer's random token (``X-Jumbo-Viewer``, which only the proxy knows), name it
by its loopback address in ``Host`` and come from no web page (no ``Origin``): anything else,
a local process or a page that rebinds its DNS name to 127.0.0.1, gets 403
(:func:`_guarded_serve`). Scene, in the rig frame (metres):

- the face: the plane fitted through the round's collars (``controller.workspace.fit_face``),
  as a translucent slab 5 cm thick, a little larger than the holes (a trimesh box);
- the boom: a trimesh cylinder from joint to joint (base, the joint frames and the feeder slew
  frame: ``link_poses``, eq. 1 per link) and the feeder as a beam from behind the slew frame out
  to its front (``slew_to_front_m + q7``), with the bit ahead of it;
- holes, collar → toe, of the round the rig is on (else its newest, :func:`server.rounds.viewed_round`): grey planned, blue drilling, then green within the type's tolerance,
  amber at risk, red out (``server.colours``: the face view's own rule); the current target: a
  sphere. The camera starts framed on the boom and the face; viser's panel starts minimised.

A thread redraws the boom at most at 10 Hz, and only when it moved (a still rig costs nothing),
and the holes every second when they changed.
"""

from __future__ import annotations

import contextlib
import functools
import hmac
import http
import io
import itertools
import secrets
import threading
from collections.abc import Iterator
from typing import Any

import numpy as np

from controller.kinematics.chain import link_poses
from controller.localhost import free_port
from controller.rig_model import front_of
from controller.workspace import fit_face
from server.colours import HOLE_FILLS, hole_shown, rgb
from server.deps import AppContext

TOKEN_HEADER = "X-Jumbo-Viewer"
_SERVE_LOCK = threading.Lock()


@contextlib.contextmanager
def _guarded_serve(token: str) -> Iterator[None]:
    """While viser starts its server: ``websockets.asyncio.server.serve`` (which viser calls)
    with a ``process_request`` that refuses every request but the proxy's, then viser's own.
    viser offers no hook for this; the patch lasts until its server is bound."""
    import websockets.asyncio.server as wss

    real = wss.serve
    want = token.encode()

    def serve(handler: Any, host: str, port: int, *a: Any, **kw: Any) -> Any:
        inner = kw.pop("process_request", None)

        def guard(conn: Any, request: Any) -> Any:
            h = request.headers
            if (
                not hmac.compare_digest(h.get(TOKEN_HEADER, "").encode(errors="replace"), want)
                or h.get("Host") != f"127.0.0.1:{port}"
                or h.get("Origin") is not None
            ):
                return conn.respond(http.HTTPStatus.FORBIDDEN, "only through the console\n")
            return inner(conn, request) if inner is not None else None

        return real(handler, host, port, *a, process_request=guard, **kw)

    with _SERVE_LOCK:
        setattr(wss, "serve", serve)  # noqa: B010 (a class, to mypy)
        try:
            yield
        finally:
            setattr(wss, "serve", real)  # noqa: B010


BOOM_RADIUS_M = 0.11
FEEDER_SECTION_M = (0.22, 0.26)
FEEDER_BEHIND_M = 1.6
"""The feed beam reaches this far behind the slew frame (a drawing, not a collision model)."""


def hole_colour(
    status: str, e_m: float | None, tolerance_m: float, verdict: str | None
) -> tuple[int, int, int]:
    """The hole's colour: the face view's own (:mod:`server.colours`)."""
    return rgb(HOLE_FILLS[hole_shown(status, e_m, tolerance_m, verdict)])


def boom_points(ctx: AppContext, q: np.ndarray, q7_m: float) -> np.ndarray:
    """Base, joints, slew frame, feeder front: the boom's polyline in the rig frame."""
    rig = ctx.rig
    poses = link_poses(rig.screws_s, rig.M, q, rig.origins_s)
    pts = [p[:3, 3] for p in poses]
    T = poses[-1]
    pts.append(front_of(T, rig.feeder.slew_to_front_m, q7_m))
    return np.array(pts)


@functools.cache
def _unit(shape: str) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and faces of a unit part along z, centred (trimesh, made once): a cylinder of
    radius 1 and length 1, or a 1 m box."""
    import trimesh

    m = (
        trimesh.creation.cylinder(1.0, 1.0, sections=12)
        if shape == "cylinder"
        else trimesh.creation.box((1.0, 1.0, 1.0))
    )
    return np.asarray(m.vertices), np.asarray(m.faces)


def _part(
    shape: str, a: np.ndarray, b: np.ndarray, section_m: tuple[float, float]
) -> tuple[np.ndarray, np.ndarray]:
    """The unit part stretched from ``a`` to ``b`` (its z), ``section_m`` across (x, y)."""
    v, f = _unit(shape)
    length = float(np.linalg.norm(b - a))
    R = _frame_from_x((b - a) / max(length, 1e-9))[:, [1, 2, 0]]  # its z along the segment
    return (v * [section_m[0], section_m[1], length]) @ R.T + (a + b) / 2, f


def boom_mesh(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The boom with volume, vertices and faces in the rig frame: a cylinder per link between
    consecutive points, the feeder (the last segment, slew frame → front) as a beam reaching
    ``FEEDER_BEHIND_M`` behind the slew frame, and a bit 0.4 m ahead of the front."""
    parts = [
        _part("cylinder", a, b, (BOOM_RADIUS_M, BOOM_RADIUS_M))
        for a, b in itertools.pairwise(points[:-1])
        if np.linalg.norm(b - a) > 1e-3
    ]
    slew, front = points[-2], points[-1]
    axis = (front - slew) / max(float(np.linalg.norm(front - slew)), 1e-9)
    parts.append(_part("box", slew - FEEDER_BEHIND_M * axis, front, FEEDER_SECTION_M))
    parts.append(_part("cylinder", front, front + 0.4 * axis, (0.024, 0.024)))
    offsets = np.cumsum([0] + [len(v) for v, _ in parts[:-1]])
    verts = np.vstack([v for v, _ in parts]).astype(np.float32)
    faces = np.vstack([f + o for (_, f), o in zip(parts, offsets, strict=True)]).astype(np.uint32)
    return verts, faces


def _frame_from_x(x: np.ndarray) -> np.ndarray:
    """A rotation whose first column is the unit vector ``x`` (z kept as near up as it can)."""
    up = np.array([0.0, 0.0, 1.0]) if abs(x[2]) < 0.95 else np.array([0.0, 1.0, 0.0])
    y = np.cross(up, x)
    y /= np.linalg.norm(y)
    return np.column_stack([x, y, np.cross(x, y)])


def framing(collars: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The camera's start: looking at the midpoint of the rig's base and the face's centre, from
    behind the rig, to its right and above, close enough that the boom fills the view."""
    centre = collars.mean(axis=0)
    look = np.array([centre[0] * 0.55, centre[1] * 0.5, max(1.5, centre[2] * 0.8)])
    reach = max(float(np.linalg.norm(centre[:2])), 4.0)
    return look + np.array([-0.62 * reach, -0.42 * reach, 0.32 * reach]), look


def face_slab(collars: np.ndarray, toes: np.ndarray) -> Any:
    """The fitted face as a slab 5 cm thick, 1 m beyond the outermost collars (trimesh)."""
    import trimesh

    face = fit_face(collars, toes)
    uv = face.collars_uv
    lo, hi = uv.min(axis=0) - 1.0, uv.max(axis=0) + 1.0
    slab = trimesh.creation.box((float(hi[0] - lo[0]), float(hi[1] - lo[1]), 0.05))
    u, v = face.basis[0], face.basis[1]
    T = np.eye(4)
    T[:3, :3] = np.column_stack([u, v, np.cross(u, v)])
    T[:3, 3] = face.centre + ((lo + hi) / 2)[0] * u + ((lo + hi) / 2)[1] * v
    slab.apply_transform(T)
    return slab


def round_shown(db: Any, ctx: AppContext, rig_id: str) -> Any:
    """The round whose holes the view of ``rig_id`` draws (:func:`server.rounds.viewed_round`
    of the rig's state as the hub has it now), or ``None``."""
    from server.rounds import viewed_round

    st = ctx.hub.state(rig_id) if ctx.hub is not None else None
    return viewed_round(db, rig_id, st.round_id if st is not None else None)


class RigViewer:
    def __init__(self, ctx: AppContext, rig_id: str) -> None:
        import viser

        self.ctx, self.rig_id = ctx, rig_id
        self.token = secrets.token_urlsafe(24)
        """What the proxy shows viser's port (``TOKEN_HEADER``); nobody else knows it."""
        # viser prints its own port's URL whatever ``verbose`` says; that port answers only the
        # console's proxy, so the URL would only invite a 403: it goes unprinted
        with _guarded_serve(self.token), contextlib.redirect_stdout(io.StringIO()):
            self.server = viser.ViserServer(
                host="127.0.0.1", port=free_port(), label=f"rig {rig_id}", verbose=False
            )
        self.port = self.server.get_port()
        self.server.scene.set_up_direction("+z")
        # the view, not viser's developer panel (minimised: one click brings it back)
        self.server.gui.configure_theme(show_logo=False, show_share_button=False)
        self.server.gui.main_panel.minimize()
        self._frame_camera(np.array([[11.0, 0.0, 2.0]]))  # until a round's face is known
        self._holes_key: Any = None
        self._boom_key: Any = None
        _unit("cylinder"), _unit("box")  # trimesh imported now, not at the first draw
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"viewer-{rig_id}", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        k = 0
        while not self._stop.wait(0.1):
            try:
                self._draw_boom()
                if k % 10 == 0:
                    self._draw_holes()
            except Exception:  # drawing must never take the server down
                import logging

                logging.getLogger("jumbo.server").exception("viewer %s", self.rig_id)
            k += 1

    def _draw_boom(self) -> None:
        hub = self.ctx.hub
        st = hub.state(self.rig_id) if hub is not None else None
        if st is None:
            return
        key = (tuple(np.round(st.joints, 3)), round(st.q7_m, 3))  # 1 mrad, 1 mm: a still rig
        if key == self._boom_key:
            return
        self._boom_key = key
        verts, faces = boom_mesh(boom_points(self.ctx, np.array(st.joints), st.q7_m))
        self.server.scene.add_mesh_simple(
            "/boom", verts, faces, color=(235, 160, 20), cast_shadow=False, receive_shadow=False
        )

    def _frame_camera(self, collars: np.ndarray) -> None:
        position, look_at = framing(collars)
        self.server.initial_camera.position = tuple(position)
        self.server.initial_camera.look_at = tuple(look_at)

    def _draw_holes(self) -> None:
        from server.api.rounds import detail

        with self.ctx.db.session() as db:
            rnd = round_shown(db, self.ctx, self.rig_id)
            if rnd is None:
                return
            d = detail(db, self.ctx, rnd, keep=True)
        current = d.state.get("hole") if d.state else None
        key = (d.id, tuple((h.id, h.status, h.e_m, h.verdict) for h in d.holes), current)
        if key == self._holes_key:
            return
        new_round = self._holes_key is None or self._holes_key[0] != d.id
        self._holes_key = key
        collars = np.array([h.collar_rig_m for h in d.holes])
        toes = np.array([h.toe_rig_m for h in d.holes])
        scene = self.server.scene
        if new_round:
            self._frame_camera(collars)
            slab = face_slab(collars, toes)
            scene.add_mesh_simple(
                "/face",
                np.asarray(slab.vertices, dtype=np.float32),
                np.asarray(slab.faces, dtype=np.uint32),
                color=(190, 180, 165),
                opacity=0.5,
                side="double",
                cast_shadow=False,
                receive_shadow=False,
            )
        segs = np.stack([collars, toes], axis=1).astype(np.float32)
        colours = np.array(
            [[hole_colour(h.status, h.e_m, h.tolerance_m, h.verdict)] * 2 for h in d.holes],
            dtype=np.uint8,
        )
        scene.add_line_segments("/holes", segs, colours, thickness=0.06)
        target = next((h for h in d.holes if h.id == current), None)
        if target is not None:
            scene.add_icosphere(
                "/target", radius=0.12, color=(0, 110, 255), position=np.array(target.collar_rig_m)
            )
        else:
            scene.add_icosphere("/target", radius=0.12, color=(0, 110, 255), visible=False)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)
        self.server.stop()


def start_viewers(ctx: AppContext) -> None:
    for rig_id in ctx.settings.rig_ids:
        ctx.viewers[rig_id] = RigViewer(ctx, rig_id)
