"""Request body limits, before anything parses the body: a declared ``Content-Length`` over the
limit is refused at once (413), and a body streamed without one is cut off when it passes the
limit. So a 300 MB upload never reaches the multipart parser or the disk.

Only the upload routes (:data:`UPLOAD_PATHS`: a plan, a survey, a round's face scan and
as-drilled survey) take up to :data:`MAX_BODY_BYTES`, and a round's excluded holes up to
:data:`MAX_EXCLUDED_BODY_BYTES` (each decoded off the event loop); every other request at most
:data:`MAX_SMALL_BODY_BYTES`. The routes with a JSON body (a login, a round, its excluded holes)
have it decoded on the event loop before the login is checked, as FastAPI does: 13 MiB of JSON
sent with no login held every other request, an e-stop's included, for 0.3–1.2 s."""

from __future__ import annotations

import json
import re
from typing import Any

from starlette.exceptions import HTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

MAX_BODY_BYTES = 16 * 1024 * 1024
"""Twice the largest plan file (8 MiB) plus multipart overhead."""
MAX_SMALL_BODY_BYTES = 64 * 1024
"""Any other request's body: a round's 150 excluded hole ids are some 3 KiB; 64 KiB of JSON
decode in about a millisecond."""
UPLOAD_PATHS = re.compile(r"/api/(plans|surveys|rounds/[^/]+/(face-scan|as-drilled))/?")
MAX_EXCLUDED_BODY_BYTES = 1024 * 1024
"""A round's excluded holes: up to a plan's 2000 ids of 64 characters, 4 bytes each in UTF-8,
some 520 kB (decoded on a worker thread, not on the event loop: server/api/rounds.py)."""
EXCLUDED_PATH = re.compile(r"/api/rounds/[^/]+/excluded/?")


def _size(n_bytes: int) -> str:
    mib = 1024 * 1024
    return f"{n_bytes // mib} MiB" if n_bytes >= mib else f"{n_bytes // 1024} KiB"


def _too_large(limit: int, where: str) -> str:
    return f"request body larger than {_size(limit)} ({where})"


class BodyTooLargeError(HTTPException):
    """A body streamed past its limit. An HTTP exception, so that FastAPI, which turns any
    other error met while it reads a body into a 400 ("error parsing the body"), lets it through
    as the 413 it is."""

    def __init__(self, limit: int, where: str) -> None:
        super().__init__(413, _too_large(limit, where))


def limit_of(path: str) -> tuple[int, str]:
    """A request's body limit at ``path``, and what the limit is (for its refusal)."""
    if UPLOAD_PATHS.fullmatch(path):
        return MAX_BODY_BYTES, "an upload's limit"
    if EXCLUDED_PATH.fullmatch(path):
        return MAX_EXCLUDED_BODY_BYTES, "a round's excluded holes' limit"
    return MAX_SMALL_BODY_BYTES, "the limit of any request but an upload"


async def _refuse(send: Send, limit: int, where: str) -> None:
    body = json.dumps({"detail": _too_large(limit, where)}).encode()
    await send(
        {
            "type": "http.response.start",
            "status": 413,
            "headers": [
                (b"content-type", b"application/json"),
                (b"content-length", str(len(body)).encode()),
                (b"connection", b"close"),
            ],
        }
    )
    await send({"type": "http.response.body", "body": body})


class BodyLimit:
    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        limit, where = limit_of(str(scope.get("path", "")))
        headers = dict(scope.get("headers") or [])
        declared = headers.get(b"content-length")
        if declared is not None:
            try:
                too_big = int(declared) > limit
            except ValueError:
                too_big = True
            if too_big:
                await _refuse(send, limit, where)
                return
        seen = 0
        started = False

        async def limited_receive() -> Message:
            nonlocal seen
            msg = await receive()
            if msg["type"] == "http.request":
                seen += len(msg.get("body", b""))
                if seen > limit:
                    raise BodyTooLargeError(limit, where)
            return msg

        async def tracking_send(msg: Any) -> None:
            nonlocal started
            if msg["type"] == "http.response.start":
                started = True
            await send(msg)

        try:
            await self.app(scope, limited_receive, tracking_send)
        except BodyTooLargeError:
            if not started:
                await _refuse(send, limit, where)
