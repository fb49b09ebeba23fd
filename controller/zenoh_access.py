"""Who may say what on the rig link: Zenoh identities and access control.

Identities are Zenoh user/password credentials (``transport/auth/usrpwd``); the side that
accepts connections (a controller in peer mode, or the router) holds a dictionary of them, and a
session without a valid pair cannot open a link at all. Access control (``access_control``,
default deny) then says what each identity may send and receive:

============  =================================================================================
identity      may
============  =================================================================================
console       query ``jumbo/rig/<id>/cmd/*`` and get the replies; put ``jumbo/rig/<id>/supervisor``
              (the heartbeat); subscribe to ``state``, ``event`` and the ``alive`` token
rig-<id>      (with a router) answer that rig's ``cmd/*``; put that rig's ``state`` and ``event``;
              hold its ``alive`` token; hear its ``supervisor`` heartbeat
============  =================================================================================

Anything else, from these or any other identity, is dropped by the accepting side: another
identity with valid credentials can open a session and do nothing. The controller enforces the
console's half itself (:func:`peer_access`); a router enforces both (:func:`router_access`).
"""

from __future__ import annotations

import os
import secrets
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

CONSOLE_USER = "console"


def rig_user(rig_id: str) -> str:
    return f"rig-{rig_id}"


def _rule(rule_id: str, flow: str, messages: list[str], keys: list[str]) -> dict[str, Any]:
    return {
        "id": rule_id,
        "permission": "allow",
        "flows": [flow],
        "messages": messages,
        "key_exprs": keys,
    }


def _console_rules(rig: str, prefix: str) -> list[dict[str, Any]]:
    """The console's rules as seen from the accepting side (ingress: from the console)."""
    k = f"jumbo/rig/{rig}"
    return [
        _rule(
            f"{prefix}in",
            "ingress",
            ["query", "declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"],
            [f"{k}/**"],
        ),
        _rule(f"{prefix}heartbeat", "ingress", ["put"], [f"{k}/supervisor"]),
        _rule(
            f"{prefix}out",
            "egress",
            ["put", "reply", "liveliness_token", "declare_queryable", "declare_subscriber"],
            [f"{k}/state", f"{k}/event", f"{k}/alive", f"{k}/cmd/*", f"{k}/supervisor"],
        ),
    ]


def _rig_rules(rig: str, prefix: str) -> list[dict[str, Any]]:
    """A controller's rules as seen from the router (ingress: from that controller)."""
    k = f"jumbo/rig/{rig}"
    return [
        _rule(f"{prefix}telemetry", "ingress", ["put"], [f"{k}/state", f"{k}/event"]),
        _rule(
            f"{prefix}in",
            "ingress",
            ["reply", "declare_queryable", "liveliness_token", "declare_subscriber"],
            [f"{k}/cmd/*", f"{k}/alive", f"{k}/supervisor"],
        ),
        _rule(
            f"{prefix}out",
            "egress",
            ["query", "put", "declare_subscriber", "declare_liveliness_subscriber"],
            [f"{k}/cmd/*", f"{k}/supervisor", f"{k}/state", f"{k}/event", f"{k}/alive"],
        ),
    ]


def _access(
    rules: list[dict[str, Any]], subjects: dict[str, str], policies: dict[str, list[str]]
) -> dict[str, Any]:
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": [{"id": sid, "usernames": [user]} for sid, user in subjects.items()],
        "policies": [{"subjects": [sid], "rules": ids} for sid, ids in policies.items()],
    }


def peer_access(rig_id: str, console_user: str = CONSOLE_USER) -> dict[str, Any]:
    """A controller's own ``access_control`` (peer mode: the console connects to it)."""
    rules = _console_rules(rig_id, "console-")
    return _access(rules, {"console": console_user}, {"console": [r["id"] for r in rules]})


def router_access(rig_ids: Iterable[str], console_user: str = CONSOLE_USER) -> dict[str, Any]:
    """The router's ``access_control``: the console for every rig, each controller for its own."""
    rules: list[dict[str, Any]] = []
    subjects = {"console": console_user}
    policies: dict[str, list[str]] = {"console": []}
    for rig in rig_ids:
        console = _console_rules(rig, f"console-{rig}-")
        own = _rig_rules(rig, f"{rig_user(rig)}-")
        rules += console + own
        policies["console"] += [r["id"] for r in console]
        subjects[rig_user(rig)] = rig_user(rig)
        policies[rig_user(rig)] = [r["id"] for r in own]
    return _access(rules, subjects, policies)


@dataclass(frozen=True)
class Credentials:
    user: str
    password: str


def read_credentials(path: Path) -> Credentials:
    """One ``user:password`` line (the file ``jumbo up`` writes for each identity)."""
    from controller.errors import JumboError

    try:
        text = path.read_text("utf-8").strip()
    except OSError as exc:
        raise JumboError(f"{path}: cannot read the Zenoh credentials: {exc.strerror}") from exc
    user, sep, password = text.partition(":")
    if not sep or not user or not password:
        raise JumboError(f"{path}: expected one line 'user:password'")
    return Credentials(user, password)


def _write_private(path: Path, text: str) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        f.write(text)
    os.chmod(path, 0o600)


@dataclass(frozen=True)
class Install:
    """The per-install Zenoh identities ``jumbo up`` keeps in ``<data>/zenoh/`` (mode 0600):
    ``users.txt``, the router's dictionary, ``console-only.txt``, a controller's, and one
    ``<identity>.cred`` each."""

    folder: Path

    @property
    def dictionary(self) -> Path:
        return self.folder / "users.txt"

    @property
    def console_dictionary(self) -> Path:
        """The dictionary a controller the console connects to holds: the console's line only
        (no controller holds another rig's password)."""
        return self.folder / "console-only.txt"

    def credentials_file(self, user: str) -> Path:
        return self.folder / f"{user}.cred"

    def credentials(self, user: str) -> Credentials:
        return read_credentials(self.credentials_file(user))


def ensure_install(folder: Path, rig_ids: Iterable[str]) -> Install:
    """Make (or complete) the identities of the console and of every rig; a password once made
    is kept, so a restart or a new rig does not lock out a running process."""
    folder.mkdir(parents=True, exist_ok=True)
    os.chmod(folder, 0o700)
    inst = Install(folder)
    users = [CONSOLE_USER, *(rig_user(r) for r in rig_ids)]
    for user in users:
        cred = inst.credentials_file(user)
        if not cred.exists():
            _write_private(cred, f"{user}:{secrets.token_urlsafe(24)}\n")
    lines = [f"{c.user}:{c.password}\n" for c in map(inst.credentials, users)]
    _write_private(inst.dictionary, "".join(lines))
    _write_private(inst.console_dictionary, lines[0])
    return inst
