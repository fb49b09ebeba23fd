"""Log in and out, who am I, change my password, add users (admin)."""

from __future__ import annotations

from typing import Literal

from fastapi import APIRouter, HTTPException, Request, Response
from pydantic import BaseModel, Field

from server import auth
from server.deps import Admin, AnyUser, CtxDep, DbDep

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


@router.post("/login", response_model=Me, responses={429: {"description": "too many failures"}})
def login(body: LoginIn, request: Request, response: Response, db: DbDep, ctx: CtxDep) -> Me:
    keys = [
        f"user:{body.username.lower()}",
        f"addr:{request.client.host if request.client else '?'}",
    ]
    wait = ctx.throttle.retry_after_s(keys)
    if wait > 0:
        raise HTTPException(
            429,
            f"too many failed logins; try again in {wait:.0f} s",
            headers={"Retry-After": str(int(wait) + 1)},
        )
    user = auth.authenticate(db, body.username, body.password)
    if user is None:
        ctx.throttle.failed(keys)
        raise HTTPException(401, "wrong user name or password")
    ctx.throttle.succeeded(keys[:1])
    new = auth.open_session(db, ctx.settings.secret_key, user)
    _set_cookie(response, new.token, ctx.settings.secure_cookies, ctx.settings.session_ttl_s)
    return Me(
        username=user.username,
        role=user.role,
        csrf_token=new.csrf,
        must_change_password=user.must_change_password,
    )


@router.post("/logout", status_code=204)
def logout(request: Request, response: Response, caller: AnyUser, db: DbDep, ctx: CtxDep) -> None:
    auth.close_session(db, ctx.settings.secret_key, request.cookies.get(auth.COOKIE, ""))
    response.delete_cookie(auth.COOKIE, path="/")


@router.get("/me", response_model=Me)
def me(caller: AnyUser) -> Me:
    return Me(
        username=caller.user.username,
        role=caller.user.role,
        csrf_token=caller.session.csrf_token,
        must_change_password=caller.user.must_change_password,
    )


@router.post("/password", status_code=204)
def change_password(body: PasswordIn, caller: AnyUser, db: DbDep) -> None:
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


@router.post("/users", response_model=UserOut, status_code=201)
def add_user(body: UserIn, caller: Admin, db: DbDep) -> UserOut:
    try:
        u = auth.add_user(db, body.username, body.password, body.role)
    except auth.AuthError as exc:
        raise HTTPException(409 if "exists" in str(exc) else 422, str(exc)) from None
    return UserOut(username=u.username, role=u.role)
