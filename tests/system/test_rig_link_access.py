"""The rig link as an attacker on loopback sees it (controller/zenoh_access.py, msgauth.py).

Real controller processes over real Zenoh, with the identities ``jumbo up`` makes: one
controller that the console connects to (peer), then a fleet behind ``jumbo router``. A session
with no credentials, or with another identity that has valid ones (an observer, another rig),
can neither command the rig nor put the rig's state or events where the console hears them, nor
answer the console's commands in the rig's place. And with the command key the server believes
only what the controller signed."""

from __future__ import annotations

import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import pytest
import zenoh

from controller import wire
from controller.approval import derive_rig_key, ensure_key, load_key, write_rig_key
from controller.link import ZenohConfig
from controller.localhost import free_port, wait_port
from controller.msgauth import tag
from controller.zenoh_access import Install, ensure_install, rig_user
from server.link import RigHub
from server.zenoh_tls import Certs, make_certs

ROOT = Path(__file__).resolve().parents[2]
OBSERVER = ("observer", "a-valid-password-of-another-identity")
FINISHED = wire.RoundFinished(round="R1", drilled=("1",), skipped=()).model_dump()
"""A well-formed event: what a forger would send (a malformed one is refused for its shape)."""


def _identities(tmp_path: Path, rigs: list[str]) -> Install:
    inst = ensure_install(tmp_path / "zenoh", rigs)
    with inst.dictionary.open("a") as f:  # an identity that may log in, and nothing more
        f.write(f"{OBSERVER[0]}:{OBSERVER[1]}\n")
    assert inst.dictionary.stat().st_mode & 0o777 == 0o600
    return inst


def _jumbo(args: list[str], log: Path) -> subprocess.Popen[bytes]:
    with log.open("ab") as f:
        return subprocess.Popen(
            [sys.executable, "-m", "jumbo", *args], cwd=ROOT, stdout=f, stderr=f
        )


def _rig_key_file(tmp_path: Path, rig: str) -> Path:
    """The rig's own key, derived from the master the console's hub holds (``command.key``)."""
    master = ensure_key(tmp_path / "command.key")
    return write_rig_key(master, rig, tmp_path / f"rig-{rig}.key")


def _controller(tmp_path: Path, rig: str, zenoh_args: list[str]) -> subprocess.Popen[bytes]:
    return _jumbo(
        ["controller", "--rig-id", rig, "--can-interface", "virtual", "--can-channel", f"acl-{rig}"]
        + ["--journal", str(tmp_path / f"journal-{rig}")]
        + ["--command-key", str(_rig_key_file(tmp_path, rig)), *zenoh_args],
        tmp_path / f"controller-{rig}.log",
    )


def _stop(*procs: subprocess.Popen[bytes]) -> None:
    for p in procs:
        p.terminate()
    for p in procs:
        try:
            p.wait(15)
        except subprocess.TimeoutExpired:
            p.kill()


@dataclass
class Ears:
    """What the console hears on one rig's keys."""

    state: list[bytes] = field(default_factory=list)
    event: list[bytes] = field(default_factory=list)


def _listen(console: zenoh.Session, rig: str) -> tuple[Ears, list[object]]:
    ears = Ears()
    subs = [
        console.declare_subscriber(
            f"jumbo/rig/{rig}/{leaf}",
            lambda s, leaf=leaf: getattr(ears, leaf).append(s.payload.to_bytes()),
        )
        for leaf in ("state", "event")
    ]
    return ears, subs


def _replies(s: zenoh.Session, key: str, body: bytes = b"{}") -> list[bytes]:
    return [r.ok.payload.to_bytes() for r in s.get(key, payload=body, timeout=1.0) if r.ok]


GHOST = "r9"
"""A rig the console watches but that nobody runs: an ``alive`` token for it is forged."""


def _attack(
    endpoint: str,
    mode: str,
    who: tuple[str | None, str | None],
    rig: str,
    console: zenoh.Session,
    hub: RigHub,
    ca: str | None = None,
) -> list[str]:
    """Everything one identity tries against ``rig``; returns what it achieved. The authority's
    certificate is no secret: an attacker has it."""
    try:
        s = zenoh.open(
            ZenohConfig(
                mode=mode, connect=(endpoint,), user=who[0], password=who[1], tls_ca=ca
            ).to_zenoh()
        )
    except zenoh.ZError:
        return []  # refused at the door
    done: list[str] = []
    impostor = s.declare_queryable(
        f"jumbo/rig/{rig}/cmd/*", lambda q: q.reply(q.key_expr, b'{"ok": true, "forged": 1}')
    )
    ghost = s.liveliness().declare_token(f"jumbo/rig/{GHOST}/alive")
    try:
        time.sleep(0.5)
        # while its queryable is declared: does it answer the console in the rig's place?
        if [a for a in _replies(console, f"jumbo/rig/{rig}/cmd/describe") if b"forged" in a]:
            done.append("answered the console in the rig's place")
        if hub.online(GHOST):
            done.append(f"an alive token for {GHOST}")
        if [
            r
            for r in _replies(s, f"jumbo/rig/{rig}/cmd/describe")
            if b"forged" not in r  # its own queryable answers it locally: not the rig
        ]:
            done.append("describe answered by the rig")
        hole = wire.HoleIn(id="1", collar=(11.0, 0.0, 2.0), toe=(15.0, 0.0, 2.0))
        start = wire.StartCmd(round_id="R9", holes=(hole,))
        if [
            r
            for r in _replies(s, f"jumbo/rig/{rig}/cmd/start", wire.dump(start))
            if b"forged" not in r
        ]:
            done.append("start reached the rig")
        forged = wire.Event(
            rig_id=rig, boot="x", seq=1, kind="round_finished", t_s=0.0, data=FINISHED
        )
        s.put(f"jumbo/rig/{rig}/event", b"FORGED" + wire.dump(forged))
        s.put(f"jumbo/rig/{rig}/state", b"FORGED")
        s.put(f"jumbo/rig/{rig}/supervisor", b"FORGED")
        time.sleep(0.5)
    finally:
        ghost.undeclare()
        impostor.undeclare()
        s.close()
    return done


def _wait_online(hub: RigHub, rig: str, proc: subprocess.Popen[bytes], log: Path) -> None:
    end = time.monotonic() + 60
    while not hub.online(rig):
        assert proc.poll() is None, log.read_text()[-2000:]
        assert time.monotonic() < end, f"rig {rig} never came online: {log.read_text()[-2000:]}"
        time.sleep(0.1)


def _check_console(
    console: zenoh.Session,
    hub: RigHub,
    rig: str,
    ears: Ears,
    attackers: list,
    endpoint: str,
    mode: str,
    ca: str | None = None,
) -> None:
    # the console itself is served, and the rig's own messages reach it
    assert hub.command(rig, "describe").ok
    end = time.monotonic() + 5
    while not ears.state:
        assert time.monotonic() < end, "the console never heard the rig's state"
        time.sleep(0.05)
    for who in attackers:
        assert _attack(endpoint, mode, who, rig, console, hub, ca) == [], who
        assert not [m for m in ears.state + ears.event if m.startswith(b"FORGED")], who
        assert hub.command(rig, "describe").ok, who  # the rig still answers, signed
    assert hub.refused == {}, "only the controller's signed messages reached the console"
    assert not hub.online(GHOST)


@pytest.fixture
def key(tmp_path: Path) -> bytes:
    ensure_key(tmp_path / "command.key")
    return load_key(tmp_path / "command.key")


def _console_hub(
    endpoint: str,
    inst: Install,
    key: bytes,
    rigs: tuple[str, ...],
    mode: str,
    ca: str | None = None,
) -> RigHub:
    c = inst.credentials("console")
    return RigHub(
        rigs,
        ZenohConfig(mode=mode, connect=(endpoint,), user=c.user, password=c.password, tls_ca=ca),
        lambda ev: None,
        command_key=key,
    )


def test_only_the_console_commands_a_peer_controller(tmp_path: Path, key: bytes) -> None:
    inst = _identities(tmp_path, ["r1"])
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    ctl = _controller(
        tmp_path, "r1", ["--listen", endpoint, "--zenoh-dictionary", str(inst.dictionary)]
    )
    hub = console = None
    try:
        assert wait_port(port, 60)
        hub = _console_hub(endpoint, inst, key, ("r1", GHOST), "peer")
        _wait_online(hub, "r1", ctl, tmp_path / "controller-r1.log")
        c = inst.credentials("console")
        console = zenoh.open(
            ZenohConfig(connect=(endpoint,), user=c.user, password=c.password).to_zenoh()
        )
        ears, _subs = _listen(console, "r1")
        attackers = [(None, None), OBSERVER, ("console", "a wrong password")]
        _check_console(console, hub, "r1", ears, attackers, endpoint, "peer")
        assert "access control on" in (tmp_path / "controller-r1.log").read_text()
    finally:
        for s in (hub, console):
            if s is not None:
                s.close()
        _stop(ctl)


def test_a_fleet_router_lets_each_identity_do_only_its_part(tmp_path: Path, key: bytes) -> None:
    """Over TLS, as across hosts: the router's certificate from ``jumbo certs``."""
    inst = _identities(tmp_path, ["r1", "r2"])
    port = free_port()
    endpoint = f"tls/127.0.0.1:{port}"
    out = subprocess.run(
        [sys.executable, "-m", "jumbo", "certs", str(tmp_path / "tls"), "--host", "127.0.0.1"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    certs = Certs(tmp_path / "tls")
    assert str(certs.ca) in out and certs.private_key.stat().st_mode & 0o777 == 0o600
    ca = str(certs.ca)
    router = _jumbo(
        ["router", "--listen", endpoint, "--dictionary", str(inst.dictionary)]
        + ["--rig", "r1", "--rig", "r2"]
        + ["--tls-cert", str(certs.certificate), "--tls-key", str(certs.private_key)],
        tmp_path / "router.log",
    )
    ctl = None
    hub = console = None
    try:
        assert wait_port(port, 30), (tmp_path / "router.log").read_text()
        ctl = _controller(
            tmp_path,
            "r1",
            ["--zenoh-mode", "client", "--connect", endpoint, "--tls-ca", ca]
            + ["--zenoh-credentials", str(inst.credentials_file(rig_user("r1")))],
        )
        hub = _console_hub(endpoint, inst, key, ("r1", "r2", GHOST), "client", ca)
        _wait_online(hub, "r1", ctl, tmp_path / "controller-r1.log")
        c = inst.credentials("console")
        console = zenoh.open(
            ZenohConfig(
                mode="client", connect=(endpoint,), user=c.user, password=c.password, tls_ca=ca
            ).to_zenoh()
        )
        ears, _subs = _listen(console, "r1")
        r2 = inst.credentials(rig_user("r2"))
        attackers = [(None, None), OBSERVER, (r2.user, r2.password)]
        _check_console(console, hub, "r1", ears, attackers, endpoint, "client", ca)
        # the right password is no use without TLS, or to a host that poses as the router
        impostor_ca = make_certs(tmp_path / "other-tls", ["127.0.0.1"]).ca
        for cfg in (
            ZenohConfig(
                mode="client", connect=(f"tcp/127.0.0.1:{port}",), user=c.user, password=c.password
            ),
            ZenohConfig(
                mode="client",
                connect=(endpoint,),
                user=c.user,
                password=c.password,
                tls_ca=str(impostor_ca),
            ),
        ):
            with pytest.raises(zenoh.ZError):
                zenoh.open(cfg.to_zenoh())
        assert hub.alive == {"r1"}  # r2's identity may hold r2's token, but r2 is not running
    finally:
        for s in (hub, console):
            if s is not None:
                s.close()
        _stop(*(p for p in (ctl, router) if p is not None))


def test_the_server_believes_only_what_the_controller_signed(key: bytes) -> None:
    """No access control here (a misconfigured link, a port taken over): a session that puts
    on the rig's keys reaches the server, which drops what the key did not sign."""
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    rig_side = zenoh.open(ZenohConfig(listen=(endpoint,)).to_zenoh())
    events: list[wire.Event] = []
    got = threading.Event()

    def on_event(ev: wire.Event) -> None:
        events.append(ev)
        got.set()

    hub = RigHub(("r1",), ZenohConfig(connect=(endpoint,)), on_event, command_key=key)
    own = derive_rig_key(key, "r1")  # what r1's controller signs with
    try:
        time.sleep(1.0)
        ev = wire.Event(rig_id="r1", boot="b", seq=1, kind="round_finished", t_s=0.0, data=FINISHED)
        body = wire.dump(ev)
        k = "jumbo/rig/r1/event"
        rig_side.put(k, body)  # unsigned
        rig_side.put(k, body, attachment=tag(b"\x00" * 32, k, body))  # another key
        rig_side.put(k, body, attachment=tag(own, "jumbo/rig/r2/event", body))  # another key_expr
        other = wire.dump(ev.model_copy(update={"rig_id": "r2"}))
        rig_side.put(k, other, attachment=tag(own, k, other))  # signed, but names another rig
        rig_side.put(k, body, attachment=tag(key, k, body))  # the master: no rig signs with it
        time.sleep(0.5)
        assert events == [] and hub.refused[k] == 5
        rig_side.put(k, body, attachment=tag(own, k, body))
        assert got.wait(5) and [e.kind for e in events] == ["round_finished"]
        # a reply without the controller's tag is no answer
        q = rig_side.declare_queryable(
            "jumbo/rig/r1/cmd/describe", lambda q: q.reply(q.key_expr, b'{"ok": true}')
        )
        time.sleep(0.3)
        reply = hub.command("r1", "describe", timeout_s=1.0)
        assert not reply.ok and "no reply" in reply.reason
        q.undeclare()
    finally:
        hub.close()
        rig_side.close()


def test_identities_are_private_and_kept(tmp_path: Path) -> None:
    inst = ensure_install(tmp_path / "z", ["r1"])
    first = inst.credentials("console")
    again = ensure_install(tmp_path / "z", ["r1", "r2"])
    assert again.credentials("console") == first  # a restart or a new rig locks nobody out
    users = [line.split(":")[0] for line in again.dictionary.read_text().splitlines()]
    assert users == ["console", "rig-r1", "rig-r2"]
    for p in [again.dictionary, *again.folder.glob("*.cred")]:
        assert p.stat().st_mode & 0o777 == 0o600, p
    assert again.folder.stat().st_mode & 0o777 == 0o700
    assert len(first.password) >= 32
