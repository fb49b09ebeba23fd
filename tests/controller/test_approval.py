"""Signed approvals (controller/approval.py): with a command key the controller takes a start,
resume or reset only with the server's signature over exactly that command; forged, altered,
expired, replayed or missing approvals are refused and change nothing. Then the same against a
real controller process over Zenoh."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from controller import wire
from controller.approval import Verifier, ensure_key, holes_digest, load_key, sign
from controller.commands import CommandHandler
from controller.link import ZenohConfig
from controller.localhost import free_port, wait_port
from controller.rig_model import load_rig
from controller.sequencer import Feedback, Phase, Sequencer
from server.link import RigClient
from tests.conftest import ROOT, ready_feedback, short_plan

RIG = load_rig()
KEY = bytes(range(32))
HOLES = tuple(
    wire.HoleIn(id=h.id, collar=tuple(h.collar), toe=tuple(h.toe))  # type: ignore[arg-type]
    for h in short_plan(2).holes
)
NOW = 1_800_000_000.0


def _fb() -> Feedback:
    return ready_feedback()  # type: ignore[no-any-return]


def _handler(now: float = NOW) -> CommandHandler:
    return CommandHandler(Sequencer(RIG), "r1", Verifier(KEY), clock=lambda: now)


def _start(h: CommandHandler, approval: str | None, rid: str = "R1") -> wire.Reply:
    msg = wire.StartCmd(round_id=rid, holes=HOLES, approval=approval)
    return h.handle("start", msg, _fb(), 0.0)


def _good(verb: str = "start", rid: str = "R1", holes: str | None = None, **kw: object) -> str:
    digest = holes_digest(HOLES) if holes is None else holes
    return sign(KEY, verb, "r1", rid, "olga", NOW, digest if verb == "start" else "", **kw)  # type: ignore[arg-type]


def test_a_signed_start_is_taken_once() -> None:
    h = _handler()
    token = _good()
    assert _start(h, token).ok and h.seq.phase == Phase.RETRACT
    h.seq.abort()
    h.seq.tick(0.01, _fb(), 0.0)
    r = _start(h, token, "R1")
    assert not r.ok and "replay" in r.reason


@pytest.mark.parametrize(
    ("token", "says"),
    [
        (None, "no signed approval"),
        ("", "no signed approval"),
        ("garbage", "signature is wrong"),
        (sign(b"another key of 32 bytes, really!", "start", "r1", "R1", "x", NOW), "signature"),
        (_good("resume"), "another verb"),
        (_good(rid="R2"), "another round"),
        (_good(holes="0" * 64), "another holes"),
        (sign(KEY, "start", "r2", "R1", "olga", NOW, holes_digest(HOLES)), "another rig"),
        (_good(validity_s=-1.0), "expired"),
    ],
)
def test_an_unapproved_start_is_refused_and_changes_nothing(token: str | None, says: str) -> None:
    h = _handler()
    r = _start(h, token)
    assert not r.ok and says in r.reason, r.reason
    assert h.seq.phase == Phase.IDLE and h.seq.round_id is None


def test_an_approval_from_the_future_is_refused() -> None:
    h = _handler(now=NOW - 120)  # the controller's clock 2 min behind the signer's
    assert "not yet valid" in _start(h, _good()).reason


@given(st.binary(min_size=1, max_size=300), st.integers(0, 300))
def test_a_tampered_token_is_refused(junk: bytes, at: int) -> None:
    token = _good()
    bad = token[:at] + junk.decode("latin-1") + token[at + len(junk) :]
    if bad == token:
        return
    r = _start(_handler(), bad)
    assert not r.ok


def test_resume_and_reset_need_their_own_approval_pause_and_estop_none() -> None:
    h = _handler()
    assert _start(h, _good()).ok
    h.seq.tick(0.01, _fb(), 0.0)
    assert h.handle("pause", wire.RoundCmd(round_id="R1"), _fb(), 0.0).ok
    h.seq.tick(0.02, _fb(), 0.0)
    r = h.handle("resume", wire.RoundCmd(round_id="R1"), _fb(), 0.0)
    assert not r.ok and "no signed approval" in r.reason and h.seq.phase == Phase.PAUSED
    ok = h.handle("resume", wire.RoundCmd(round_id="R1", approval=_good("resume")), _fb(), 0.0)
    assert ok.ok
    assert h.handle("estop", wire.EstopCmd(), _fb(), 0.0).ok  # never needs one
    h.seq.tick(0.03, _fb(), 0.0)
    r = h.handle("reset", wire.ResetCmd(approval=_good("resume")), _fb(), 0.0)
    assert not r.ok and h.seq.phase == Phase.ESTOP
    token = sign(KEY, "reset", "r1", "", "olga", NOW)
    assert h.handle("reset", wire.ResetCmd(approval=token), _fb(), 0.0).ok
    assert h.seq.phase == Phase.PAUSED


def test_an_accepted_nonce_is_journaled_and_a_restarted_verifier_refuses_its_replay(
    tmp_path: Path,
) -> None:
    """The controller journals each approval it accepts before acting on it; replaying the
    journal after a restart gives back every nonce, so a captured token stays spent. A token
    that is refused is not journaled; a journal that cannot be written refuses the command."""
    from controller.journal import Journal

    key, now = b"k" * 32, time.time()
    journal = Journal(tmp_path / "j")
    first = Verifier(
        key, on_use=lambda n, e: journal.append({"kind": "approval_used", "nonce": n, "exp": e})
    )
    good = sign(key, "reset", "r1", "", "olga", now)
    assert first.check(good, "reset", "r1", "", now) == ("", "olga")
    assert first.check(sign(b"x" * 32, "reset", "r1", "", "eve", now), "reset", "r1", "", now)[0]
    journal.close()
    replayed = Journal.replay(tmp_path / "j")
    assert len(replayed.approvals_used) == 1  # the forged one left no trace
    again = Verifier(key, seen=dict(replayed.approvals_used))
    why, _ = again.check(good, "reset", "r1", "", now + 1)
    assert "replay" in why
    assert again.check(sign(key, "reset", "r1", "", "olga", now), "reset", "r1", "", now)[0] == ""

    def disk_full(nonce: str, exp: float) -> None:
        raise OSError(28, "No space left on device")

    broken = Verifier(key, on_use=disk_full)
    why, _ = broken.check(sign(key, "reset", "r1", "", "olga", now), "reset", "r1", "", now)
    assert "could not be journaled" in why and not broken.seen


def test_the_key_file_is_made_private_and_a_readable_one_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "command.key"
    key = ensure_key(path)
    assert len(key) == 32 and (path.stat().st_mode & 0o777) == 0o600
    assert ensure_key(path) == key
    path.chmod(0o644)
    with pytest.raises(ValueError, match="chmod 600"):
        load_key(path)


def test_a_controller_with_a_key_refuses_a_forged_start_over_zenoh(tmp_path: Path) -> None:
    """A real `jumbo controller` (virtual CAN, no machine): a start without an approval or
    with one signed by another key is refused for that, and the refusal is in its log; the
    correctly signed one gets past the signature (and is refused for the missing machine)."""
    key_file = tmp_path / "command.key"
    key = ensure_key(key_file)
    port = free_port()
    log = tmp_path / "controller.log"
    args = (
        [sys.executable, "-m", "jumbo", "controller", "--can-interface", "virtual"]
        + ["--can-channel", f"approval-{os.getpid()}", "--listen", f"tcp/127.0.0.1:{port}"]
        + ["--journal", str(tmp_path / "j"), "--command-key", str(key_file)]
        + ["--insecure"]  # no dictionary: this test is the signature alone
    )
    with log.open("wb") as out:
        proc = subprocess.Popen(args, cwd=ROOT, stdout=out, stderr=out)
    client = None
    try:
        assert wait_port(port, 30)
        client = RigClient("r1", ZenohConfig(connect=(f"tcp/127.0.0.1:{port}",)))
        assert client.wait_online(30), log.read_text()
        holes = [h.model_dump() for h in HOLES]
        body = {"round_id": "R9", "holes": holes}
        r = client.command("start", body)
        assert not r.ok and "no signed approval" in r.reason, r.reason
        forged = sign(b"x" * 32, "start", "r1", "R9", "mallory", time.time(), holes_digest(holes))
        r = client.command("start", body | {"approval": forged})
        assert not r.ok and "signature is wrong" in r.reason, r.reason
        good = sign(key, "start", "r1", "R9", "olga", time.time(), holes_digest(holes))
        r = client.command("start", body | {"approval": good})
        assert not r.ok and "machine is not ready" in r.reason, r.reason
        r = client.command("start", body | {"approval": good})
        assert not r.ok and "replay" in r.reason, r.reason
        client.close()
        client = None
        proc.terminate()
        proc.wait(15)
        # started again on the same journal, it still knows the token was spent
        with log.open("ab") as out:
            proc = subprocess.Popen(args, cwd=ROOT, stdout=out, stderr=out)
        assert wait_port(port, 30)
        client = RigClient("r1", ZenohConfig(connect=(f"tcp/127.0.0.1:{port}",)))
        assert client.wait_online(30), log.read_text()
        r = client.command("start", body | {"approval": good})
        assert not r.ok and "replay" in r.reason, r.reason
    finally:
        if client is not None:
            client.close()
        proc.terminate()
        proc.wait(15)
    text = log.read_text()
    assert "refused start: start refused: the approval's signature is wrong" in text, text


def test_each_rig_has_its_own_key_and_one_rigs_key_signs_for_no_other(tmp_path: Path) -> None:
    """The server's master key gives each rig a key of its own; a token signed with rig r1's key
    (a leaked r1 host) or with the master itself is refused by r2's controller."""
    from controller.approval import derive_rig_key, write_rig_key

    master = bytes(range(32))
    k1, k2 = derive_rig_key(master, "r1"), derive_rig_key(master, "r2")
    assert len({k1, k2, master}) == 3 and derive_rig_key(master, "r1") == k1
    r2 = CommandHandler(Sequencer(RIG), "r2", Verifier(k2), clock=lambda: NOW)
    digest = holes_digest(HOLES)
    for key in (k1, master):
        forged = sign(key, "start", "r2", "R1", "mallory", NOW, digest)
        reply = r2.handle(
            "start", wire.StartCmd(round_id="R1", holes=HOLES, approval=forged), _fb(), 0.0
        )
        assert not reply.ok and "signature is wrong" in reply.reason, reply.reason
    good = sign(k2, "start", "r2", "R1", "olga", NOW, digest)
    assert r2.handle(
        "start", wire.StartCmd(round_id="R1", holes=HOLES, approval=good), _fb(), 0.0
    ).ok
    # the key file a controller is given: its own key, private, rewritten only if it differs
    path = write_rig_key(master, "r2", tmp_path / "rig-r2.key")
    assert load_key(path) == k2 and path.stat().st_mode & 0o777 == 0o600
    mtime = path.stat().st_mtime_ns
    assert write_rig_key(master, "r2", path) == path and path.stat().st_mtime_ns == mtime
    assert load_key(write_rig_key(b"\x01" * 32, "r2", path)) == derive_rig_key(b"\x01" * 32, "r2")


def test_the_hub_believes_a_rig_only_under_that_rigs_own_key() -> None:
    """A state for r2 signed with r1's key (a leaked r1 host speaking for r2) is refused by the
    server's hub; the same state signed with r2's key is taken."""
    import zenoh

    from controller.approval import derive_rig_key
    from controller.msgauth import tag
    from server.link import RigHub

    master = bytes(range(32))
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    hub = RigHub(
        ("r1", "r2"),
        ZenohConfig(listen=(endpoint,)),
        lambda ev: None,
        command_key=master,
        supervise=False,
    )
    rig_side = zenoh.open(ZenohConfig(connect=(endpoint,)).to_zenoh())
    try:
        st = wire.State(
            rig_id="r2",
            t_s=0.0,
            phase="IDLE",
            round_id=None,
            hole=None,
            joints=(0.0,) * 6,
            q7_m=0.0,
            rock_drill_m=0.0,
            valves=(0,) * 8,
            faults=(),
            drilled=(),
            skipped=(),
            supervised=False,
            machine_ok=True,
        )
        key, body = "jumbo/rig/r2/state", wire.dump(st)
        time.sleep(0.5)
        end = time.monotonic() + 10
        while not hub.refused.get(key) and time.monotonic() < end:
            rig_side.put(key, body, attachment=tag(derive_rig_key(master, "r1"), key, body))
            time.sleep(0.1)
        assert hub.refused.get(key) and "r2" not in hub.states
        end = time.monotonic() + 10
        while "r2" not in hub.states and time.monotonic() < end:
            rig_side.put(key, body, attachment=tag(derive_rig_key(master, "r2"), key, body))
            time.sleep(0.1)
        assert hub.states["r2"] == st
    finally:
        rig_side.close()
        hub.close()


def test_the_signature_covers_the_scanned_rock_and_the_controller_bounds_it() -> None:
    """The scanned rock's place on a hole's axis sets how fast the feed nears the face: a
    start whose holes carry other values than were signed is refused, and a signed value
    beyond the rig's approach clearance is refused by the controller with the hole named."""
    near = tuple(h.model_copy(update={"rock_along_m": 0.03}) for h in HOLES)
    far = (near[0], near[1].model_copy(update={"rock_along_m": 0.9}))
    assert holes_digest(near) != holes_digest(HOLES) != holes_digest(far)
    as_int = [{**h.model_dump(), "slope_deg": 10} for h in HOLES]  # a signer's whole number
    assert holes_digest(as_int) == holes_digest([{**h, "slope_deg": 10.0} for h in as_int])
    signed_near = sign(KEY, "start", "r1", "R1", "olga", NOW, holes_digest(near))
    h = _handler()
    moved = wire.StartCmd(round_id="R1", holes=far, approval=signed_near)
    r = h.handle("start", moved, _fb(), 0.0)
    assert not r.ok and "holes" in r.reason and h.seq.round_id is None
    signed_far = sign(KEY, "start", "r1", "R1", "olga", NOW, holes_digest(far))
    r = h.handle("start", wire.StartCmd(round_id="R1", holes=far, approval=signed_far), _fb(), 0.0)
    assert not r.ok and f"hole {far[1].id}: the scanned rock is 0.9 m" in r.reason, r.reason
    assert h.seq.round_id is None
    r = h.handle(
        "start", wire.StartCmd(round_id="R1", holes=near, approval=signed_near), _fb(), 0.0
    )
    assert r.ok and h.seq.holes[0].rock_along_m == pytest.approx(0.03)


def test_the_signature_covers_the_tolerance_the_rig_judges_each_collar_by() -> None:
    """A start whose holes carry another tolerance or registration σ than was signed is refused
    (the verdict at contact would read "within" for what was approved as at risk); holes with
    neither digest as before."""
    held = tuple(
        h.model_copy(update={"tolerance_m": 0.03, "registration_sigma_m": 0.016}) for h in HOLES
    )
    loose = (held[0].model_copy(update={"tolerance_m": 0.5}), *held[1:])
    assert len({holes_digest(HOLES), holes_digest(held), holes_digest(loose)}) == 3
    rows = [[h.id, [float(v) for v in h.collar], [float(v) for v in h.toe]] for h in HOLES]
    before = json.dumps({"holes": rows, "order": []}, separators=(",", ":"))
    assert holes_digest(HOLES) == hashlib.sha256(before.encode()).hexdigest()  # as it always was
    signed = sign(KEY, "start", "r1", "R1", "olga", NOW, holes_digest(held))
    h = _handler()
    r = h.handle("start", wire.StartCmd(round_id="R1", holes=loose, approval=signed), _fb(), 0.0)
    assert not r.ok and "holes" in r.reason and h.seq.round_id is None
    r = h.handle("start", wire.StartCmd(round_id="R1", holes=held, approval=signed), _fb(), 0.0)
    assert r.ok and h.seq.holes[0].tolerance_m == 0.03


def test_the_signature_covers_the_facets_way_down_and_the_rig_takes_only_a_unit_vector() -> None:
    """The scanned facet's way down sets the rig's estimate of a kept slide's collar: another
    one than was signed is refused; holes without it digest as before; a vector that is not a
    unit one is refused by the message itself, naming the field."""
    down = tuple(h.model_copy(update={"downslope": (0.0, 0.6, -0.8)}) for h in HOLES)
    other = (down[0].model_copy(update={"downslope": (0.0, -0.6, -0.8)}), *down[1:])
    assert len({holes_digest(HOLES), holes_digest(down), holes_digest(other)}) == 3
    as_lists = [{**h.model_dump(), "downslope": [0, 0.6, -0.8]} for h in HOLES]  # as JSON has it
    assert holes_digest(as_lists) == holes_digest(down)
    signed = sign(KEY, "start", "r1", "R1", "olga", NOW, holes_digest(down))
    h = _handler()
    r = h.handle("start", wire.StartCmd(round_id="R1", holes=other, approval=signed), _fb(), 0.0)
    assert not r.ok and "holes" in r.reason and h.seq.round_id is None
    r = h.handle("start", wire.StartCmd(round_id="R1", holes=down, approval=signed), _fb(), 0.0)
    assert r.ok and h.seq.holes[0].downslope == (0.0, 0.6, -0.8)
    with pytest.raises(ValueError, match="downslope must be a unit vector; its length is 2"):
        HOLES[0].model_validate({**HOLES[0].model_dump(), "downslope": [0.0, 2.0, 0.0]})
