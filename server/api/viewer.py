"""The 3D view through the server's own origin: viser's HTTP and WebSocket, proxied from its
loopback port, behind the same login. viser's client opens its WebSocket at the page's URL
without the trailing slash (``/viewer/<rig_id>``) with the subprotocol ``viser-v<version>``."""

from __future__ import annotations

import asyncio
import contextlib
from typing import Any

import httpx
import websockets
from fastapi import APIRouter, HTTPException, WebSocket, WebSocketDisconnect
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import Response

from server.deps import AppContext, CtxDep, Viewer, websocket_login
from server.strictjson import StrictJsonRoute
from server.viewer import TOKEN_HEADER

router = APIRouter(route_class=StrictJsonRoute, tags=["viewer"], include_in_schema=False)

# viser's page is a bundled single-page app: inline styles, blob workers and WebAssembly.
VIEWER_CSP = (
    "default-src 'self'; img-src 'self' data: blob:; style-src 'self' 'unsafe-inline'; "
    "script-src 'self' 'unsafe-inline' 'unsafe-eval' 'wasm-unsafe-eval' blob:; "
    "worker-src 'self' blob:; connect-src 'self' data: blob:; font-src 'self' data:; "
    "frame-ancestors 'self'"
)


VIEWER_ROUND = 0
"""The live hub's key for viewer sockets: no round has id 0, so they get only ``logout``."""

GONE = (websockets.ConnectionClosed, WebSocketDisconnect, OSError, RuntimeError)
"""How a proxied socket ends when one side leaves."""


def _viewer(ctx: AppContext, rig_id: str) -> Any:
    v = ctx.viewers.get(rig_id)
    if v is None:
        raise HTTPException(404, f"no 3D view for rig {rig_id!r}")
    return v


@router.get("/viewer/{rig_id}/{path:path}")
async def viewer_http(rig_id: str, path: str, caller: Viewer, ctx: CtxDep) -> Response:
    v = _viewer(ctx, rig_id)
    async with httpx.AsyncClient(timeout=10) as client:
        r = await client.get(f"http://127.0.0.1:{v.port}/{path}", headers={TOKEN_HEADER: v.token})
    headers = {"Content-Security-Policy": VIEWER_CSP, "Cache-Control": "no-cache"}
    return Response(
        r.content,
        status_code=r.status_code,
        media_type=r.headers.get("content-type"),
        headers=headers,
    )


@router.websocket("/viewer/{rig_id}")
async def viewer_ws(ws: WebSocket, rig_id: str) -> None:
    """Bytes both ways until either side leaves; a leaving browser (the normal end) or viser
    going away ends it quietly, never as an unhandled exception."""
    ctx: AppContext = ws.app.state.ctx
    login = await run_in_threadpool(websocket_login, ws)
    if login is None:
        await ws.close(code=4401)
        return
    v = ctx.viewers.get(rig_id)
    if v is None:
        await ws.close(code=4404)
        return
    session_end = ctx.live.subscribe(VIEWER_ROUND, login[1])  # gets "logout" when it ends
    try:
        await _proxy(ws, v.port, v.token, session_end)
    finally:
        ctx.live.unsubscribe(VIEWER_ROUND, session_end)


async def _proxy(ws: WebSocket, port: int, token: str, session_end: Any) -> None:
    protocols = [p.strip() for p in ws.headers.get("sec-websocket-protocol", "").split(",") if p]
    with contextlib.suppress(*GONE):
        async with websockets.connect(
            f"ws://127.0.0.1:{port}",
            additional_headers={TOKEN_HEADER: token},
            subprotocols=protocols or None,  # type: ignore[arg-type]
            max_size=None,
            open_timeout=10,
        ) as up:
            await ws.accept(subprotocol=up.subprotocol)

            async def down() -> None:
                async for msg in up:
                    if isinstance(msg, bytes):
                        await ws.send_bytes(msg)
                    else:
                        await ws.send_text(msg)

            async def upward() -> None:
                while True:
                    m = await ws.receive()
                    if m["type"] == "websocket.disconnect":
                        return
                    if m.get("bytes") is not None:
                        await up.send(m["bytes"])
                    elif m.get("text") is not None:
                        await up.send(m["text"])

            tasks = [
                asyncio.create_task(down()),
                asyncio.create_task(upward()),
                asyncio.create_task(session_end.queue.get()),  # logout, a password change
            ]
            try:
                await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
            finally:
                for t in tasks:
                    t.cancel()
                # retrieve every end (a closed socket's error is the normal end here)
                await asyncio.gather(*tasks, return_exceptions=True)
    with contextlib.suppress(*GONE):
        await ws.close()
