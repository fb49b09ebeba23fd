"""Log in and out, who am I, change my password; users, for an admin: list, add (with a
one-time password: the new user chooses their own at first login), change a role, disable or
enable, reset a password (a new one-time password, every session of the user ended)."""

from __future__ import annotations

from typing import Literal

from fastapi import APIRouter, HTTPException, Request, Response
from fastapi.concurrency import run_in_threadpool
from pydantic import BaseModel, Field, StrictBool
from sqlalchemy import select
from sqlalchemy.orm import Session

from server import auth, devicecookie
from server.db import LoginSession, User, lock_for_change
from server.deps import Admin, AnyUser, ApiIn, AppContext, Caller, CtxDep, DbDep
from server.lanes import in_lane
from server.rounds import audit
from server.strictjson import StrictJsonRoute
from server.throttle import login_keys

router = APIRouter(route_class=StrictJsonRoute, prefix="/api/auth", tags=["auth"])


class LoginIn(ApiIn):
    username: str = Field(min_length=1, max_length=64)
    password: str = Field(min_length=1, max_length=256)


class Me(BaseModel):
    username: str
    role: str
    csrf_token: str
    must_change_password: bool


class PasswordIn(ApiIn):
    old_password: str = Field(min_length=1, max_length=256)
    new_password: str = Field(min_length=10, max_length=256)


Role = Literal["viewer", "operator", "admin"]


class UserIn(ApiIn):
    username: str = Field(min_length=1, max_length=64)
    password: str | None = Field(default=None, min_length=10, max_length=256)
    """The one-time password the admin hands over; none: the server makes one (in the answer)."""
    role: Role


class UserChange(ApiIn):
    role: Role | None = None
    disabled: StrictBool | None = None
    """true or false, nothing that looks like one ("yes", 1)."""


class UserOut(BaseModel):
    username: str
    role: str
    disabled: bool = False
    must_change_password: bool = False
    created_at: str | None = None
    one_time_password: str | None = None
    """Only in the answer that made it (add without a password, reset): shown once."""


def _user_out(u: User, one_time: str | None = None) -> UserOut:
    return UserOut(
        username=u.username,
        role=u.role,
        disabled=u.disabled,
        must_change_password=u.must_change_password,
        created_at=u.created_at.isoformat() if u.created_at else None,
        one_time_password=one_time,
    )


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


def _check_login(ctx: AppContext, username: str, password: str) -> tuple[Me, str, str] | None:
    """On a worker thread: the password check (argon2, bounded by ``auth.HASH_SLOTS``) and, if
    it holds, a new session. Returns its ``Me``, its cookie token and the password's mark (the
    device cookie's binding)."""
    with ctx.db.session() as db:
        user = auth.authenticate(db, username, password)
        if user is None:
            return None
        new = auth.open_session(db, ctx.settings.secret_key, user)
        return _me(user, new.csrf), new.token, devicecookie.password_mark(user.password_hash)


def _password_mark(ctx: AppContext, username: str) -> str | None:
    """On a worker thread: the user's password mark (:mod:`server.devicecookie`), or ``None``
    for no such user or a disabled one. A read only, and only for a well-formed device cookie."""
    with ctx.db.session() as db:
        user = db.scalar(select(User).where(User.username == username))
        return (
            None
            if user is None or user.disabled
            else devicecookie.password_mark(user.password_hash)
        )


async def _device(ctx: AppContext, request: Request, username: str) -> str | None:
    """The nonce of the browser's device cookie for ``username``, if it holds."""
    value = request.cookies.get(devicecookie.cookie_name(username), "")
    if not devicecookie.well_formed(value, username):
        return None
    mark = await run_in_threadpool(_password_mark, ctx, username)
    return devicecookie.device_of(ctx.settings.secret_key, value, username, mark)


def _set_device_cookie(response: Response, ctx: AppContext, username: str, mark: str) -> None:
    response.set_cookie(
        devicecookie.cookie_name(username),
        devicecookie.issue(ctx.settings.secret_key, username, mark),
        httponly=True,
        samesite="strict",
        secure=ctx.settings.secure_cookies,
        max_age=devicecookie.DEVICE_TTL_S,
        path=devicecookie.DEVICE_PATH,
    )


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
    in the thread pool every other request needs. Throttled (:mod:`server.throttle`) by the
    browser's device cookie for this user if it shows one, else by user and address, and by address;
    a login that holds gives the browser a new device cookie for its user."""
    device = await _device(ctx, request, body.username)
    keys = login_keys(body.username, request.client.host if request.client else "?", device)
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
    me, token, mark = got
    _set_cookie(response, token, ctx.settings.secure_cookies, ctx.settings.session_ttl_s)
    _set_device_cookie(response, ctx, me.username, mark)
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
        new_hash = auth.hash_password(body.new_password)
    except auth.AuthError as exc:
        raise HTTPException(422, str(exc)) from None
    _still(db, caller)  # an admin's reset while we hashed ended this session: it wins
    user.password_hash = new_hash
    user.must_change_password = False
    db.add(user)
    ended = auth.close_all_sessions(db, user.id)
    if ctx.live is not None:
        ctx.live.end_sessions(set(ended))
    new = auth.open_session(db, ctx.settings.secret_key, user)
    _set_cookie(response, new.token, ctx.settings.secure_cookies, ctx.settings.session_ttl_s)
    # the old password's device cookies hold no more: this browser's, for the new one
    _set_device_cookie(response, ctx, user.username, devicecookie.password_mark(new_hash))
    return _me(user, new.csrf)


@router.get("/users", response_model=list[UserOut])
def list_users(caller: Admin, db: DbDep) -> list[UserOut]:
    return [_user_out(u) for u in db.scalars(select(User).order_by(User.username))]


@router.post("/users", response_model=UserOut, status_code=201)
def add_user(body: UserIn, caller: Admin, db: DbDep) -> UserOut:
    one_time = body.password or auth.one_time_password()
    try:
        # the admin knows this password: the user chooses their own at first login
        u = auth.add_user(db, body.username, one_time, body.role, must_change=True)
    except auth.AuthError as exc:
        raise HTTPException(409 if "exists" in str(exc) else 422, str(exc)) from None
    _still(db, caller, "admin")
    audit(db, caller.name, "user add", None, f"{u.username} ({u.role})")
    return _user_out(u, None if body.password else one_time)


def _still(db: Session, caller: Caller, role: str | None = None) -> None:
    """The caller's login checked again under the users' lock, as it is now: a session another
    request ended meanwhile (a reset, a disable, a role change: 401), or a role taken away
    meanwhile (403), does not finish the change it began."""
    lock_for_change(db, "users")
    sess = db.get(LoginSession, caller.session.id, populate_existing=True)
    user = db.get(User, caller.user.id, populate_existing=True)
    if sess is None or user is None or user.disabled:
        raise HTTPException(401, "your session ended meanwhile: log in again")
    if role is not None and not auth.role_at_least(user.role, role):
        raise HTTPException(403, f"this needs the {role} role; you are {user.role} now")


def _user(db: Session, username: str) -> User:
    """The user, read under the users' lock (as of now: a change another admin made while
    this request was on its way is seen, not overwritten)."""
    lock_for_change(db, "users")
    u = db.scalar(
        select(User).where(User.username == username).execution_options(populate_existing=True)
    )
    if u is None:
        raise HTTPException(404, f"no user {username[:64]!r}")
    return u


def _not_yourself(caller: Caller, u: User, what: str) -> None:
    """An admin does not lock themself out: another admin does it (or the password page)."""
    if u.id == caller.user.id:
        raise HTTPException(409, f"you cannot {what} yourself: another admin can")


def _end_sessions(db: Session, ctx: AppContext, u: User) -> None:
    ended = auth.close_all_sessions(db, u.id)
    if ctx.live is not None:
        ctx.live.end_sessions(set(ended))


@router.patch("/users/{username}", response_model=UserOut)
def change_user(username: str, body: UserChange, caller: Admin, db: DbDep, ctx: CtxDep) -> UserOut:
    """A new role or disabled/enabled. Refused (409, nothing changed) when it would leave no
    enabled admin. Disabling, or a role change, ends every session of the user: what they may
    do is decided again at their next login."""
    u = _user(db, username)
    _still(db, caller, "admin")
    role = body.role if body.role is not None else u.role
    disabled = body.disabled if body.disabled is not None else u.disabled
    if (role, disabled) == (u.role, u.disabled):
        return _user_out(u)
    if disabled and not u.disabled:
        _not_yourself(caller, u, "disable")
    was_admin = u.role == "admin" and not u.disabled
    if was_admin and (role != "admin" or disabled) and auth.enabled_admins(db) <= 1:
        raise HTTPException(
            409, f"{username!r} is the last enabled admin: make another admin first"
        )
    what = ", ".join(
        [f"role {u.role} to {role}"] * (role != u.role)
        + [("disabled" if disabled else "enabled")] * (disabled != u.disabled)
    )
    u.role, u.disabled = role, disabled
    db.add(u)
    _end_sessions(db, ctx, u)
    audit(db, caller.name, "user change", None, f"{u.username}: {what}")
    return _user_out(u)


@router.post("/users/{username}/reset-password", response_model=UserOut)
def reset_password(username: str, caller: Admin, db: DbDep, ctx: CtxDep) -> UserOut:
    """A new one-time password (in the answer, once), to be changed at the next login; every
    session of the user ends, so whoever knew the old password is out at once."""
    one_time = auth.one_time_password()
    password_hash = auth.hash_password(one_time)  # slow: before the users' lock
    u = _user(db, username)
    _still(db, caller, "admin")
    _not_yourself(caller, u, "reset the password of")
    u.password_hash = password_hash
    u.must_change_password = True
    db.add(u)
    _end_sessions(db, ctx, u)
    audit(db, caller.name, "password reset", None, u.username)
    return _user_out(u, one_time)
