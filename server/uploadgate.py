"""The upload routes' login, checked before their body is read.

FastAPI reads and parses a route's form (multipart) on the event loop before it solves the
route's dependencies, the login among them: a review's anonymous upload of 0.2 MiB holding
999 empty file parts and 999 fields held the loop 60-70 ms each, and four such clients held an
e-stop 0.8 s. For a ``POST`` to an upload route (``server/limits.py`` ``UPLOAD_PATHS``) this
middleware asks first, on a worker thread (the database), what the route will ask: a live
session, its CSRF header, the operator role and a chosen password
(:func:`server.deps.allowed`). Refused, the answer goes out at once and the body is never read
(the connection closed); let through, the route checks it all again as before.
"""

from __future__ import annotations

from fastapi import HTTPException, Request
from starlette.concurrency import run_in_threadpool
from starlette.types import ASGIApp, Receive, Scope, Send

from server.deps import AppContext, allowed
from server.limits import UPLOAD_PATHS
from server.responses import SafeJSONResponse


def _refusal(request: Request) -> HTTPException | None:
    ctx: AppContext = request.app.state.ctx
    with ctx.db.session() as db:
        try:
            allowed(request, db, "operator", touch=False)
        except HTTPException as exc:
            return exc
    return None


class UploadGate:
    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if (
            scope["type"] == "http"
            and scope.get("method") == "POST"
            and UPLOAD_PATHS.fullmatch(str(scope.get("path", "")))
        ):
            refused = await run_in_threadpool(_refusal, Request(scope))
            if refused is not None:
                response = SafeJSONResponse(
                    {"detail": refused.detail},
                    status_code=refused.status_code,
                    headers={"connection": "close"},
                )
                await response(scope, receive, send)
                return
        await self.app(scope, receive, send)
