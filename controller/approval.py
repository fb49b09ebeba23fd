"""Server-signed approvals for the commands that can move the machine: start, resume, reset.

The server holds the master key (``command.key``, made by ``jumbo up`` or ``jumbo secrets``,
mode 0600); each rig's controller holds only its own key, derived from it::

    key_rig = HMAC-SHA256(master, "jumbo rig command key" 0x00 rig_id)

so a rig host that leaks its key can sign for that rig alone, never for another. With each of
those commands the server sends a token

    token = base64url(claims) "." hex(HMAC-SHA256(key_rig, base64url(claims)))
    claims = {verb, rig, round, holes, by, exp, nonce}       (JSON, sorted keys)

where ``holes`` is :func:`holes_digest` of the holes and order a start sends (``""`` for resume
and reset), ``by`` the operator who approved, ``exp`` the wall-clock second it expires and
``nonce`` 128 random bits. The controller, whoever sent the command, refuses it unless the
token's MAC is right, it names this verb, rig, round and these holes, it has not expired (clocks
within ``MAX_VALIDITY_S``) and its nonce was never seen before (a replay; the controller
journals every nonce it accepts, so a restart does not forget). Pure but for the nonce memory;
time comes in as an argument.
"""

from __future__ import annotations

import base64
import hashlib
import hmac
import json
import os
import secrets
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

MAX_VALIDITY_S = 60.0
"""Longest life of a token; also the clock skew between server and controller it tolerates."""
KEY_BYTES = 32


def holes_digest(holes: Sequence[Any], order: Sequence[str] | None = None) -> str:
    """SHA-256 over the holes (id, collar, toe, as floats; the scanned rock's place on the axis
    and its slope where given: they set how fast the feed nears and touches the face; the
    tolerance and the registration's σ where given: the rig's verdict on each collar is judged
    by them; the scanned facet's way down where given: the rig's collar estimate counts it) in
    drilling order. A hole without the optional values digests as it always did."""

    def opt(d: dict[str, Any], *keys: str) -> list[float | None]:
        return [None if d.get(k) is None else float(d[k]) for k in keys]

    def row(h: Any) -> list[Any]:
        d: dict[str, Any] = h if isinstance(h, dict) else h.model_dump()
        out = [d["id"], [float(v) for v in d["collar"]], [float(v) for v in d["toe"]]]
        scanned = opt(d, "rock_along_m", "slope_deg")
        held = opt(d, "tolerance_m", "registration_sigma_m")
        if d.get("downslope") is not None:
            return [*out, scanned, held, [float(v) for v in d["downslope"]]]
        if held != [None, None]:
            return [*out, scanned, held]
        return out if scanned == [None, None] else [*out, scanned]

    rows = [row(h) for h in holes]
    doc = json.dumps({"holes": rows, "order": list(order or [])}, separators=(",", ":"))
    return hashlib.sha256(doc.encode()).hexdigest()


def poses_digest(poses: Sequence[Sequence[float]], face: Sequence[Any]) -> str:
    """SHA-256 over a calibration's poses (as floats, in order) and the holes whose rock its
    moves keep clear of (:func:`holes_digest`): the ``holes`` claim of a ``calibrate``."""
    rows = [[float(v) for v in q] for q in poses]
    doc = json.dumps({"poses": rows, "face": holes_digest(face)}, separators=(",", ":"))
    return hashlib.sha256(doc.encode()).hexdigest()


def _mac(key: bytes, body: bytes) -> str:
    return hmac.new(key, body, hashlib.sha256).hexdigest()


def sign(
    key: bytes,
    verb: str,
    rig_id: str,
    round_id: str,
    by: str,
    now_unix_s: float,
    holes: str = "",
    validity_s: float = 30.0,
) -> str:
    claims = {
        "verb": verb,
        "rig": rig_id,
        "round": round_id,
        "holes": holes,
        "by": by,
        "exp": round(now_unix_s + min(validity_s, MAX_VALIDITY_S), 3),
        "nonce": secrets.token_hex(16),
    }
    body = base64.urlsafe_b64encode(json.dumps(claims, sort_keys=True).encode())
    return f"{body.decode()}.{_mac(key, body)}"


@dataclass
class Verifier:
    """The controller's side: the key, and the nonces seen (kept until their token expires)."""

    key: bytes
    seen: dict[str, float] = field(default_factory=dict)
    on_use: Callable[[str, float], None] | None = None
    """Called with (nonce, exp) before a token is accepted: the controller journals it, so a
    restart remembers (``seen`` comes back from the journal) and a replay stays refused."""

    def check(
        self,
        token: str | None,
        verb: str,
        rig_id: str,
        round_id: str,
        now_unix_s: float,
        holes: str = "",
    ) -> tuple[str, str]:
        """``("", approver)`` when the token approves this command, else ``(why, "")``; an
        accepted token is used up (journaled, then refused as a replay)."""
        why, nonce, exp, by = self._claims(token, verb, rig_id, round_id, now_unix_s, holes)
        if why:
            return why, ""
        for n, e in list(self.seen.items()):
            if e < now_unix_s:
                del self.seen[n]
        if nonce in self.seen:
            return f"{verb} refused: the approval was used before (a replay)", ""
        if self.on_use is not None:
            try:
                self.on_use(nonce, exp)
            except OSError as exc:
                return f"{verb} refused: the approval could not be journaled ({exc})", ""
        self.seen[nonce] = exp
        return "", by

    def signed(
        self,
        token: str | None,
        verb: str,
        rig_id: str,
        round_id: str,
        now_unix_s: float,
        holes: str = "",
    ) -> bool:
        """The token is the server's, for this command, unexpired, and not used before; nothing
        is used up (:meth:`check` does that when the command acts)."""
        why, nonce, _, _ = self._claims(token, verb, rig_id, round_id, now_unix_s, holes)
        return not why and nonce not in self.seen

    def _claims(
        self,
        token: str | None,
        verb: str,
        rig_id: str,
        round_id: str,
        now_unix_s: float,
        holes: str,
    ) -> tuple[str, str, float, str]:
        """``(why refused or "", nonce, exp, approver)`` from the token's signature and claims."""

        def no(why: str) -> tuple[str, str, float, str]:
            return why, "", 0.0, ""

        if not token:
            return no(f"{verb} refused: no signed approval from the server")
        if not token.isascii():  # a token is base64 and hex; compare_digest takes no other str
            return no(f"{verb} refused: the approval does not parse")
        body, _, mac = token.partition(".")
        if not hmac.compare_digest(_mac(self.key, body.encode()), mac):
            return no(f"{verb} refused: the approval's signature is wrong (forged or another key)")
        try:
            claims = json.loads(base64.urlsafe_b64decode(body.encode()))
            want = {"verb": verb, "rig": rig_id, "round": round_id, "holes": holes}
            wrong = [k for k, v in want.items() if claims[k] != v]
            exp, nonce, by = float(claims["exp"]), str(claims["nonce"]), str(claims["by"])
        except (ValueError, KeyError, TypeError):
            return no(f"{verb} refused: the approval does not parse")
        if wrong:
            return no(f"{verb} refused: the approval is for another {', '.join(wrong)}")
        if not now_unix_s <= exp <= now_unix_s + MAX_VALIDITY_S:
            return no(f"{verb} refused: the approval expired or is not yet valid")
        return "", nonce, exp, by


def load_key(path: str | Path) -> bytes:
    """The key file: hex text. Refused if others may read it."""
    p = Path(path)
    if p.stat().st_mode & 0o077:
        raise ValueError(f"{p}: the command key must be readable by its owner only (chmod 600)")
    key = bytes.fromhex(p.read_text(encoding="ascii").strip())
    if len(key) < KEY_BYTES:
        raise ValueError(
            f"{p}: the command key has {len(key)} bytes; at least {KEY_BYTES} expected"
        )
    return key


def derive_rig_key(master: bytes, rig_id: str) -> bytes:
    """One rig's command key from the master key (the equation above)."""
    return hmac.new(master, b"jumbo rig command key\0" + rig_id.encode(), hashlib.sha256).digest()


def write_rig_key(master: bytes, rig_id: str, path: Path) -> Path:
    """Write one rig's key file (hex, mode 0600), replacing one that differs; the path."""
    text = derive_rig_key(master, rig_id).hex() + "\n"
    if path.exists() and path.read_text(encoding="ascii") == text:
        return path
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.unlink(missing_ok=True)
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w", encoding="ascii") as f:
        f.write(text)
    os.replace(tmp, path)
    return path


def ensure_key(path: Path) -> bytes:
    """The key at ``path``, made (random, mode 0600) if there is none."""
    if not path.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)  # never readable by others
        with os.fdopen(fd, "w", encoding="ascii") as f:
            f.write(secrets.token_hex(KEY_BYTES) + "\n")
    return load_key(path)
