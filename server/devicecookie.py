"""Device cookies (OWASP, "Slow Down Online Guessing Attacks with Device Cookies"): a browser
that has logged in as a user before says so at that user's next login, and is throttled on its
own failures, not on those of its address. So a guesser spraying names from a control room's
shared PC, or from behind the same NAT, cannot keep out an operator who has logged in there
before; a browser that never has is throttled by address, as before (:mod:`server.throttle`).

One cookie per user (``jumbo_device_<user>``: several operators share a control-room PC), its
value the user name, a random nonce and the time it was issued, signed together with a mark of
the user's password hash::

    value = base64url(user) "." nonce "." issued_s "." HMAC-SHA256(secret, "device|user|nonce|issued_s|mark")
    mark  = SHA-256(the user's password hash)[:16]

So a cookie holds only while the password it was earned with does: a password changed or
reset, or the user disabled, ends every device cookie of the user (one harvested by someone who
once knew the password gives nothing after the change). It is sent only to the login route,
holds ``DEVICE_TTL_S`` from its issue, and logs no one in: it only lets its holder's guesses for
that one user be counted apart, with the same back-off.
"""

from __future__ import annotations

import base64
import hashlib
import hmac
import secrets
import time

DEVICE_COOKIE = "jumbo_device"
DEVICE_PATH = "/api/auth/login"
DEVICE_TTL_S = 90 * 24 * 3600
MAX_VALUE = 512


def cookie_name(username: str) -> str:
    """The cookie of ``username``'s device (user names are ``[A-Za-z0-9_-]``: a cookie token)."""
    return f"{DEVICE_COOKIE}_{username.lower()}"


def password_mark(password_hash: str) -> str:
    """What of the password a cookie is bound to: it changes with every new hash."""
    return hashlib.sha256(password_hash.encode()).hexdigest()[:16]


def _mac(secret: str, user: str, nonce: str, issued_s: int, mark: str) -> str:
    text = f"device|{user}|{nonce}|{issued_s}|{mark}".encode()
    return hmac.new(secret.encode(), text, hashlib.sha256).hexdigest()


def issue(secret: str, username: str, mark: str, now_s: float | None = None) -> str:
    """A new device cookie's value for ``username``, bound to its password's ``mark``."""
    user = username.lower()
    nonce = secrets.token_urlsafe(16)
    issued_s = int(time.time() if now_s is None else now_s)
    name = base64.urlsafe_b64encode(user.encode()).decode().rstrip("=")
    return f"{name}.{nonce}.{issued_s}.{_mac(secret, user, nonce, issued_s, mark)}"


def _parts(value: str, username: str, now_s: float | None) -> tuple[str, str, int, str] | None:
    parts = value.split(".")
    if len(parts) != 4 or len(value) > MAX_VALUE:
        return None
    name, nonce, issued, mac = parts
    user = username.lower()
    try:
        named = base64.urlsafe_b64decode(name + "=" * (-len(name) % 4)).decode()
        issued_s = int(issued)
    except ValueError:
        return None
    if named != user or not issued.isascii() or not issued.isdigit():
        return None
    now = time.time() if now_s is None else now_s
    if not 0 <= now - issued_s <= DEVICE_TTL_S:
        return None
    return user, nonce, issued_s, mac


def well_formed(value: str, username: str, now_s: float | None = None) -> bool:
    """Whether ``value`` could be ``username``'s device cookie, before its signature is checked
    against the user's password (a database read: only then)."""
    return _parts(value, username, now_s) is not None


def device_of(
    secret: str, value: str, username: str, mark: str | None, now_s: float | None = None
) -> str | None:
    """The cookie's nonce if ``value`` is a device cookie this server issued for ``username``
    (any case) within ``DEVICE_TTL_S``, while its password's mark is still ``mark``; else
    ``None`` (absent, forged, another user's, old, a password since changed; ``mark`` None: no
    such user, or disabled)."""
    got = _parts(value, username, now_s)
    if got is None or mark is None:
        return None
    user, nonce, issued_s, mac = got
    if not hmac.compare_digest(mac, _mac(secret, user, nonce, issued_s, mark)):
        return None
    return nonce
