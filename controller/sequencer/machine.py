"""The sequencer: Algorithm 1 as a state machine, its operator commands and its cycle."""

from __future__ import annotations

import numpy as np

from controller import wire
from controller.errors import RoundError
from controller.facescan import scan_refusal
from controller.journal import JournalState
from controller.predict import HolePrediction
from controller.sequencer.moves import plan_moves
from controller.sequencer.phases import Phases
from controller.sequencer.state import face_of
from controller.sequencer.types import (
    ACTIVE,
    STOPPED,
    Demand,
    Feedback,
    HoleTarget,
    Outputs,
    Phase,
    StopKind,
)
from controller.trajectory import TrajectoryError


class Sequencer(Phases):
    """One rig's round: ``start`` it, then ``tick`` it every cycle with the machine's feedback.

    Events queue in :attr:`events` (the caller drains them); ``phase`` is where it stands.
    """

    # ----- operator commands ----------------------------------------------------------------
    def start(
        self, round_id: str, holes: list[HoleTarget], priced: list[HolePrediction] | None = None
    ) -> None:
        """Start the round's holes, in this order. ``priced``: their prediction as
        :meth:`price_round` made it off the control loop's thread (else every move is priced
        direct here)."""
        if not self.can_start:
            raise RoundError(f"a round ({self.round_id}) is already running")
        if not holes:
            raise RoundError("a round needs at least one hole")
        for h in holes:
            self._check_scanned(h)
        try:
            wired = tuple(h.to_wire() for h in holes)  # every field checked before anything moves
        except ValueError as exc:
            raise RoundError(f"a hole the wire would refuse: {exc}") from None
        self.round_id, self.holes, self.index = round_id, list(holes), 0
        self._scan_trusted = True
        self.drilled, self.skipped, self.fault_reason = [], [], ""
        self._q_hold = self._q_target = self._planned = self._q7_contact = None
        self._face = face_of(holes)
        self.monitor.forget()
        predicted = self._predict(priced)
        self._enter(Phase.RETRACT, self._t)
        self._event(wire.RoundStarted(round=round_id, holes=wired, predicted_s=predicted))

    def _check_scanned(self, h: HoleTarget) -> None:
        """A scanned rock nearer than the approach clearance: the move would not clear it. One
        farther than the unscanned creep zone (0.15 m) beyond the collar: the feed would run
        fast where, without the scan, it would creep; a scan that wrong is refused, not used."""
        why = scan_refusal(
            h.rock_along_m,
            h.slope_deg,
            self.rig.feeder.approach_clearance_m,
            self.rig.control.approach_slow_zone_m,
        )
        if why:
            raise RoundError(f"hole {h.id}: {why}")

    def restore(
        self,
        round_id: str,
        holes: list[HoleTarget],
        drilled: list[str],
        skipped: list[dict[str, str]],
        scan_trusted: bool = True,
    ) -> None:
        """Come back from a journal: the round paused, its finished holes never drilled again.

        Holes already drilled or skipped are dropped; a hole that was in progress when the
        controller stopped is drilled again from its start (it was not finished). ``resume``
        retracts the feed and goes on with the next undrilled hole. A face scan the round found
        wrong (``scan_trusted`` false) stays distrusted.
        """
        done = set(drilled) | {s["id"] for s in skipped}
        self.round_id = round_id
        self._planned = self._q7_contact = None
        self.holes = [h for h in holes if h.id not in done]
        self.index = 0
        self.drilled, self.skipped = list(drilled), list(skipped)
        self._scan_trusted = scan_trusted
        self._face = face_of(holes)
        self._predict(self.price_round(self.holes, self._face))  # at the node's start: no cycle
        self._resume_phase = Phase.RETRACT if self.holes else Phase.DONE
        self.phase = Phase.PAUSED
        self.fault_reason = "restarted from the journal: resume to continue"
        self._event(
            wire.RoundRestored(
                round=round_id,
                drilled=tuple(drilled),
                skipped=tuple(wire.SkippedHole(**s) for s in skipped),
                remaining=tuple(h.id for h in self.holes),
            )
        )

    def restore_journal(self, st: JournalState) -> None:
        """:meth:`restore` from what the journal's replay says (an active round): its holes as
        started (the scan's values with them), finished holes, and the scan's trust."""
        holes = [HoleTarget.of(wire.HoleIn.model_validate(h)) for h in st.holes]
        self.restore(st.round_id or "", holes, st.drilled, st.skipped, st.scan_trusted)

    @property
    def can_start(self) -> bool:
        """No round holds the rig: idle, done or aborted (an e-stop must be reset first)."""
        return self.phase in (Phase.IDLE, Phase.DONE, Phase.ABORTED)

    @property
    def round_open(self) -> bool:
        """A round was started and has neither finished nor been aborted (ESTOP included)."""
        if self.phase == Phase.ESTOP:
            return self._resume_phase in ACTIVE or self._resume_phase in STOPPED
        return self.phase in ACTIVE or self.phase in STOPPED

    @property
    def estop_latched(self) -> bool:
        """The e-stop is latched, or taken and latched at the next tick."""
        return self.phase == Phase.ESTOP or self._operator_estop

    def pause(self, reason: str = "operator pause") -> None:
        self._pause_requested = True
        self._pause_reason = reason

    def resume(self) -> None:
        """Continue from PAUSED or FAULT (an e-stop needs :meth:`reset` first)."""
        self._resume_requested = True

    def abort(self) -> None:
        """End the round now, in any state: the round is over even under a latched e-stop."""
        if not self.round_open:
            return
        self._resume_requested = self._pause_requested = False
        self.fault_reason = ""
        if self.phase == Phase.ESTOP:
            self._resume_phase = Phase.ABORTED  # the e-stop stays latched until its reset
        else:
            self.phase = Phase.ABORTED
        self._event(wire.RoundAborted(round=self.round_id or "", drilled=tuple(self.drilled)))

    def estop(self, reason: str = "operator e-stop") -> None:
        """Latch the e-stop (in any phase); it stops the boom in the next tick at the latest."""
        self._operator_estop = True
        self._operator_estop_reason = reason

    def reset(self, machine_estop: bool) -> str:
        """Clear a latched e-stop (or acknowledge a fault). Moves nothing: afterwards the rig is
        idle (no round) or paused (a round to resume). Returns why it is refused, or ``""``."""
        if self.phase == Phase.ESTOP:
            if machine_estop:
                return "the machine's e-stop button is still pressed: release it first"
            self._operator_estop = False
            back = self._resume_phase
            self.phase = Phase.PAUSED if (back in ACTIVE or back in STOPPED) else back
            self.fault_reason = "e-stop reset: resume to continue" if self.round_open else ""
        elif self.phase == Phase.FAULT:
            self.phase = Phase.PAUSED
            self.fault_reason = f"fault acknowledged ({self.fault_reason}): resume to continue"
        else:
            return ""
        self._resume_requested = self._pause_requested = False
        self._event(wire.ResetDone(phase=self.phase.name))
        return ""

    # ----- the cycle -----------------------------------------------------------------------
    def tick(self, t_s: float, fb: Feedback, supervision_age_s: float | None) -> Outputs:
        """One cycle. ``supervision_age_s``: seconds since the supervisor's last heartbeat
        (``None``: never seen), judged by the safety monitor."""
        dt = 0.0 if self._last_t is None else t_s - self._last_t
        if dt < 0:
            raise ValueError(f"time went backwards: {self._last_t} → {t_s}")
        self._last_t = t_s
        self._t = t_s
        if np.all(np.isfinite(fb.q)):
            self._q_seen = fb.q
        out = Outputs(phase=self.phase, send_valves=fb.auto_mode)

        # Safety first, before the phase acts: each of these stops in this same cycle.
        trip = self.monitor.check(t_s, fb, self._demand(t_s), supervision_age_s)
        if self._operator_estop and self.phase != Phase.ESTOP:
            self._stop(Phase.ESTOP, self._operator_estop_reason)
        if trip is not None and trip.kind == StopKind.ESTOP and self.phase != Phase.ESTOP:
            self._stop(Phase.ESTOP, trip.reason)
        if self.phase == Phase.ESTOP:
            return self._zero(out, t_s)  # latched until reset()
        if trip is not None and self.phase in ACTIVE:
            self._stop(Phase.FAULT if trip.kind == StopKind.FAULT else Phase.PAUSED, trip.reason)
            if trip.check == "supervision":
                self._event(wire.SupervisionLost(timeout_s=self.rig.safety.supervision_timeout_s))
            return self._zero(out, t_s)
        if self._pause_requested:
            self._pause_requested = False
            if self.phase in ACTIVE:
                self._stop(Phase.PAUSED, self._pause_reason)
                return self._zero(out, t_s)
        if self._resume_requested:
            self._resume_requested = False
            if self.phase in STOPPED and self.phase != Phase.ESTOP:
                self._do_resume(fb)
                # Motion starts next cycle, once the monitor has judged it as an active one.
                return self._zero(out, t_s)

        handler = {
            Phase.RETRACT: self._retract,
            Phase.MOVE: self._move,
            Phase.APPROACH: self._approach,
            Phase.COLLAR: self._collar,
            Phase.DRILL: self._drill,
            Phase.RETRACT_DRILL: self._retract_drill,
        }.get(self.phase)
        if handler is None:
            return self._zero(out, t_s)
        handler(fb, dt, out)
        out.phase = self.phase
        if self.phase not in ACTIVE:
            return self._zero(out, t_s)
        out.motion_enable = True
        self.monitor.commanded(t_s, out.valves)
        return out

    def _demand(self, t_s: float) -> Demand:
        """What the boom should be doing now, for the monitor, before the phase acts."""
        if self.phase not in ACTIVE:
            return Demand(active=False, moving=False, q_ref_rad=None)
        drilling = self.phase in (Phase.COLLAR, Phase.DRILL)
        if self.phase == Phase.MOVE and self._moves:
            try:
                q_d, _ = self._moves[self._move_k].sample(t_s - self._move_t0)
            except TrajectoryError:
                q_d = None
            return Demand(active=True, moving=True, q_ref_rad=q_d)
        return Demand(active=True, moving=False, q_ref_rad=self._q_hold, drilling=drilling)

    def _do_resume(self, fb: Feedback) -> None:
        resume_to = self._resume_phase
        if resume_to not in ACTIVE:
            self.phase = resume_to
            self._event(wire.Resumed(phase=resume_to.name))
            return
        self.fault_reason = ""
        sp = self.c.retract_setpoint_m
        moved_m = self._front_moved_m(fb, self._q_stopped)
        off_hold_m = self._front_moved_m(fb, self._q_hold)
        if off_hold_m is not None and off_hold_m > self.rig.safety.hold_envelope_m / 2:
            # the boom moved while stopped (sagged on its valves' leakage, or was moved): held
            # where it stands, not faulted for leaving the held pose (the envelope would stop it
            # at once, and again after every reset); before its front met the rock (APPROACH)
            # it goes back to its hole by a move planned from here, once the feed is back
            self._q_hold = None
            if resume_to == Phase.APPROACH:
                resume_to = Phase.RETRACT
                self._touched, self._backoff_to = False, None
        if (
            resume_to == Phase.MOVE
            and not self.paper_faithful
            and (fb.q7_m > sp or fb.rock_drill_m > sp)
        ):
            # an overlapped move stopped with the feed out: the feed comes back first and the
            # move is planned again from there, through the retract's own checks
            resume_to = Phase.RETRACT
            self._q_hold = None  # hold where the boom stands, not where the move was going
            self._touched = False
        if resume_to == Phase.MOVE and self._q_target is not None:
            assert self._face is not None
            moves, why = plan_moves(self.rig, self._face, fb.q, self._q_target)
            if moves is None:
                self._stop(Phase.FAULT, f"cannot resume the move: {why}")
                return
            self._moves, self._move_k = moves, 0
            # the feed's reserve out only where the new last leg keeps its margin with it
            self._reserve_out_m = self._reserve_out(moves, self._reserve_out_m)
        if resume_to == Phase.APPROACH:
            # the boom may have been moved while stopped: no collar until it has settled again,
            # with a fresh settle timeout; off the rock, the touch is read again when it comes
            self._settled, self._unsettled_s = False, 0.0
            if self._backoff_to is not None:  # backing off a slide: rest, then on with it
                self._backoff_after = self._t + 2.0 * self.rig.safety.valve_lag_s
                self._backoff_s = 0.0
            elif not fb.contact:  # off the rock: the touch is read again when it comes
                self._touched, self._q7_touch = False, None
            # (on the rock, the touch stands where it was read: a front that slid is still
            # caught by the travel since then, not read again at the slid spot)
        for pid in self._pids:
            pid.reset()
        self.monitor.forget()
        self.phase = resume_to
        if resume_to == Phase.MOVE:
            self._move_t0 = self._t
        self._event(wire.Resumed(phase=resume_to.name, moved_m=moved_m))

    def _front_moved_m(self, fb: Feedback, q_then: np.ndarray | None) -> float | None:
        """How far the feeder front (at the telescope's extension now) is from where ``q_then``
        put it, m; ``None`` without ``q_then`` or a reading."""
        if q_then is None or not np.all(np.isfinite(fb.q)):
            return None
        q7 = float(np.nan_to_num(fb.q7_m))
        now, then = self.rig.feeder_front_m(fb.q, q7), self.rig.feeder_front_m(q_then, q7)
        return round(float(np.linalg.norm(now - then)), 4)
