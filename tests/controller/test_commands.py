"""The controller's own checks of every command, whoever sent it (controller/commands.py)."""

from __future__ import annotations

import numpy as np
import pytest

from controller import wire
from controller.commands import CommandHandler
from controller.journal import JOURNALED, Journal
from controller.predict import predict_holes
from controller.rig_model import load_rig
from controller.sequencer import Feedback, Phase, Sequencer
from tests.conftest import ready_feedback, short_plan

RIG = load_rig()
HOLES = tuple(
    wire.HoleIn(id=h.id, collar=tuple(h.collar), toe=tuple(h.toe))  # type: ignore[arg-type]
    for h in short_plan(2).holes
)


def _fb(**kw: object) -> Feedback:
    return ready_feedback(**kw)  # type: ignore[no-any-return]


def _start(h: CommandHandler, age: float | None = 0.0, rid: str = "R1", **fb: object) -> wire.Reply:
    return h.handle("start", wire.StartCmd(round_id=rid, holes=HOLES), _fb(**fb), age)


def test_start_needs_a_fresh_supervisor_heartbeat_and_a_ready_machine() -> None:
    h = CommandHandler(Sequencer(RIG), "r1")
    assert _start(h, None).reason == "no supervision: the server's heartbeat was never seen"
    assert "heartbeat is 0.6 s old" in _start(h, 0.6).reason
    assert _start(h, fresh=False, stale_reason="no JointPosBoom").reason.endswith("no JointPosBoom")
    assert "button is pressed" in _start(h, estop=True).reason
    assert "manual" in _start(h, auto_mode=False).reason
    assert h.seq.phase == Phase.IDLE and h.seq.round_id is None  # a refusal changes nothing
    assert _start(h).ok and h.seq.phase == Phase.RETRACT


def test_resume_needs_supervision_and_a_reset_after_an_estop() -> None:
    seq = Sequencer(RIG)
    h = CommandHandler(seq, "r1")
    assert _start(h).ok
    seq.tick(0.01, _fb(), 0.0)
    seq.pause()
    seq.tick(0.02, _fb(), 0.0)
    assert seq.phase == Phase.PAUSED
    rc = wire.RoundCmd(round_id="R1")
    assert "never seen" in h.handle("resume", rc, _fb(), None).reason
    assert h.handle("estop", wire.EstopCmd(), _fb(), 0.0).ok
    seq.tick(0.03, _fb(), 0.0)
    assert seq.phase == Phase.ESTOP
    assert h.handle("resume", rc, _fb(), 0.0).reason == "the e-stop is latched: reset it first"
    r = h.handle("reset", wire.ResetCmd(), _fb(estop=True), 0.0)
    assert not r.ok and "still pressed" in r.reason
    assert h.handle("reset", wire.ResetCmd(), _fb(), 0.0).ok
    assert seq.phase == Phase.PAUSED  # never straight back to motion
    assert h.handle("resume", rc, _fb(), 0.0).ok


def test_abort_under_an_estop_ends_the_round_for_good(tmp_path) -> None:  # type: ignore[no-untyped-def]
    seq = Sequencer(RIG)
    h = CommandHandler(seq, "r1")
    journal = Journal(tmp_path / "j")
    assert _start(h).ok
    seq.tick(0.01, _fb(), 0.0)
    h.handle("estop", wire.EstopCmd(), _fb(), 0.0)
    seq.tick(0.02, _fb(), 0.0)
    assert h.handle("abort", wire.RoundCmd(round_id="R1"), _fb(), 0.0).ok
    assert seq.phase == Phase.ESTOP and not seq.round_open
    for ev in seq.events:
        if ev.kind in JOURNALED:
            journal.append(ev.record())
    journal.close()
    assert not Journal.replay(tmp_path / "j").active  # a restart does not bring it back
    assert "reset it first" in _start(h, rid="R2").reason
    assert h.handle("reset", wire.ResetCmd(), _fb(), 0.0).ok and seq.phase == Phase.ABORTED
    assert _start(h, rid="R2").ok


def test_estop_latches_in_idle_and_done_and_reset_returns_there() -> None:
    seq = Sequencer(RIG)
    h = CommandHandler(seq, "r1")
    h.handle("estop", wire.EstopCmd(reason="header e-stop"), _fb(), 0.0)
    out = seq.tick(0.01, _fb(), 0.0)
    assert seq.phase == Phase.ESTOP and seq.fault_reason == "header e-stop"
    assert out.valves == [0] * 8 and not out.motion_enable
    assert h.handle("reset", wire.ResetCmd(), _fb(), 0.0).ok and seq.phase == Phase.IDLE
    r = h.handle("reset", wire.ResetCmd(), _fb(), 0.0)
    assert r.ok and r.reason == "nothing to reset (IDLE)"


def test_a_start_priced_off_the_loop_is_predicted_as_priced_and_only_for_its_own_holes() -> None:
    """The node prices a start's moves in the Zenoh thread (``price_start``) and the start
    takes that prediction; priced for other holes, or not at all, the start prices every move
    direct itself. Other verbs are not priced."""
    from controller.predict import HolePrediction, predicted_s

    msg = wire.StartCmd(round_id="R1", holes=HOLES, order=(HOLES[1].id, HOLES[0].id))
    seq = Sequencer(RIG)
    h = CommandHandler(seq, "r1")
    priced = h.price_start("start", msg)
    assert priced is not None and [p.id for p in priced] == [HOLES[1].id, HOLES[0].id]
    assert h.price_start("estop", wire.EstopCmd()) is None
    longer = [HolePrediction(p.id, p.around_s + 100.0, p.length_m) for p in priced]
    pen = RIG.control.expected_penetration_m_s

    def started_s(given: list[HolePrediction] | None) -> float:
        s = CommandHandler(Sequencer(RIG), "r1")
        assert s.handle("start", msg, _fb(), 0.0, given).ok
        [ev] = [e.data for e in s.seq.events if isinstance(e.data, wire.RoundStarted)]
        assert ev.predicted_s is not None
        return ev.predicted_s

    assert started_s(longer) == pytest.approx(predicted_s(RIG, longer, pen))
    direct = started_s(None)
    assert direct == pytest.approx(predicted_s(RIG, priced, pen))  # no move here goes round
    assert started_s(longer[::-1]) == pytest.approx(direct)  # the other order's: not these
    assert started_s([*longer, HolePrediction("x", 1.0, 1.0)]) == pytest.approx(direct)


def test_a_start_is_priced_only_if_the_rig_could_take_it_and_only_within_its_budget() -> None:
    """No pricing for a start without the server's signature (a forged one costs an HMAC, not
    the pricing), or for a start while a round runs: ``None``, and the start then prices every
    move direct in its cycle. Past the budget, every move is priced direct before the start is
    queued, not in its cycle."""
    import time

    from controller import commands
    from controller.approval import Verifier, holes_digest, sign

    key = bytes(range(32))
    msg = wire.StartCmd(round_id="R1", holes=HOLES)
    h = CommandHandler(Sequencer(RIG), "r1", Verifier(key))
    assert h.price_start("start", msg) is None  # unsigned
    forged = sign(b"x" * 32, "start", "r1", "R1", "m", time.time(), holes_digest(HOLES))
    assert h.price_start("start", msg.model_copy(update={"approval": forged})) is None
    good = sign(key, "start", "r1", "R1", "olga", time.time(), holes_digest(HOLES))
    signed = msg.model_copy(update={"approval": good})
    priced = h.price_start("start", signed)
    assert priced is not None and len(priced) == 2
    assert h.price_start("start", signed) is not None  # pricing uses the approval up: no
    # the start itself does, even when it is then refused (the machine not ready): no round
    # runs, yet its approval is spent, so it is priced no more
    assert not h.handle("start", signed, _fb(fresh=False, stale_reason="x"), 0.0, priced).ok
    assert h.seq.can_start and h.price_start("start", signed) is None
    again = sign(key, "start", "r1", "R1", "olga", time.time(), holes_digest(HOLES))
    signed = msg.model_copy(update={"approval": again})
    assert h.handle("start", signed, _fb(), 0.0, h.price_start("start", signed)).ok
    other = wire.StartCmd(round_id="R2", holes=HOLES)  # signed, unused, for another round
    other = other.model_copy(
        update={
            "approval": sign(key, "start", "r1", "R2", "olga", time.time(), holes_digest(HOLES))
        }
    )
    assert h.price_start("start", other) is None  # a round runs: refused anyway
    budget = commands.PRICING_BUDGET_S
    try:
        commands.PRICING_BUDGET_S = 0.0
        free = CommandHandler(Sequencer(RIG), "r1")
        direct = free.price_start("start", msg)  # spent before the first hole
        assert direct == predict_holes(RIG, commands._holes_in_order(msg), np.zeros(6))
        assert free.handle("start", msg, _fb(), 0.0, direct).ok
        taken = free.seq._predicted  # taken, not priced again in the cycle
        assert direct and all(a is b for a, b in zip(taken, direct, strict=True))
    finally:
        commands.PRICING_BUDGET_S = budget
    free = CommandHandler(Sequencer(RIG), "r1")
    assert free.price_start("start", msg) is not None
    # an order naming a hole the start does not have: not priced, and nothing raised (the
    # start refuses it with its own reason)
    bad = msg.model_copy(update={"order": (HOLES[0].id, "nope")})
    assert free.price_start("start", bad) is None
    assert "exactly once" in free.handle("start", bad, _fb(), 0.0, None).reason
