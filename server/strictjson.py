"""A JSON request body with a key given twice is refused (422), never read as its last.

``{"round_id": 7, "round_id": 8}`` or two ``"holes"`` lists: Python's ``json`` (and pydantic's
parser) keep the last of the two, so what the operator's tool meant and what the server did may
differ, and a proxy that keeps the first would see another request than the server. Plan files
are read the same way (:func:`controller.plans.jsonfmt.one_of_each`).

:class:`StrictJsonRoute` is every router's route class. For a route with a body, it decodes a
JSON body (at most :data:`~server.limits.MAX_SMALL_BODY_BYTES` there, on the event loop: about
a millisecond) with the repeated keys refused, and FastAPI takes that decoding (Starlette's
``Request.json`` keeps it): the body is decoded once, as before. A route that takes its body raw
and decodes it on a worker thread (a round's excluded holes, up to 1 MiB) checks it in
:func:`server.deps.parsed` the same way. A route without a body (an e-stop) never waits for one.
"""

from __future__ import annotations

import contextlib
import json
from collections.abc import Callable, Coroutine
from typing import Any

from fastapi.exceptions import RequestValidationError
from fastapi.routing import APIRoute
from starlette.requests import Request
from starlette.responses import Response

from controller.plans.jsonfmt import RepeatedKeyError, one_of_each
from server.limits import MAX_SMALL_BODY_BYTES


def decoded_once_each(raw: bytes) -> Any:
    """``raw`` decoded with every object's keys given once; :class:`RequestValidationError` (422)
    if one is given twice (naming it) or it is nested too deeply for Python's decoder. Anything
    else wrong with ``raw`` raises as ``json.loads`` does (a ``ValueError``)."""
    try:
        return json.loads(raw, object_pairs_hook=one_of_each)
    except RepeatedKeyError as exc:
        raise _refused(f"the key {json.dumps(exc.args[0])} is given twice in one object") from None
    except RecursionError:  # (not a ValueError: it was a 500, and a text one)
        raise _refused("JSON nested too deeply") from None


def _refused(why: str) -> RequestValidationError:
    return RequestValidationError([{"loc": ("body",), "msg": why, "type": "json_invalid"}])


def refuse_repeated_keys(raw: bytes) -> None:
    """:func:`decoded_once_each` for its refusal only: anything else wrong with ``raw`` is left
    for the route's own decoding to say."""
    with contextlib.suppress(ValueError):
        decoded_once_each(raw)


def _read_as_json(request: Request) -> bool:
    """Whether FastAPI reads this body as JSON: a JSON content type, or none."""
    kind = request.headers.get("content-type", "").split(";")[0].strip().lower()
    return kind in ("", "application/json") or (
        kind.startswith("application/") and kind.endswith("+json")
    )


class StrictJsonRoute(APIRoute):
    def get_route_handler(self) -> Callable[[Request], Coroutine[Any, Any, Response]]:
        handler = super().get_route_handler()
        if self.body_field is None:  # no body: nothing to wait for
            return handler

        async def strict(request: Request) -> Response:
            if _read_as_json(request):
                raw = await request.body()  # kept by the request: FastAPI reads it from there
                if 0 < len(raw) <= MAX_SMALL_BODY_BYTES:
                    with contextlib.suppress(ValueError):  # not JSON: FastAPI says so, as before
                        request._json = decoded_once_each(raw)  # FastAPI's request.json()
            return await handler(request)

        return strict
