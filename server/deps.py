"""What every route needs: the application context, the database session, the user, the role.

Routes declare what they need with the ``Annotated`` aliases below (``DbDep``, ``Viewer``,
``Operator``, ``Admin``). A role alias on a state-changing method also checks the CSRF header.
"""

from __future__ import annotations

import re
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Annotated, Any, TypeVar

from fastapi import Depends, HTTPException, Path, Query, Request, WebSocket
from fastapi.exceptions import RequestValidationError
from pydantic import BaseModel, BeforeValidator, ConfigDict, ValidationError
from sqlalchemy.orm import Session

from controller.approval import derive_rig_key, sign
from controller.rig_model import RigModel
from server.auth import COOKIE, CSRF_HEADER, find_session, role_at_least
from server.db import Database, LoginSession, User
from server.kept import Kept
from server.settings import Settings
from server.strictjson import refuse_repeated_keys
from server.throttle import LoginThrottle

SAFE_METHODS = ("GET", "HEAD", "OPTIONS")
MAX_ID = 2**31 - 1
"""Row ids fit a 32-bit integer in every database; a larger one is refused (422), not sent on."""
_ID = re.compile(r"[1-9][0-9]{0,9}")


def _canonical_id(raw: object) -> object:
    """An id in a URL as the server writes one: digits without a sign, a space, a leading zero
    or an ``_`` (``int`` also reads ``2_0`` as 20 and ``+2``, `` 2``, ``02`` as 2)."""
    if isinstance(raw, str) and not _ID.fullmatch(raw):
        raise ValueError("an id is digits, 1 to 2147483647, written without sign, space or zeros")
    return raw


def canonical_id(text: str) -> int | None:
    """``text`` as a row id if it is written as the server writes one (:func:`_canonical_id`)."""
    return int(text) if _ID.fullmatch(text) and int(text) <= MAX_ID else None


_COUNT = re.compile(r"0|[1-9][0-9]{0,18}")


def _canonical_count(raw: object) -> object:
    """A count in a query (an event's sequence number, 0 for none), written as digits."""
    if isinstance(raw, str) and not _COUNT.fullmatch(raw):
        raise ValueError("a count is digits, written without sign, space or leading zeros")
    return raw


QueryCount = BeforeValidator(_canonical_count)
PathId = Annotated[int, Path(ge=1, le=MAX_ID), BeforeValidator(_canonical_id)]
QueryId = Annotated[int, Query(ge=1, le=MAX_ID), BeforeValidator(_canonical_id)]


async def raw_body(request: Request) -> bytes:
    """A body's bytes, read (not decoded) on the event loop; the route, a plain ``def`` on a
    worker thread, decodes it there: a big body's JSON decoding holds no other request."""
    return await request.body()


RawBody = Annotated[bytes, Depends(raw_body)]


def parsed(model: type[ApiInT], raw: bytes) -> ApiInT:
    """``raw`` as ``model``; its problems as the app's 422 (a :class:`RequestValidationError`),
    a key given twice among them (:mod:`server.strictjson`)."""
    refuse_repeated_keys(raw)
    try:
        return model.model_validate_json(raw)
    except ValidationError as exc:
        raise RequestValidationError(exc.errors(include_url=False)) from None


class ApiIn(BaseModel):
    """A request body: every field of its type as JSON gives it (no ``"1"`` or ``true`` for an
    id), and no field the route does not know."""

    model_config = ConfigDict(extra="forbid", strict=True)


PLAN_ANSWERS_KEPT = 16
"""How many plans' answers a server keeps made (:attr:`AppContext.kept_plans`; 2000 holes are
some 0.2 MB of JSON)."""

ROUNDS_KEPT = 16
"""How many rounds' holes a server keeps made (:attr:`AppContext.kept_holes`; 2000 holes are
some 0.75 MB of JSON and 2 MB of objects)."""


@dataclass
class AppContext:
    settings: Settings
    db: Database
    rig: RigModel
    hub: Any = None
    """:class:`server.link.RigHub` once started (``None`` in tests that need no rig)."""
    live: Any = None
    """:class:`server.live.LiveHub`."""
    viewers: dict[str, Any] = field(default_factory=dict)
    throttle: LoginThrottle = field(default_factory=LoginThrottle)
    command_key: bytes | None = None
    """The master key (``settings.command_key_file``): each rig's key, derived from it, signs
    the commands that can move that rig."""
    stops_not_followed: dict[int, int] = field(default_factory=dict)
    """Round id → how often its rig stopped (PAUSED, FAULT, ESTOP) while another request kept
    the round, so that the event worker's follow gave up (``server/ingest.py``). A start or a
    resume that waited on its rig meanwhile then leaves the status to the rig's phase, as it
    does when a status was written meanwhile (``rounds.status_changes``). Written by the one
    event worker only."""
    answered_at: dict[int, float] = field(default_factory=dict)
    """Round id → the monotonic time its rig last answered a command whose outcome the server
    records (a start, pause, resume, abort, reset). A state heard before that knows less than
    the record: its follow is dropped (``server/ingest.py``), the rig's next state followed."""

    kept_plans: Kept[tuple[int, str], bytes] = field(
        default_factory=lambda: Kept(PLAN_ANSWERS_KEPT)
    )
    """(plan id, file's SHA-256) → the plan's JSON answer (``server/api/plans.py``): a plan row
    never changes."""
    kept_holes: Kept[int, Any] = field(default_factory=lambda: Kept(ROUNDS_KEPT))
    """Round id → its holes as the console shows them (``server/api/rounds.py``
    ``shown_holes``), made again only when what they are made from has changed."""

    def approval(
        self, verb: str, rig_id: str, round_id: str, by: str, holes: str = ""
    ) -> str | None:
        """A fresh signed approval of one command, or ``None`` without a key."""
        if self.command_key is None:
            return None
        key = derive_rig_key(self.command_key, rig_id)
        return sign(key, verb, rig_id, round_id, by, time.time(), holes)


def context(request: Request) -> AppContext:
    ctx: AppContext = request.app.state.ctx
    return ctx


def db_session(request: Request) -> Iterator[Session]:
    with context(request).db.session() as s:
        yield s


CtxDep = Annotated[AppContext, Depends(context)]
# scope="function": the unit of work commits before the response is sent, so a client never
# sees a success whose commit has not happened (or then failed): its next request sees it.
DbDep = Annotated[Session, Depends(db_session, scope="function")]


@dataclass(frozen=True)
class Caller:
    user: User
    session: LoginSession

    @property
    def name(self) -> str:
        return self.user.username


def _authenticated(request: Request, db: Session, touch: bool = True) -> Caller:
    """A live session from the cookie, and on a state-changing request its CSRF header."""
    ctx = context(request)
    token = request.cookies.get(COOKIE)
    found = (
        find_session(db, ctx.settings.secret_key, token, ctx.settings.session_ttl_s, touch)
        if token
        else None
    )
    if found is None:
        raise HTTPException(401, "log in first")
    sess, user = found
    if request.method not in SAFE_METHODS and request.headers.get(CSRF_HEADER) != sess.csrf_token:
        raise HTTPException(403, f"missing or wrong {CSRF_HEADER} header")
    return Caller(user, sess)


def allowed(request: Request, db: Session, role: str, touch: bool = True) -> Caller:
    """The caller, if logged in with at least ``role`` (and a chosen password); else 401/403."""
    caller = _authenticated(request, db, touch)
    if caller.user.must_change_password:
        raise HTTPException(403, "change the one-time password first")
    if not role_at_least(caller.user.role, role):
        raise HTTPException(403, f"this needs the {role} role; you are {caller.user.role}")
    return caller


def _need(role: str):  # type: ignore[no-untyped-def]
    def dep(request: Request, db: DbDep) -> Caller:
        return allowed(request, db, role)

    return Depends(dep)


def any_user(request: Request, db: DbDep) -> Caller:
    """Logged in, whatever the role, even before the one-time password is changed."""
    return _authenticated(request, db)


Viewer = Annotated[Caller, _need("viewer")]
Operator = Annotated[Caller, _need("operator")]
Admin = Annotated[Caller, _need("admin")]
AnyUser = Annotated[Caller, Depends(any_user)]


def websocket_login(ws: WebSocket) -> tuple[User, int] | None:
    """The logged-in user of a WebSocket and its login session's id (cookie sent by the browser
    on the upgrade), checked against the Origin so another site's page cannot open it with the
    operator's cookie; as every viewer's route, none before the one-time password is changed.
    Blocking (the database): call it on a worker thread."""
    ctx: AppContext = ws.app.state.ctx
    origin = ws.headers.get("origin")
    host = ws.headers.get("host")
    if origin is not None and host is not None and origin.split("://", 1)[-1] != host:
        return None
    token = ws.cookies.get(COOKIE)
    if not token:
        return None
    with ctx.db.session() as db:
        found = find_session(db, ctx.settings.secret_key, token, ctx.settings.session_ttl_s)
        if found is None or found[1].must_change_password:
            return None
        return found[1], found[0].id


ApiInT = TypeVar("ApiInT", bound=ApiIn)
