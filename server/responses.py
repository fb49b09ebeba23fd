"""The API's JSON responses, whatever text they carry.

An error names what it refused, and what it names can be anything a file held: a JSON plan's
``"\\ud800"`` is a lone surrogate, which no UTF-8 can encode, and Starlette's ``JSONResponse``
then raised ``UnicodeEncodeError`` instead of sending the 422 (a 500, its traceback in the
log, the connection reset). :class:`SafeJSONResponse` writes such a code point as the JSON
escape it came as (``\\ud800``: ``backslashreplace`` inside a JSON string is that escape), and
every other character as before. It is the app's default response class and every exception
handler's.
"""

from __future__ import annotations

import json
from typing import Any

from fastapi import Request
from fastapi.responses import JSONResponse, Response
from fastapi.utils import is_body_allowed_for_status_code
from starlette.exceptions import HTTPException as StarletteHTTPException


class SafeJSONResponse(JSONResponse):
    def render(self, content: Any) -> bytes:
        text = json.dumps(
            content, ensure_ascii=False, allow_nan=False, indent=None, separators=(",", ":")
        )
        return text.encode("utf-8", "backslashreplace")


async def http_error(request: Request, exc: Exception) -> Response:
    """FastAPI's own handler of an HTTP exception (``fastapi.exception_handlers``), with the
    safe response."""
    assert isinstance(exc, StarletteHTTPException)
    headers = getattr(exc, "headers", None)
    if not is_body_allowed_for_status_code(exc.status_code):
        return Response(status_code=exc.status_code, headers=headers)
    return SafeJSONResponse({"detail": exc.detail}, status_code=exc.status_code, headers=headers)
