"""The live 3D view of one rig (viser), drawn from the controller's state and the round's holes.

One viser server per rig on 127.0.0.1 (a free port); the browser reaches it only through the
server's ``/viewer/<rig_id>/`` proxy, behind the login. viser's own port answers only requests
that carry this viewer's random token (``X-Jumbo-Viewer``, which only the proxy knows), name it
by its loopback address in ``Host`` and come from no web page (no ``Origin``): anything else,
a local process or a page that rebinds its DNS name to 127.0.0.1, gets 403
(:func:`_guarded_serve`). Scene, in the rig frame (metres):

- the face: the plane fitted through the round's collars (``controller.workspace.fit_face``),
  as a translucent quad a little larger than the holes;
- the boom: a polyline through the base, the joint frames and the feeder slew frame
  (``link_poses``, eq. 1 per link), then the feeder out to its front (``slew_to_front_m + q7``);
- planned holes: collar → toe, grey; drilled holes coloured by the collar deviation the
  controller measured (green < 5 cm, amber < 10 cm, red beyond); the current target: a sphere.

A thread redraws the boom at 10 Hz from the latest state and the holes every second.
"""

from __future__ import annotations

import contextlib
import hmac
import http
import secrets
import threading
from collections.abc import Iterator
from typing import Any

import numpy as np

from controller.kinematics.chain import link_poses
from controller.localhost import free_port
from controller.workspace import fit_face
from server.deps import AppContext

GREY = (150, 150, 150)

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


def deviation_colour(e_m: float | None) -> tuple[int, int, int]:
    if e_m is None:
        return GREY
    if e_m < 0.05:
        return (26, 160, 60)
    if e_m < 0.10:
        return (220, 160, 0)
    return (210, 40, 40)


def boom_points(ctx: AppContext, q: np.ndarray, q7_m: float) -> np.ndarray:
    """Base, joints, slew frame, feeder front: the boom's polyline in the rig frame."""
    rig = ctx.rig
    poses = link_poses(rig.screws_s, rig.M, q, rig.origins_s)
    pts = [p[:3, 3] for p in poses]
    T = poses[-1]
    pts.append(T[:3, 3] + (rig.feeder.slew_to_front_m + q7_m) * T[:3, 0])
    return np.array(pts)


def face_quad(collars: np.ndarray, toes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    face = fit_face(collars, toes)
    uv = face.collars_uv
    lo, hi = uv.min(axis=0) - 1.0, uv.max(axis=0) + 1.0
    corners = [(lo[0], lo[1]), (hi[0], lo[1]), (hi[0], hi[1]), (lo[0], hi[1])]
    verts = np.array([face.centre + u * face.basis[0] + v * face.basis[1] for u, v in corners])
    return verts.astype(np.float32), np.array([[0, 1, 2], [0, 2, 3]], dtype=np.uint32)


class RigViewer:
    def __init__(self, ctx: AppContext, rig_id: str) -> None:
        import viser

        self.ctx, self.rig_id = ctx, rig_id
        self.token = secrets.token_urlsafe(24)
        """What the proxy shows viser's port (``TOKEN_HEADER``); nobody else knows it."""
        with _guarded_serve(self.token):
            self.server = viser.ViserServer(
                host="127.0.0.1", port=free_port(), label=f"rig {rig_id}", verbose=False
            )
        self.port = self.server.get_port()
        self.server.scene.set_up_direction("+z")
        # behind and above the rig, looking at the face ~11 m ahead
        self.server.initial_camera.position = (-7.0, -9.0, 7.0)
        self.server.initial_camera.look_at = (8.0, 0.0, 2.0)
        self._holes_key: Any = None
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
        pts = boom_points(self.ctx, np.array(st.joints), st.q7_m)
        segs = np.stack([pts[:-1], pts[1:]], axis=1).astype(np.float32)
        colours = np.zeros_like(segs, dtype=np.uint8)
        colours[:] = (255, 170, 0)
        colours[-1] = (40, 40, 40)  # the feeder
        self.server.scene.add_line_segments("/boom", segs, colours, thickness=0.12)

    def _draw_holes(self) -> None:
        from sqlalchemy import select

        from server.api.rounds import detail
        from server.db import RoundRow

        with self.ctx.db.session() as db:
            rnd = db.scalar(
                select(RoundRow).where(RoundRow.rig_id == self.rig_id).order_by(RoundRow.id.desc())
            )
            if rnd is None:
                return
            d = detail(db, self.ctx, rnd)
        current = d.state.get("hole") if d.state else None
        key = (d.id, tuple((h.id, h.status, h.e_m) for h in d.holes), current)
        if key == self._holes_key:
            return
        self._holes_key = key
        collars = np.array([h.collar_rig_m for h in d.holes])
        toes = np.array([h.toe_rig_m for h in d.holes])
        verts, faces = face_quad(collars, toes)
        scene = self.server.scene
        scene.add_mesh_simple(
            "/face", verts, faces, color=(120, 110, 100), opacity=0.45, side="double"
        )
        segs = np.stack([collars, toes], axis=1).astype(np.float32)
        colours = np.array(
            [[deviation_colour(h.e_m) if h.status == "drilled" else GREY] * 2 for h in d.holes],
            dtype=np.uint8,
        )
        scene.add_line_segments("/holes", segs, colours, thickness=0.04)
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
