"""The controller's answer to every operator command, checked by the controller itself.

Whoever sent it, a command that can move the machine (start, resume) is refused unless the
machine is ready (fresh feedback, auto mode, e-stop released, no latched e-stop), the
supervisor's heartbeat is fresh and the boom has come to rest from any stop before; with a command key (:mod:`controller.approval`) start, resume
and reset are refused first of all unless they carry the server's signed approval for exactly
this verb, rig, round (and, for a start, these holes in this order), unexpired and unused. The e-stop is always accepted and latches; ``reset`` clears it
(only with the machine's button released) and moves nothing; ``abort`` ends the round in every
state. Pure: the sequencer, the latest feedback and the supervision age come in as arguments.

Rules that keep the rig out of any wedge (tests/controller/test_command_states.py proves them): from every
state, ``abort`` (of the open round) then ``reset`` leave the rig idle, done or aborted, from
which ``start`` is accepted once the machine is ready and supervised.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable

from controller import wire
from controller.approval import Verifier, holes_digest
from controller.errors import RoundError
from controller.predict import HolePrediction
from controller.sequencer import Feedback, HoleTarget, Phase, Sequencer
from controller.sequencer.safety import AT_REST
from controller.wire import Reply


def machine_not_ready(fb: Feedback) -> str:
    """Why the machine cannot move now, or ``""``."""
    if not fb.fresh:
        return f"the machine is not ready: {fb.stale_reason}"
    if fb.estop:
        return "the machine's e-stop button is pressed"
    if not fb.auto_mode:
        return "the machine is in manual"
    return ""


def still_moving(seq: Sequencer) -> str:
    """Why the boom cannot be started now because it still coasts from a stop, or ``""``."""
    v = seq.monitor.boom_speed()
    if v <= AT_REST:
        return ""
    return (
        f"the boom is still coming to rest from the stop ({v * 1000:.0f} mrad/s or mm/s); "
        "try again once it has stopped"
    )


def not_supervised(age_s: float | None, timeout_s: float) -> str:
    if age_s is None:
        return "no supervision: the server's heartbeat was never seen"
    if age_s > timeout_s:
        return f"no supervision: the server's heartbeat is {age_s:.1f} s old (limit {timeout_s} s)"
    return ""


PRICING_BUDGET_S = 0.5
"""A start's pricing (:meth:`CommandHandler.price_start`) gives up after this long: about 400
holes here, against the 74 of a full face. The start waits for it, and the asker's timeout
(5 s) with it."""


class CommandHandler:
    def __init__(
        self,
        seq: Sequencer,
        rig_id: str,
        verifier: Verifier | None = None,
        clock: Callable[[], float] = time.time,
    ) -> None:
        self.seq = seq
        self.rig_id = rig_id
        self.timeout_s = seq.rig.safety.supervision_timeout_s
        self.verifier, self.clock = verifier, clock

    def unapproved(self, verb: str, msg: wire.Msg) -> str:
        """Why a start, resume or reset lacks a valid approval, or ``""`` (also without a key)."""
        if self.verifier is None or verb not in ("start", "resume", "reset"):
            return ""
        holes, round_id = "", ""
        if isinstance(msg, wire.StartCmd):
            holes, round_id = holes_digest(msg.holes, msg.order), msg.round_id
        elif isinstance(msg, wire.RoundCmd):
            round_id = msg.round_id
        token = getattr(msg, "approval", None)
        why, _ = self.verifier.check(token, verb, self.rig_id, round_id, self.clock(), holes)
        return why

    def handle(
        self,
        verb: str,
        msg: wire.Msg,
        fb: Feedback,
        supervision_age_s: float | None,
        priced: list[HolePrediction] | None = None,
    ) -> Reply:
        """The command's answer, acted on; ``priced``: a start's holes as
        :meth:`~controller.sequencer.Sequencer.price_round` priced them off the control loop's
        thread (:meth:`price_start`)."""
        seq = self.seq
        why = self.unapproved(verb, msg)
        if why:
            return Reply(ok=False, reason=why)
        if verb == "estop":
            assert isinstance(msg, wire.EstopCmd)
            seq.estop(msg.reason)
            return Reply(ok=True)
        if verb == "reset":
            if not fb.fresh:
                return Reply(ok=False, reason=f"cannot reset: {fb.stale_reason}")
            was = seq.phase
            why = seq.reset(fb.estop)
            if why:
                return Reply(ok=False, reason=why)
            if was not in (Phase.ESTOP, Phase.FAULT):
                return Reply(ok=True, reason=f"nothing to reset ({was.name})")
            return Reply(ok=True, data=wire.ResetReply(phase=seq.phase.name).model_dump())
        if verb == "start":
            assert isinstance(msg, wire.StartCmd)
            return self._start(msg, fb, supervision_age_s, priced)
        assert isinstance(msg, wire.RoundCmd)
        if seq.round_id != msg.round_id:
            return Reply(
                ok=False,
                reason=f"no round {msg.round_id!r} on rig {self.rig_id} (current: {seq.round_id})",
            )
        if verb == "abort":
            if not seq.round_open:
                return Reply(ok=True, reason=f"round {msg.round_id} is over ({seq.phase.name})")
            seq.abort()
            return Reply(ok=True)
        if verb == "pause":
            seq.pause()
            return Reply(ok=True)
        # resume
        if seq.phase == Phase.ESTOP:
            return Reply(ok=False, reason="the e-stop is latched: reset it first")
        if seq.phase not in (Phase.PAUSED, Phase.FAULT):
            return Reply(ok=True, reason=f"nothing to resume ({seq.phase.name})")
        why = machine_not_ready(fb) or not_supervised(supervision_age_s, self.timeout_s)
        if why:
            return Reply(ok=False, reason=why)
        why = still_moving(seq)
        if why:
            return Reply(ok=False, reason=why, code=wire.COASTING)
        seq.resume()
        return Reply(ok=True)

    def price_start(self, verb: str, msg: wire.Msg) -> list[HolePrediction] | None:
        """A start's holes, in its order, priced with every move as it will be planned (about a
        millisecond a hole, at most :data:`PRICING_BUDGET_S`): for the Zenoh thread, before the
        start is queued; past the budget, the moves left priced direct, here too (the holes' IK
        alone takes about 0.1 s for 2000 holes, too long for a cycle). ``None`` (the start then
        prices every move direct, in its cycle) for another verb, a start the rig would refuse
        now (a round running, or without the server's signature: a forged start costs no
        pricing), or holes it will refuse."""
        if verb != "start" or not isinstance(msg, wire.StartCmd) or not self.seq.can_start:
            return None
        if self.verifier is not None and not self.verifier.signed(
            msg.approval,
            "start",
            self.rig_id,
            msg.round_id,
            self.clock(),
            holes_digest(msg.holes, msg.order),
        ):
            return None
        t0 = time.monotonic()
        try:
            priced = self.seq.price_round(_holes_in_order(msg), budget_s=PRICING_BUDGET_S)
        except Exception:  # the start refuses them (an order naming no hole...), with its reason
            return None
        if time.monotonic() - t0 > PRICING_BUDGET_S:  # the field engineer's record
            print(
                f"jumbo controller: round {msg.round_id}: the pricing of {len(msg.holes)} holes "
                f"took over {PRICING_BUDGET_S} s: the moves after it priced direct",
                file=sys.stderr,
            )
        return priced

    def _start(
        self,
        msg: wire.StartCmd,
        fb: Feedback,
        supervision_age_s: float | None,
        priced: list[HolePrediction] | None,
    ) -> Reply:
        seq = self.seq
        if seq.round_id == msg.round_id and (seq.round_open or seq.phase == Phase.DONE):
            return Reply(ok=True, reason="already started", data=_started(msg.round_id))
        if seq.phase == Phase.ESTOP:
            return Reply(ok=False, reason="the e-stop is latched: reset it first")
        if not seq.can_start:
            return Reply(ok=False, reason=f"round {seq.round_id} is running; abort it first")
        why = machine_not_ready(fb) or not_supervised(supervision_age_s, self.timeout_s)
        if why:
            return Reply(ok=False, reason=why)
        why = still_moving(seq)
        if why:
            return Reply(ok=False, reason=why, code=wire.COASTING)
        order = _order(msg)
        if sorted(order) != sorted(h.id for h in msg.holes) or len(set(order)) != len(order):
            return Reply(ok=False, reason="order must list every hole id exactly once")
        try:
            seq.start(msg.round_id, _holes_in_order(msg), priced)
        except RoundError as exc:
            return Reply(ok=False, reason=str(exc))
        return Reply(ok=True, data=_started(msg.round_id))


def _order(msg: wire.StartCmd) -> list[str]:
    """The start's hole ids in its order (the file's when it gives none)."""
    return list(msg.order) if msg.order else [h.id for h in msg.holes]


def _holes_in_order(msg: wire.StartCmd) -> list[HoleTarget]:
    """The start's holes in its order."""
    by_id = {h.id: h for h in msg.holes}
    return [HoleTarget.of(by_id[i]) for i in _order(msg)]


def _started(round_id: str) -> dict[str, str]:
    return wire.StartReply(round_id=round_id).model_dump()
