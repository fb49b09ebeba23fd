"""Users, passwords and sessions.

- Passwords: argon2id (argon2-cffi's defaults: memory-hard, 64 MiB, 4 lanes), on
  ``HASH_SLOTS`` threads of their own at nice 10 (the lanes' threads inherit it), so a burst
  of logins costs a bounded 64 MiB × slots and the CPU goes to the e-stop, the event loop and
  the rig first.
- Sessions: a random 256-bit token in an HttpOnly, SameSite=Strict cookie; the database keeps
  only HMAC-SHA256(secret, token), so a copy of the database logs no one in. A session ends on
  logout, after ``session_ttl_s`` idle, or 24 h after login. A password change ends every
  session of the user (one opened with a one-time password included: it is never promoted).
- CSRF: every state-changing request carries the session's CSRF token in ``X-CSRF-Token``
  (a cross-site page can neither read it nor set the header without CORS, which we never allow).
- Roles: viewer < operator < admin. An admin changes roles, disables a user (no login, every
  session ended) and resets a password to a one-time one (changed at the next login); the last
  enabled admin can be neither demoted nor disabled.
"""

from __future__ import annotations

import contextlib
import hashlib
import hmac
import os
import re
import secrets
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from datetime import timedelta

from argon2 import PasswordHasher
from argon2.exceptions import InvalidHashError, VerificationError
from sqlalchemy import delete, func, select, update
from sqlalchemy.orm import Session

from server.db import LoginSession, User, lock_for_change, utcnow

ROLES = ("viewer", "operator", "admin")
USERNAME = re.compile(r"[A-Za-z0-9_-]{1,64}")
"""ASCII only: no look-alike of another name (a Cyrillic а in "аdmin", full-width letters)."""
COOKIE = "jumbo_session"
CSRF_HEADER = "X-CSRF-Token"
MAX_SESSION_AGE = timedelta(hours=24)
TOUCH_EVERY = timedelta(seconds=60)
"""A session's ``last_seen`` is written at most this often (one write lock a minute per user)."""
HASH_SLOTS = 2
HASH_NICE = 10
_hasher = PasswordHasher()


def _background_priority() -> None:
    """This thread (and the threads it starts) at nice ``HASH_NICE``: needs no privilege."""
    with contextlib.suppress(OSError, AttributeError):
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), HASH_NICE)


_hash_threads = ThreadPoolExecutor(
    HASH_SLOTS, thread_name_prefix="argon2", initializer=_background_priority
)
# Verifying against this when the user does not exist keeps the timing of a wrong name and a
# wrong password the same.
_DUMMY_HASH = _hasher.hash("not a password")


class AuthError(Exception):
    pass


def hash_password(password: str) -> str:
    if len(password) < 10:
        raise AuthError("a password has at least 10 characters")
    return _hash_threads.submit(_hasher.hash, password).result()


def verify_password(hash_: str, password: str) -> bool:
    try:
        return _hash_threads.submit(_hasher.verify, hash_, password).result()
    except (VerificationError, InvalidHashError):
        return False


def role_at_least(role: str, needed: str) -> bool:
    return ROLES.index(role) >= ROLES.index(needed)


def add_user(
    db: Session, username: str, password: str, role: str, must_change: bool = False
) -> User:
    if role not in ROLES:
        raise AuthError(f"role must be one of {', '.join(ROLES)}, not {role!r}")
    if not USERNAME.fullmatch(username):
        raise AuthError("a user name is 1-64 ASCII letters, digits, '-' or '_'")
    password_hash = hash_password(password)  # slow: before the lock, not under it
    lock_for_change(db, "users")  # two at once ("Bob" and "bob") cannot both find the name free
    # one name per person, whatever its case: "Admin" is not a second "admin" in an audit
    if db.scalar(select(User).where(func.lower(User.username) == username.lower())):
        raise AuthError(f"user {username!r} exists")
    user = User(
        username=username,
        password_hash=password_hash,
        role=role,
        must_change_password=must_change,
    )
    db.add(user)
    db.flush()
    return user


def ensure_first_admin(db: Session) -> str | None:
    """On a database without users: an ``admin`` with a one-time password, returned once (the
    caller prints it) and to be changed at first login. ``None`` when users exist."""
    if db.scalar(select(User).limit(1)) is not None:
        return None
    password = one_time_password()
    add_user(db, "admin", password, "admin", must_change=True)
    return password


def authenticate(db: Session, username: str, password: str) -> User | None:
    user = db.scalar(select(User).where(User.username == username))
    if user is None:
        verify_password(_DUMMY_HASH, password)
        return None
    ok = verify_password(user.password_hash, password)  # a disabled user costs the same time
    return user if ok and not user.disabled else None


def _token_hash(secret: str, token: str) -> str:
    return hmac.new(secret.encode(), token.encode(), hashlib.sha256).hexdigest()


@dataclass(frozen=True)
class NewSession:
    token: str
    csrf: str


def open_session(db: Session, secret: str, user: User) -> NewSession:
    token = secrets.token_urlsafe(32)
    csrf = secrets.token_urlsafe(24)
    db.add(LoginSession(token_hash=_token_hash(secret, token), csrf_token=csrf, user_id=user.id))
    return NewSession(token, csrf)


def find_session(
    db: Session, secret: str, token: str, ttl_s: int, touch: bool = True
) -> tuple[LoginSession, User] | None:
    """The live session for ``token``, or ``None``; an expired session is deleted.

    Its idle clock is restarted at most every :data:`TOUCH_EVERY` (so a session ends between
    ``ttl_s`` − 60 s and ``ttl_s`` after its last use), and that write is committed at once:
    SQLite's one write lock is then held for a statement, not for the whole request (a 4 MiB
    upload's parse, say), which made concurrent logins wait past the busy timeout (503). Call
    it first in a unit of work. ``touch=False`` only reads (the e-stop's check: no write lock
    to wait for before the rig is commanded)."""
    row = db.scalar(
        select(LoginSession).where(LoginSession.token_hash == _token_hash(secret, token))
    )
    if row is None:
        return None
    now = utcnow()
    if now - row.last_seen > timedelta(seconds=ttl_s) or now - row.created_at > MAX_SESSION_AGE:
        if touch:
            db.execute(delete(LoginSession).where(LoginSession.id == row.id))
        return None
    user = db.get(User, row.user_id)
    if user is None or user.disabled:
        return None
    if touch and now - row.last_seen >= TOUCH_EVERY:
        # a statement, not the row's flush: a session another request ended meanwhile (a
        # logout, a disable, a role change) is gone here (0 rows), not an error at commit
        done = db.execute(
            update(LoginSession)
            .where(LoginSession.id == row.id)
            .values(last_seen=now)
            .execution_options(synchronize_session=False)
        )
        if done.rowcount == 0:  # type: ignore[attr-defined]
            return None
        assert not (db.new or db.dirty or db.deleted), (
            "find_session comes first in its unit of work"
        )
        db.commit()
    return row, user


def close_session(db: Session, secret: str, token: str) -> None:
    db.execute(delete(LoginSession).where(LoginSession.token_hash == _token_hash(secret, token)))


def close_all_sessions(db: Session, user_id: int) -> list[int]:
    """End every session of the user; returns their ids (their sockets are closed too)."""
    ids = list(db.scalars(select(LoginSession.id).where(LoginSession.user_id == user_id)))
    db.execute(delete(LoginSession).where(LoginSession.user_id == user_id))
    return ids


def one_time_password() -> str:
    """What an admin hands over: 16 URL-safe characters, to be changed at first login."""
    return secrets.token_urlsafe(12)


def enabled_admins(db: Session) -> int:
    """Counted under :func:`~server.db.lock_for_change`, so two admins demoting themselves (or each
    other) at once cannot both see the other and leave none. Call it before the users it
    judges are read."""
    lock_for_change(db, "users")
    rows = db.scalars(
        select(User.id).where(User.role == "admin", User.disabled.is_(False)).with_for_update()
    )
    return len(list(rows))
