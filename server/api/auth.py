"""Log in and out, who am I, change my password, add users (admin, who gives a one-time
password: the new user chooses their own at first login)."""

from __future__ import annotations

from typing import Literal

from fastapi import APIRouter, HTTPException, Request, Response
from pydantic import BaseModel, Field

from server import auth
from server.db import User
from server.deps import Admin, AnyUser, AppContext, CtxDep, DbDep
from server.lanes import in_lane
from server.throttle import login_keys

router = APIRouter(prefix="/api/auth", tags=["auth"])


class LoginIn(BaseModel):
    username: str = Field(min_length=1, max_length=64)
    password: str = Field(min_length=1, max_length=256)


class Me(BaseModel):
    username: str
    role: str
    csrf_token: str
    must_change_password: bool


class PasswordIn(BaseModel):
    old_password: str = Field(min_length=1, max_length=256)
    new_password: str = Field(min_length=10, max_length=256)


class UserIn(BaseModel):
    username: str = Field(min_length=1, max_length=64)
    password: str = Field(min_length=10, max_length=256)
    role: Literal["viewer", "operator", "admin"]


class UserOut(BaseModel):
    username: str
    role: str


def _set_cookie(response: Response, token: str, secure: bool, ttl_s: int) -> None:
    response.set_cookie(
        auth.COOKIE,
        token,
        httponly=True,
        samesite="strict",
        secure=secure,
        max_age=ttl_s,
        path="/",
    )


def _check_login(ctx: AppContext, username: str, password: str) -> tuple[Me, str] | None:
    """On a worker thread: the password check (argon2, bounded by ``auth.HASH_SLOTS``) and, if
    it holds, a new session. Returns its ``Me`` and cookie token."""
    with ctx.db.session() as db:
        user = auth.authenticate(db, username, password)
        if user is None:
            return None
        new = auth.open_session(db, ctx.settings.secret_key, user)
        return _me(user, new.csrf), new.token


def _me(user: User, csrf: str) -> Me:
    return Me(
        username=user.username,
        role=user.role,
        csrf_token=csrf,
        must_change_password=user.must_change_password,
    )


@router.post("/login", response_model=Me, responses={429: {"description": "too many failures"}})
async def login(body: LoginIn, request: Request, response: Response, ctx: CtxDep) -> Me:
    """Async, so a burst of logins waits here for the ``login`` lane (:mod:`server.lanes`), not
    in the thread pool every other request needs."""
    keys = login_keys(body.username, request.client.host if request.client else "?")
    wait = ctx.throttle.attempt(keys)  # counted now: parallel guesses cannot all get through
    if wait > 0:
        raise HTTPException(
            429,
            f"too many failed logins; try again in {wait:.0f} s",
            headers={"Retry-After": str(int(wait) + 1)},
        )
    got = await in_lane("login", _check_login, ctx, body.username, body.password)
    if got is None:
        raise HTTPException(401, "wrong user name or password")  # the attempt stays counted
    ctx.throttle.succeeded(keys)
    me, token = got
    _set_cookie(response, token, ctx.settings.secure_cookies, ctx.settings.session_ttl_s)
    return me


@router.post("/logout", status_code=204)
def logout(request: Request, response: Response, caller: AnyUser, db: DbDep, ctx: CtxDep) -> None:
    """Ends this session, and closes its live sockets."""
    auth.close_session(db, ctx.settings.secret_key, request.cookies.get(auth.COOKIE, ""))
    response.delete_cookie(auth.COOKIE, path="/")
    if ctx.live is not None:
        ctx.live.end_sessions({caller.session.id})


@router.get("/me", response_model=Me)
def me(caller: AnyUser) -> Me:
    return _me(caller.user, caller.session.csrf_token)


@router.post("/password", response_model=Me)
def change_password(
    body: PasswordIn, caller: AnyUser, response: Response, db: DbDep, ctx: CtxDep
) -> Me:
    """Every session of the user ends, this one too: a session opened with a one-time password
    (or by whoever else knew the old one) is never promoted. The caller gets a new session,
    opened on the strength of the new password, in the answer's cookie."""
    user = caller.user
    if not auth.verify_password(user.password_hash, body.old_password):
        raise HTTPException(403, "the old password is wrong")
    if body.new_password == body.old_password:
        raise HTTPException(422, "the new password must differ from the old one")
    try:
        user.password_hash = auth.hash_password(body.new_password)
    except auth.AuthError as exc:
        raise HTTPException(422, str(exc)) from None
    user.must_change_password = False
    db.add(user)
    ended = auth.close_all_sessions(db, user.id)
    if ctx.live is not None:
        ctx.live.end_sessions(set(ended))
    new = auth.open_session(db, ctx.settings.secret_key, user)
    _set_cookie(response, new.token, ctx.settings.secure_cookies, ctx.settings.session_ttl_s)
    return _me(user, new.csrf)


@router.post("/users", response_model=UserOut, status_code=201)
def add_user(body: UserIn, caller: Admin, db: DbDep) -> UserOut:
    try:
        # the admin knows this password: the user chooses their own at first login
        u = auth.add_user(db, body.username, body.password, body.role, must_change=True)
    except auth.AuthError as exc:
        raise HTTPException(409 if "exists" in str(exc) else 422, str(exc)) from None
    return UserOut(username=u.username, role=u.role)
