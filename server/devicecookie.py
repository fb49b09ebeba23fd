"""Device cookies (OWASP, "Slow Down Online Guessing Attacks with Device Cookies"): a browser
that has logged in as a user before says so at that user's next login, and is throttled on its
own failures, not on those of its address. So a guesser spraying names from a control room's
shared PC, or from behind the same NAT, cannot keep out an operator who has logged in there
before; a browser that never has is throttled by address, as before (:mod:`server.throttle`).

The cookie is the user name, a random nonce and the time it was issued, signed::

    value = base64url(user) "." nonce "." issued_s "." HMAC-SHA256(secret, "device|user|nonce|issued_s")

It is sent only to the login route, names a user (lower case), and holds ``DEVICE_TTL_S`` from
its issue: a copy of it logs no one in, it only lets its holder's guesses for that one user be
counted apart, with the same back-off.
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


def _mac(secret: str, user: str, nonce: str, issued_s: int) -> str:
    text = f"device|{user}|{nonce}|{issued_s}".encode()
    return hmac.new(secret.encode(), text, hashlib.sha256).hexdigest()


def issue(secret: str, username: str, now_s: float | None = None) -> str:
    """A new device cookie's value for ``username``."""
    user = username.lower()
    nonce = secrets.token_urlsafe(16)
    issued_s = int(time.time() if now_s is None else now_s)
    name = base64.urlsafe_b64encode(user.encode()).decode().rstrip("=")
    return f"{name}.{nonce}.{issued_s}.{_mac(secret, user, nonce, issued_s)}"


def device_of(secret: str, value: str, username: str, now_s: float | None = None) -> str | None:
    """The cookie's nonce if ``value`` is a device cookie this server issued for ``username``
    (any case) within ``DEVICE_TTL_S``; else ``None`` (absent, forged, another user's, old)."""
    parts = value.split(".")
    if len(parts) != 4 or len(value) > 512:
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
    if not hmac.compare_digest(mac, _mac(secret, user, nonce, issued_s)):
        return None
    now = time.time() if now_s is None else now_s
    if not 0 <= now - issued_s <= DEVICE_TTL_S:
        return None
    return nonce
