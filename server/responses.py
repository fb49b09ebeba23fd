"""The API's JSON responses, whatever text they carry.

An error names what it refused, and what it names can be anything a file held: a JSON plan's
``"\\ud800"`` is a lone surrogate, which no UTF-8 can encode, and Starlette's ``JSONResponse``
then raised ``UnicodeEncodeError`` instead of sending the 422 (a 500, its traceback in the
log, the connection reset). :class:`SafeJSONResponse` writes such a code point as the JSON
escape it came as (``\\ud800``: ``backslashreplace`` inside a JSON string is that escape), and
every other character as before. It is the app's default response class and every exception
handler's.

:func:`json_in_steps` is for the big answers a viewer may read (a plan of 2000 holes, its round:
some 0.2 and 0.75 MB). FastAPI serializes a route's answer on the event loop, in single calls
into C and Rust that hold it 20-30 ms for such a round, and four viewers reading it without
pause held the e-stop 0.6-0.8 s at p99 (an attack review). Made on the route's worker thread, the
big list an item at a time, the text comes in short steps between which the event loop gets the
GIL, and the answer goes out as the bytes it is.
"""

from __future__ import annotations

import json
from typing import Any

from fastapi import Request
from fastapi.responses import JSONResponse, Response
from fastapi.utils import is_body_allowed_for_status_code
from pydantic import BaseModel
from starlette.exceptions import HTTPException as StarletteHTTPException


class SafeJSONResponse(JSONResponse):
    def render(self, content: Any) -> bytes:
        text = json.dumps(
            content, ensure_ascii=False, allow_nan=False, indent=None, separators=(",", ":")
        )
        return text.encode("utf-8", "backslashreplace")


def _text(value: Any) -> str:
    return json.dumps(value, ensure_ascii=False, allow_nan=False, separators=(",", ":"))


def _in_steps(value: Any, path: tuple[str, ...]) -> str:
    """``value`` as JSON text, the list at ``path`` (keys of models or dicts) an item at a time
    (each model as FastAPI would: ``model_dump(mode="json")``)."""
    if not path:  # the big list
        return "[" + ",".join(_text(_plain(item)) for item in value) + "]"
    key = path[0]
    if isinstance(value, BaseModel):
        head, inner = value.model_dump(mode="json", exclude={key}), getattr(value, key)
    else:
        head, inner = {k: v for k, v in value.items() if k != key}, value[key]
    if inner is None or (not path[1:] and not isinstance(inner, list)):
        return _text(_plain(value))
    body = _text(head)[:-1]
    return body + ("," if head else "") + _text(key) + ":" + _in_steps(inner, path[1:]) + "}"


def _plain(value: Any) -> Any:
    return value.model_dump(mode="json") if isinstance(value, BaseModel) else value


def json_in_steps(value: BaseModel, *path: str) -> Response:
    """``value``'s JSON answer, made here (the route's worker thread) with the list at ``path``
    an item at a time (module docstring); the same text as the app's default answer, its keys
    in another order (the list's last)."""
    text = _in_steps(value, path)
    return Response(text.encode("utf-8", "backslashreplace"), media_type="application/json")


def json_list(items: list[Any]) -> str:
    """A big list's JSON text, an item at a time (module docstring), each model as FastAPI
    would write it."""
    return _in_steps(items, ())


def json_with(value: BaseModel, key: str, text: str) -> Response:
    """``value``'s JSON answer with ``text`` (:func:`json_list`'s, made earlier and kept) as its
    ``key``: the same text as ``json_in_steps(value, key)`` makes."""
    body = json_text_with(value, key, text)
    return Response(body.encode("utf-8", "backslashreplace"), media_type="application/json")


def json_text_with(value: BaseModel, key: str, text: str) -> str:
    """:func:`json_with`'s text."""
    head = _text(value.model_dump(mode="json", exclude={key}))[:-1]
    return head + ("," if head != "{" else "") + _text(key) + ":" + text + "}"


def json_message(parts: dict[str, str]) -> str:
    """A JSON object of ``parts``, each its key's JSON text made earlier (on a worker thread),
    as a WebSocket's text frame carries it (:func:`json_frame`)."""
    return _sendable("{" + ",".join(_text(k) + ":" + v for k, v in parts.items()) + "}")


def json_frame(value: Any) -> str:
    """``value`` as a WebSocket's text frame carries it: UTF-8, so a lone surrogate (a rig's
    event may carry one, as any text a file held) is written as the JSON escape it came as,
    not an error that closes every round page's socket."""
    return _sendable(_text(value))


def _sendable(text: str) -> str:
    return text.encode("utf-8", "backslashreplace").decode("utf-8")


async def http_error(request: Request, exc: Exception) -> Response:
    """FastAPI's own handler of an HTTP exception (``fastapi.exception_handlers``), with the
    safe response."""
    assert isinstance(exc, StarletteHTTPException)
    headers = getattr(exc, "headers", None)
    if not is_body_allowed_for_status_code(exc.status_code):
        return Response(status_code=exc.status_code, headers=headers)
    return SafeJSONResponse({"detail": exc.detail}, status_code=exc.status_code, headers=headers)
