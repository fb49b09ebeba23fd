"""The FastAPI application: routers, the console's static files, security headers, and the rig
link started and stopped with the app.

    app = create_app(settings)        # uvicorn server.app:... is not used: the factory is explicit
"""

from __future__ import annotations

import sys
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.openapi.utils import get_openapi
from fastapi.responses import FileResponse
from fastapi.staticfiles import StaticFiles
from sqlalchemy.exc import OperationalError
from starlette.datastructures import MutableHeaders
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from controller.approval import load_key
from controller.link import ZenohConfig
from controller.rig_model import load_rig
from server import offload
from server.api import auth as auth_api
from server.api import live as live_api
from server.api import plans, rigs, round_files, rounds, surveys
from server.auth import ensure_first_admin
from server.db import open_database
from server.deps import AppContext
from server.ingest import Ingest
from server.limits import BodyLimit
from server.live import LiveHub
from server.responses import SafeJSONResponse, http_error
from server.settings import Settings
from server.uploadgate import UploadGate

WEB = Path(__file__).resolve().parent.parent / "web"

ERROR_SCHEMA: dict[str, Any] = {
    "title": "Error",
    "type": "object",
    "required": ["detail"],
    "properties": {
        "detail": {"type": "string"},
        "source": {"type": "string"},
        "problems": {
            "type": "array",
            "items": {
                "type": "object",
                "properties": {
                    "hole": {"type": ["string", "null"]},
                    "field": {"type": "string"},
                    "message": {"type": "string"},
                },
            },
        },
    },
}
"""The body of every refused request (422 here; the same shape for 4xx elsewhere)."""

SECURITY_HEADERS = {
    "Content-Security-Policy": (
        "default-src 'self'; img-src 'self' data: blob:; style-src 'self' 'unsafe-inline'; "
        "script-src 'self'; connect-src 'self'; frame-src 'self'; frame-ancestors 'self'; "
        "base-uri 'none'; form-action 'self'"
    ),
    "X-Content-Type-Options": "nosniff",
    "X-Frame-Options": "SAMEORIGIN",
    "Referrer-Policy": "no-referrer",
    "Cross-Origin-Opener-Policy": "same-origin",
    "Permissions-Policy": "camera=(), microphone=(), geolocation=()",
}


class SecurityHeaders:
    """Every HTTP response, whatever produced it (a route, a refusal, a 500), gets
    ``SECURITY_HEADERS`` unless it set its own, and under ``/api/`` ``Cache-Control: no-store``."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        api = str(scope.get("path", "")).startswith("/api/")

        async def with_headers(message: Message) -> None:
            if message["type"] == "http.response.start":
                headers = MutableHeaders(scope=message)
                for k, v in SECURITY_HEADERS.items():
                    if k not in headers:
                        headers[k] = v
                if api and "cache-control" not in headers:
                    headers["Cache-Control"] = "no-store"
            await send(message)

        await self.app(scope, receive, with_headers)


def bootstrap(settings: Settings) -> tuple[AppContext, str | None]:
    """Open (and migrate) the database; create the first admin on an empty one. Returns the
    context and the first admin's one-time password (``None`` when users exist)."""
    settings.data_dir.mkdir(parents=True, exist_ok=True)
    db = open_database(settings.database_url)
    with db.session() as s:
        password = ensure_first_admin(s)
    key = load_key(settings.command_key_file) if settings.command_key_file else None
    return AppContext(settings=settings, db=db, rig=load_rig(None), command_key=key), password


GRACEFUL_SHUTDOWN_S = 3
"""At a stop (Ctrl-C), requests still running after this long are cut off; the lifespan's end
then kills the parser workers, so an upload still parsing is refused (nothing stored) instead of
holding the exit for up to the parse's 60 s timeout."""


def uvicorn_options() -> dict[str, Any]:
    """How ``jumbo up`` and ``jumbo serve`` run the app under uvicorn, but for where it
    listens and its proxy headers:

    - httptools, its headers bounded (h11, in Python, held the event loop from e-stops);
    - a stop cuts off requests after :data:`GRACEFUL_SHUTDOWN_S`;
    - WebSockets without per-message deflate. uvicorn compresses each frame on the event loop
      that answers the e-stop: a 2000-hole round's live snapshot (some 0.75 MB) held it for
      tens of ms, and 4 browsers reconnecting to it put the e-stop's API p99 at 111 ms, 44 ms
      without (``bench/bench_estop.py --loads sockets``). A round's frames are small but for
      that snapshot, which a 150-hole round's is some 60 KB of."""
    from server.httpguard import BoundedHttpToolsProtocol

    return {
        "log_level": "warning",
        "http": BoundedHttpToolsProtocol,
        "timeout_graceful_shutdown": GRACEFUL_SHUTDOWN_S,
        "ws": "websockets-sansio",
        "ws_per_message_deflate": False,
    }


def _close_viewers(ctx: AppContext) -> None:
    for v in ctx.viewers.values():
        v.close()
    ctx.viewers.clear()


def _connect_rigs(ctx: AppContext) -> None:
    """The rigs' hub (Zenoh) and, first, the 3-D viewers; the viewers closed again if the hub
    cannot start."""
    from server.link import RigHub

    ingest = Ingest(ctx)
    s = ctx.settings
    user, password = s.zenoh_user, s.zenoh_password
    if s.zenoh_credentials_file is not None:
        from controller.zenoh_access import read_credentials

        creds = read_credentials(s.zenoh_credentials_file)
        user, password = creds.user, creds.password
    if s.viewer:  # first: its start (viser, trimesh) holds this process for a while,
        from server.viewer import start_viewers  # and no heartbeat must wait on it

        start_viewers(ctx)
    try:
        ctx.hub = RigHub(
            s.rig_ids,
            ZenohConfig(
                mode=s.zenoh_mode,
                connect=s.zenoh_connect,
                listen=s.zenoh_listen,
                user=user,
                password=password,
                tls_ca=str(s.zenoh_tls_ca) if s.zenoh_tls_ca else None,
            ),
            ingest.on_event,
            ingest.on_state,
            s.supervision_period_s,
            on_online=ingest.catch_up,
            on_offline=ingest.rig_offline,
            command_key=ctx.command_key,
            # its own process (its own GIL) where it can share the router
            heartbeat_process=bool(s.zenoh_connect) and not s.zenoh_listen,
        )
    except BaseException:  # the viewers' servers and threads do not outlive a failed start
        _close_viewers(ctx)
        raise


def _problem(err: Any) -> dict[str, Any]:
    """One of a request's problems: the field by its path, and what is wrong. A body that is not
    JSON at all (FastAPI's ``json_invalid``, whose path ends in the character's offset) is the
    body's problem, with where and why."""
    loc = [p for p in err.get("loc", ()) if p != "body"]
    msg = str(err.get("msg", "invalid"))
    if err.get("type") == "json_invalid" and loc and isinstance(loc[-1], int):
        why = (err.get("ctx") or {}).get("error", "")
        msg, loc = (
            f"not valid JSON ({why or msg}) at character {loc[-1]}; a JSON object expected",
            [],
        )
    return {"hole": None, "field": ".".join(str(p) for p in loc) or "(body)", "message": msg}


GIL_SWITCH_S = 0.0005
"""Python's switch interval in the server's process (its default is 5 ms). The event loop, which
answers the e-stop, gives up the GIL at every wait for I/O and then queues for it behind the
request threads' Python work; at 5 ms a turn, four viewers reading a 2000-hole round without
pause held an e-stop 0.3 s at p99 (bench/bench_estop.py --loads viewers)."""


def for_the_estop() -> None:
    """The server's process set for its e-stop (:data:`GIL_SWITCH_S`): called by the process
    entries (``jumbo serve``, ``jumbo up``) before they serve, not by :func:`create_app`, which
    tests and tools call inside processes of their own."""
    sys.setswitchinterval(GIL_SWITCH_S)


def create_app(ctx: AppContext, connect_rigs: bool = True) -> FastAPI:
    users = [0]  # lifespans running: tests enter one app from several clients

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        users[0] += 1
        try:
            if connect_rigs and users[0] == 1:
                _connect_rigs(ctx)
        except BaseException:  # not started: the next start connects them
            users[0] -= 1
            raise
        offload.opened()  # once started: a failed start has no end to count
        try:
            yield
        finally:
            users[0] -= 1
            offload.closed()  # the last: a parse still running (a hostile file) holds no exit
            if users[0] == 0:
                _close_viewers(ctx)
                if ctx.hub is not None:
                    ctx.hub.close()
                    ctx.hub = None

    ctx.live = ctx.live or LiveHub()
    docs = ctx.settings.api_docs
    app = FastAPI(
        docs_url="/docs" if docs else None,
        redoc_url="/redoc" if docs else None,
        title="Jumbo Console",
        version="0.1.0",
        lifespan=lifespan,
        description="Drill plans, surveys, rounds and reports for autonomous drill jumbos.",
        default_response_class=SafeJSONResponse,
    )
    app.add_exception_handler(StarletteHTTPException, http_error)
    app.state.ctx = ctx
    app.add_middleware(UploadGate)  # inside the body limit: an upload's login before its body
    app.add_middleware(BodyLimit)

    # Outside Starlette's own error handler, so its 500s get the headers too.
    build = app.build_middleware_stack
    app.build_middleware_stack = lambda: SecurityHeaders(build())  # type: ignore[method-assign]

    @app.exception_handler(OperationalError)
    async def database_error(request: Request, exc: OperationalError) -> SafeJSONResponse:
        """The database refused a write (disk full, locked, gone): the transaction was rolled
        back, nothing of the request is stored; say so rather than a bare 500."""
        text = str(exc.orig) if exc.orig is not None else str(exc)
        if "full" in text.lower():
            return SafeJSONResponse(
                {
                    "detail": "the database is full (disk or quota): nothing was stored; free space and retry"
                },
                status_code=507,
            )
        return SafeJSONResponse(
            {"detail": f"the database is unavailable ({text[:200]}): nothing was stored"},
            status_code=503,
        )

    @app.exception_handler(RequestValidationError)
    async def request_invalid(request: Request, exc: RequestValidationError) -> SafeJSONResponse:
        """Every 4xx body has one shape, ``{"detail": str, "problems": [...]}``: the same as a
        refused plan's, so the console shows both the same way."""
        problems = [_problem(e) for e in exc.errors()]
        first = problems[0] if problems else {"field": "(request)", "message": "invalid"}
        return SafeJSONResponse(
            {
                "detail": f"request refused: {first['field']}: {first['message']}",
                "problems": problems,
            },
            status_code=422,
        )

    def openapi() -> dict[str, Any]:
        """FastAPI's document, with its 422 schema replaced by the one the server sends."""
        if app.openapi_schema is None:
            doc = get_openapi(
                title=app.title, version=app.version, description=app.description, routes=app.routes
            )
            schemas = doc.setdefault("components", {}).setdefault("schemas", {})
            schemas["HTTPValidationError"] = ERROR_SCHEMA
            app.openapi_schema = doc
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]

    for r in (
        auth_api.router,
        plans.router,
        surveys.router,
        rounds.router,
        round_files.router,
        rigs.router,
    ):
        app.include_router(r)
    app.include_router(live_api.router)
    if ctx.settings.viewer:
        from server.api import viewer as viewer_api

        app.include_router(viewer_api.router)

    @app.get("/", include_in_schema=False)
    def index() -> FileResponse:
        return FileResponse(WEB / "index.html")

    @app.get("/favicon.ico", include_in_schema=False)
    def favicon() -> FileResponse:  # what a browser (or a bookmark) asks for without the page
        return FileResponse(WEB / "favicon.svg", media_type="image/svg+xml")

    app.mount("/web", StaticFiles(directory=WEB), name="web")
    return app
