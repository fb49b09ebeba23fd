"""Algorithm 1's phases, one method each, ticked by :class:`~controller.sequencer.Sequencer`.

Each takes the cycle's feedback, its ``dt`` and the outputs to fill. Every boom joint is held by
its PID (paper eq. 17) on the planned trajectory in MOVE and on the held pose otherwise; a PID
fault stops the boom in the same cycle, and the phase then does nothing more.

``self.c`` is the rig file's ``[control]`` (:class:`~controller.rig_model.ControlConfig`). The
feed's places (``_contact_ext``, ``to_rock``, the zones) are feeder-telescope extensions in
metres along the feed (θ7), not distances in space; the boom's are joint values (rad, m). The
round's state the phases share (what each flag means) is listed in
:class:`~controller.sequencer.state.RoundState`.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np

from controller import wire
from controller.pid import VALVE_MAX, with_deadband
from controller.reach import check_holes, feed_reserve_m, reserve_held_m
from controller.rig_model import SCAN_STEP_DOWN_LAGS
from controller.sequencer.moves import plan_moves
from controller.sequencer.state import RoundState
from controller.sequencer.types import (
    ACTIVE,
    RUN_OUT_CLEARANCE_M,
    Feedback,
    HoleTarget,
    Outputs,
    Phase,
)
from controller.slide import Slide, slide_at_contact
from controller.tolerance import Verdict, along_across, kept_slide_verdict, verdict_at_contact
from controller.trajectory import JointMove, TrajectoryError
from controller.workspace import move_clearance, retracting_clearance

APPROACH_CONE = 2.0
"""An overlapped move's feed may run out towards the rock 1 m less for every 0.5 m the feeder
front is still off its place at the hole: a cone about the hole's axis, of half-angle 27° (tan =
1/2), its tip :data:`RUN_OUT_CLEARANCE_M` before the rock, so the front nears the rock only as it
comes over its hole, clear of a rough face's bumps (Trælen's: 0.1-0.2 m over a metre); if the
rock is met within the funnel, the feed holds there until the boom has settled, farther off the
boom stops. A 45° cone saved 0.15 s a hole on Trælen, but a scan 15 cm wrong then had the rock
met 5 cm off the hole (tests/jumbo/test_round.py)."""

RETRACT_SPEED_FRACTION = 0.5
"""An overlapped move counts on the feed coming back at half the speed it is commanded at (the
feeder telescope at the approach's fast speed, the rock drill at the rig file's air speed), and
the move checks it does: an axis behind that stops the boom (:meth:`Phases._feed_behind`)."""

RECOLLAR_CREEP_M = 0.01
"""Collaring again after a slide, the feed comes back at the approach's slow speed to this far
before where it first touched, and at the slower touch speed from there."""

SETTLE_FUNNEL_M = 0.005
"""Overlapped, a move hands over to APPROACH at its planned end once the feeder front is within
5 mm of its place at the hole (a third of the hold envelope), the joints still settling into
their tolerance: the feed runs on fast meanwhile, and goes no nearer the rock than the slow zone
until they have (on Trælen the joints reach 0.5 mrad 0.25-0.47 s after Ruckig's end)."""

FEED_SLACK_M = 0.01
"""How far behind that the feed may be before the boom stops: a centimetre (100 counts)."""


def collared(
    hole: HoleTarget, front_m: np.ndarray, q7_m: float, slid: Slide | None = None
) -> wire.HoleCollared:
    """The hole's collar as the controller measured it (the feeder front on the rock), split
    along and across the planned axis â, with the live tolerance verdict where the hole has a
    tolerance::

        d = planned − front,   e_along = d · â,   e_across = ‖d − e_along â‖

    ``slid``: a slide kept at this touch (``controller/slide.py``). The encoders do not see it:
    a ``within`` it could take past the tolerance is ``at risk``. With its size and the scan's
    way down the facet ``û`` it is the vector ``s û`` (``slide_m``), and the collar error with it
    ``e_slid = ‖planned − (front + s û)‖``; the verdict does not lean on that estimate."""
    d = np.array(hole.collar_m) - front_m
    e = float(np.linalg.norm(d))
    slide = e_slid = None
    if slid is not None and slid.lateral_m is not None and hole.downslope is not None:
        slide = slid.lateral_m * np.asarray(hole.downslope, dtype=np.float64)
        e_slid = float(np.linalg.norm(d - slide))
    along, across = along_across(d, hole.collar_m, hole.toe_m)
    verdict: Verdict | None = None
    why = ""
    if hole.tolerance_m is not None:
        verdict, why = verdict_at_contact(e, along, hole.tolerance_m, hole.registration_sigma_m)
        if slid is not None and verdict == "within":
            verdict, why = kept_slide_verdict(e, hole.tolerance_m, hole.registration_sigma_m, slid)
        if e_slid is not None:
            why += f"; with the slide placed down the scanned facet, about {e_slid * 1e3:.0f} mm"
    return wire.HoleCollared(
        hole=hole.id,
        collar_rig_m=wire.vec3(front_m),
        deviation_m=wire.vec3(d),
        e_m=e,
        feeder_telescope_m=q7_m,
        e_along_m=along,
        e_across_m=across,
        slide_m=None if slide is None else wire.vec3(slide),
        e_slid_m=e_slid,
        tolerance_m=hole.tolerance_m,
        verdict=verdict,
        reason=why,
    )


def touched_at_m(fb: Feedback) -> float:
    """The telescope's reading where the front touched: of the machine cycle whose contact
    switch first closed, when the CAN adapter has it, else the reading now. A controller
    cycle that came late (the machine's frames of several cycles drained at once) still
    measures the travel on since the touch from the touch."""
    at = fb.q7_at_contact_m
    return fb.q7_m if at is None or not math.isfinite(at) else at


class Phases(RoundState):
    """RETRACT, (plan), MOVE, APPROACH, COLLAR, DRILL, RETRACT_DRILL."""

    def _retract(self, fb: Feedback, dt: float, out: Outputs) -> None:
        """RETRACT: the boom held, the feed back to its setpoints; then the next hole is planned
        (overlapped: as soon as the bit is :attr:`bit_clear_m` out, the feed still coming back)."""
        self._hold_boom(fb, dt, out)
        if self.phase not in ACTIVE:
            return  # a PID fault stopped the boom in this cycle
        if self._retract_feed(fb, out):
            self._plan_next(fb, 0.0, 0.0)
        elif not self.paper_faithful and self._bit_out_m(fb) >= self.c.bit_clear_m:
            # overlapped: the boom may go while the feed still comes back (if the move allows)
            self._plan_next(fb, max(fb.q7_m, 0.0), max(fb.rock_drill_m, 0.0))

    def _retract_feed(self, fb: Feedback, out: Outputs) -> bool:
        """Feeder telescope and rock drill back towards their setpoints, together; True when both
        are there (Algorithm 1's retract)."""
        done7 = fb.q7_m <= self.c.retract_setpoint_m
        done_rd = fb.rock_drill_m <= self.c.retract_setpoint_m
        out.valves[6] = 0 if done7 else self._q7_velocity_valve(-self.c.approach_fast_m_s)
        out.valves[7] = 0 if done_rd else -int(VALVE_MAX)
        return done7 and done_rd

    def _bit_out_m(self, fb: Feedback) -> float:
        """How far the bit's tip is back out of the last hole along its axis, from the encoders:
        the feeder telescope's retreat since contact less the rock drill's travel since then,

            out = (θ7_contact − θ7) − (r − r_contact)

        (negative: the bit is still in the hole; no contact yet in this round: −∞)."""
        if self._q7_contact is None:
            return -math.inf
        return (self._q7_contact - fb.q7_m) - (fb.rock_drill_m - self._drill_r0)

    def _feed_speeds_m_s(self) -> tuple[float, float]:
        """The feeder telescope's and the rock drill's retraction an overlapped move counts on."""
        f = RETRACT_SPEED_FRACTION
        return f * self.c.approach_fast_m_s, f * self.c.rock_drill_feed_m_s

    def _plan_next(self, fb: Feedback, q7_out_m: float, drill_out_m: float) -> None:
        """Algorithm 1's 'request the next hole, IK, trajectory', skipping what cannot be drilled.

        ``q7_out_m``, ``drill_out_m`` > 0 (overlapped phases): the feed is still that far out; the
        move starts only if it keeps the workspace margin while the feed comes back
        (:func:`~controller.workspace.retracting_clearance`), else the plan is kept for the next
        cycle's try."""
        assert self._face is not None
        while self.index < len(self.holes):
            hole = self.holes[self.index]
            if self._planned is None or self._planned[0] != self.index:
                planned = self._plan_hole(hole, fb.q)
                if isinstance(planned, str):
                    self._skip(hole, planned)
                    continue
                self._planned = (self.index, *planned)
            _, q_target, moves, contact_ext, reserve_out = self._planned
            if q7_out_m + drill_out_m > self.c.retract_setpoint_m:
                v7, vr = self._feed_speeds_m_s()
                clear = retracting_clearance(
                    self.rig, self._face, moves, q7_out_m, drill_out_m, v7, vr
                )
                if clear < self.c.workspace_margin_m:
                    return  # not yet: the feed is still too far out for this move
            self._feed_out0 = (q7_out_m, drill_out_m)
            self._ran_out = False
            self._reserve_out_m = reserve_out
            self._planned = None
            self._q_target, self._moves, self._move_k = q_target, moves, 0
            # the telescope's extension at contact: the planned collar's, moved to the scanned
            # rock along the axis when a face scan says where it is (feed axis = hole axis here);
            # the paper's Algorithm 1 knew nothing of the rock before contact
            scanned = (
                self._scan_trusted and hole.rock_along_m is not None and not self.paper_faithful
            )
            self._by_scan, self._touched, self._q7_touch = scanned, False, None
            self._touches, self._backoff_to, self._recollar_m_s = 1, None, None
            self._slide_kept = None
            self._feed_speed_m_s = self._touch_m_s = 0.0
            self._contact_ext = contact_ext + ((hole.rock_along_m or 0.0) if scanned else 0.0)
            self._slow_zone_m = (
                self.c.approach_slow_zone_scanned_m if scanned else self.c.approach_slow_zone_m
            )
            slope = hole.slope_deg  # unknown (a scan that gave no plane there): maybe steep
            self._creep_contact = scanned and (
                slope is None or slope >= self.c.contact_creep_slope_deg
            )
            move_s = sum(m.duration_s for m in moves)
            self._event(
                wire.HoleStarted(
                    hole=hole.id,
                    joints=tuple(float(v) for v in q_target),
                    move_s=move_s,
                    remaining_s=self._remaining_s(),
                )
            )
            self._enter(Phase.MOVE, self._t)
            return
        if not self._retract_feed(fb, Outputs()):
            return  # no hole left: the round ends with the feed back
        self.phase = Phase.DONE
        self._event(
            wire.RoundFinished(
                round=self.round_id or "",
                drilled=tuple(self.drilled),
                skipped=tuple(wire.SkippedHole(**s) for s in self.skipped),
            )
        )

    def _plan_hole(
        self, hole: HoleTarget, q_from: np.ndarray
    ) -> tuple[np.ndarray, list[JointMove], float, float] | str:
        """The hole's joints, move, telescope extension at contact (on the planned collar) and
        the reserve the feed runs out by in the move (:meth:`_reserve_out`); or why the hole
        cannot be drilled. Overlapped, from the feed reserve's standoff where the boom reaches
        it (:func:`~controller.reach.check_holes`)."""
        assert self._face is not None
        reserve = feed_reserve_m(self.rig, self.paper_faithful)
        [reach] = check_holes(
            self.rig,
            [hole.id],
            np.array([hole.collar_m]),
            np.array([hole.toe_m]),
            reserve_m=reserve,
        )
        if not reach.reachable:
            return f"not reachable: {reach.reason}"
        q_target = np.array(reach.joints)
        moves, why = plan_moves(self.rig, self._face, q_from, q_target)
        if moves is None:
            return why
        held = reserve_held_m(self.rig, reach, reserve)
        return q_target, moves, reach.feeder_telescope_m, self._reserve_out(moves, held)

    def _reserve_out(self, moves: list[JointMove], reserve_m: float) -> float:
        """How far the feed may run out anywhere in the move's last leg (overlapped): the
        hole's feed reserve ``reserve_m``, ``e_r = e_c − clearance`` (``e_c`` the extension at
        contact on the planned collar), where the front stands the approach clearance before
        the collar as it would at the nominal standoff; 0 unless the leg keeps the workspace
        margin over the face model with the feed that far out
        (:func:`~controller.workspace.move_clearance`)."""
        if self.paper_faithful or reserve_m <= 0.0:
            return 0.0
        assert self._face is not None
        # looked at with the feed out by the reserve, the slack it may be past it by before it
        # has first run out (its coast past it through the model's valve lag: 8 mm), and the
        # rock drill within its setpoint
        out_m = reserve_m + FEED_SLACK_M + self.c.retract_setpoint_m
        clear, _ = move_clearance(self.rig, self._face, moves[-1], out_m)
        return reserve_m if clear >= self.c.workspace_margin_m else 0.0

    def _move(self, fb: Feedback, dt: float, out: Outputs) -> None:
        """MOVE: each leg of the planned trajectory tracked by the PIDs; overlapped, the feed
        comes back during its start and runs out towards the rock during its end
        (:meth:`_overlap_feed`). A touch of the rock stops the boom, unless it is the run-out's
        within the funnel. Hands over to APPROACH at the last leg's end (overlapped: once the
        front is within :data:`SETTLE_FUNNEL_M` of its place)."""
        move = self._moves[self._move_k]
        if fb.contact:
            off_m = self._front_off_m(fb)
            if not self._touched and self._by_scan:
                # the rock stood out where the scan said it was not: met at the scan's speed at
                # most, as in the approach, so no later hole of this round is approached by the
                # scan (nor this one, resumed after the faults below)
                self._distrust_scan(fb.q7_m - self._contact_ext)
            if not (self._feeding_out or self._touched):
                self._stop(Phase.FAULT, "feeder front touched the rock during a move")
                return
            if off_m > self.c.approach_funnel_m:
                self._stop(
                    Phase.FAULT,
                    f"feeder front met the rock {off_m:.3f} m off its hole during the move's end",
                )
                return
            if not self._touched:
                self._q7_touch, self._touch_m_s = touched_at_m(fb), self._feed_speed_m_s
            self._touched = True  # the feed holds on the rock until the boom has settled
        if not self.paper_faithful:
            behind = self._feed_behind(fb)
            if behind:
                self._stop(Phase.FAULT, behind)
                return
        t_rel = self._t - self._move_t0
        # Feed-forward (eq. 17's k_ff θ̇_d) of the velocity one valve lag ahead, overlapped:
        # through a first-order lag τ the axis moves at what was asked τ earlier.
        lead_s = 0.0 if self.paper_faithful else self.rig.safety.valve_lag_s
        try:
            q_d, _ = move.sample(t_rel)
            _, v_d = move.sample(t_rel + lead_s)
        except TrajectoryError as exc:
            self._stop(Phase.FAULT, str(exc))
            return
        self._track(q_d, v_d, fb, dt, out)
        if self.phase not in ACTIVE:
            return  # a PID fault stopped the boom in this cycle
        if not self.paper_faithful:
            self._overlap_feed(fb, out)
        if t_rel < move.duration_s:
            return
        settled = bool(np.all(np.abs(move.q_target - fb.q) <= self.rig.joint_tolerance))
        feed_ready = self._retract_feed(fb, Outputs()) or self._feeding_out
        last_leg = self._move_k + 1 == len(self._moves)
        funnel = not self.paper_faithful and last_leg and self._front_off_m(fb) <= SETTLE_FUNNEL_M
        if (settled or funnel) and (self.paper_faithful or feed_ready):
            if not last_leg:
                self._move_k += 1
                self._move_t0 = self._t
            else:
                self._q_hold = self._q_target
                # the settle timeout runs on from the move's end, as if still in MOVE
                self._settled, self._unsettled_s = settled, t_rel - move.duration_s
                self._enter(Phase.APPROACH, self._t)
        elif t_rel > move.duration_s + self.c.settle_timeout_s:
            self._stop(
                Phase.FAULT,
                f"joints did not settle within {self.c.settle_timeout_s} s of the move's end"
                if not settled
                else f"the feed was not back within {self.c.settle_timeout_s} s of the move's end",
            )

    def _front_off_m(self, fb: Feedback) -> float:
        """How far the feeder front (at zero extension) is from its place at the hole."""
        assert self._q_target is not None
        return float(
            np.linalg.norm(
                self.rig.feeder_front_m(fb.q, 0.0) - self.rig.feeder_front_m(self._q_target, 0.0)
            )
        )

    def _feed_behind(self, fb: Feedback) -> str:
        """Why the feed is behind what the overlapped move counted on (``""``: it is not): each
        axis no farther out than ``max(0, out₀ − v t) + FEED_SLACK_M`` (the feeder telescope not
        once it has run out again towards the next hole)."""
        q7_0, rd_0 = self._feed_out0
        if q7_0 + rd_0 <= self.c.retract_setpoint_m:
            return ""
        v7, vr = self._feed_speeds_m_s()
        t = self._t - self._move_t0 if self._move_k == 0 else math.inf
        if fb.rock_drill_m > max(0.0, rd_0 - vr * t) + FEED_SLACK_M:
            return (
                f"the rock drill is {fb.rock_drill_m:.3f} m out {t:.2f} s into the move; the "
                "move counted on it coming back at half its speed"
            )
        if not self._ran_out and fb.q7_m > max(0.0, q7_0 - v7 * t) + FEED_SLACK_M:
            return (
                f"the feeder telescope is {fb.q7_m:.3f} m out {t:.2f} s into the move; the move "
                "counted on it coming back at half its speed"
            )
        return ""

    def _overlap_feed(self, fb: Feedback, out: Outputs) -> None:
        """The feed during an overlapped move. It finishes coming back at the move's start. In
        the last leg, once the rock drill is back, the feeder telescope runs out at the fast
        speed (the scan's, :meth:`_fast_m_s`, where a trusted scan says where the rock is: a rock
        standing out unseen is met at that speed at most) inside a cone about the hole: with the
        feeder front ``off`` from its place at the hole, it may be out by at most

            e_allow = max(e_fast − APPROACH_CONE (off − approach_funnel_m), min(e_fast, e_r)),

        ``e_fast`` the extension :data:`RUN_OUT_CLEARANCE_M` (or the slow zone, if farther)
        before the rock (never nearer: that waits for the joints to settle, in APPROACH), and
        ``e_r`` the hole's feed reserve where the leg keeps its margin with it out
        (:meth:`_reserve_out`), anywhere in the leg."""
        self._feeding_out = False
        self._retract_feed(fb, out)  # the feed comes back, unless it runs out below
        last_leg = self._move_k + 1 == len(self._moves)
        if not last_leg or fb.rock_drill_m > self.c.retract_setpoint_m:
            return
        off_m = self._front_off_m(fb)
        if self._touched:
            self._feeding_out = True
            out.valves[6] = 0  # on the rock already: the approach goes on once the boom settled
            return
        e_fast = self._contact_ext - max(self._slow_zone_m, RUN_OUT_CLEARANCE_M)
        e_allow = e_fast - APPROACH_CONE * max(0.0, off_m - self.c.approach_funnel_m)
        e_allow = max(e_allow, min(e_fast, self._reserve_out_m))
        if e_allow <= 0.0:
            return
        lag = self.rig.safety.valve_lag_s
        if not self._ran_out and fb.q7_m > e_allow + FEED_SLACK_M:
            # still out beyond it (a short hole: the bit out before the telescope was back):
            # back towards it, and watched as the move counted on it coming back
            back = max((e_allow - fb.q7_m) / (2.0 * lag), -self.c.approach_fast_m_s)
            out.valves[6] = self._q7_velocity_valve(back)
            return
        self._feeding_out = self._ran_out = True
        # towards e_allow at a speed that falls with the distance left (two valve lags to go);
        # held, never thrown back, once past it. Through the lag it coasts a little past (from
        # the scan's 0.20 m/s: 2 mm at the simulator's 0.15 s, 8 mm at the model's 0.2 s, 25 mm
        # at 0.3 s), always less than the approach itself coasts into the slow zone from its
        # fast speed (18, 24, 36 mm)
        speed = min(self._fast_m_s(), max(0.0, e_allow - fb.q7_m) / (2.0 * lag))
        self._feed_speed_m_s = speed
        out.valves[6] = self._q7_velocity_valve(speed)

    def _approach(self, fb: Feedback, dt: float, out: Outputs) -> None:
        """APPROACH (Algorithm 1's 'extend the feeder telescope until contact'): the boom held,
        the telescope out fast to its slow zone, slow in it (creeping on a steep scanned facet),
        until the front touches and the feed pressure builds; a slide on the touch backs off
        and collars again, slower (:mod:`controller.slide`). Then COLLAR."""
        c_slow = self.c.approach_slow_m_s
        self._hold_boom(fb, dt, out)
        if self.phase not in ACTIVE:
            return  # a PID fault stopped the boom in this cycle
        hole = self.holes[self.index]
        to_rock = self._contact_ext - fb.q7_m
        if self._backoff_to is not None:
            if self._t < self._backoff_after:  # the feed comes to rest on the rock first
                out.valves[6] = 0
                return
            if fb.q7_m > self._backoff_to or fb.contact:  # off the rock first
                self._backoff_s += dt
                if self._backoff_s > self.c.settle_timeout_s:
                    self._stop(
                        Phase.FAULT,
                        f"the feeder front did not leave the rock within "
                        f"{self.c.settle_timeout_s} s of backing off a slide",
                    )
                    return
                out.valves[6] = self._q7_velocity_valve(-self.c.approach_slow_m_s)
                return
            self._backoff_to, self._touched, self._q7_touch = None, False, None
        if fb.contact and not self._touched:
            self._touched = True
            self._q7_touch, self._touch_m_s = touched_at_m(fb), self._feed_speed_m_s
            if self._by_scan and to_rock > self._slow_zone_m:
                # the rock was met before the scan said it would be, at the fast speed: the
                # scan is wrong here, so no later hole of this round is approached by it
                self._distrust_scan(-to_rock)
        if not self._settled:
            assert self._q_hold is not None
            self._settled = bool(np.all(np.abs(self._q_hold - fb.q) <= self.rig.joint_tolerance))
        if not self._settled:
            self._unsettled_s += dt
            if self._unsettled_s > self.c.settle_timeout_s:
                self._stop(
                    Phase.FAULT,
                    f"joints did not settle within {self.c.settle_timeout_s} s of the move's end",
                )
                return
            if fb.contact or to_rock <= self._slow_zone_m:
                out.valves[6] = 0  # no nearer the rock, and no collaring, until they have
                return
        if fb.contact and fb.feed_pressure_bar >= self.c.contact_pressure_bar:
            if not self.paper_faithful and self._slid(hole, fb):
                return
            front = self.rig.feeder_front_m(fb.q, fb.q7_m)
            self._event(collared(hole, front, fb.q7_m, self._slide_kept))
            self._drill_r0 = fb.rock_drill_m
            self._q7_contact = fb.q7_m
            self._collar_rig_m = front
            self._enter(Phase.COLLAR, self._t)
            return
        if fb.q7_m >= self.rig.feeder_telescope.max - self.c.retract_setpoint_m:
            self._skip(hole, "no contact with the face within the feeder telescope's reach")
            self._enter(Phase.RETRACT, self._t)
            return
        if fb.contact:  # touching, the pressure not yet built: on at the creep, never faster
            speed = self.c.contact_creep_m_s if self._creep_contact else self.c.approach_slow_m_s
        elif to_rock > self._slow_zone_m:
            scan_run = to_rock > self._slow_zone_m + self._brake_m() and self._in_place(fb)
            speed = self._fast_m_s() if scan_run else self.c.approach_fast_m_s
        elif self._creep_contact and to_rock <= self.c.contact_creep_zone_m:
            speed = self.c.contact_creep_m_s  # a steep facet: touch it gently, it slides less
        else:
            speed = self.c.approach_slow_m_s
        if self._recollar_m_s is not None:  # collaring again: slow, the last centimetre slower
            slow = self._recollar_m_s if fb.q7_m >= self._recollar_from else c_slow
            speed = min(speed, slow)
        self._feed_speed_m_s = speed
        out.valves[6] = self._q7_velocity_valve(speed)

    def _fast_m_s(self) -> float:
        """The feeder telescope's speed on to its slow zone: the scan's (``approach_scanned_m_s``)
        where a trusted face scan says where the rock is, else the approach's fast speed."""
        scanned = self.c.approach_scanned_m_s
        if scanned is None or not (self._by_scan and self._scan_trusted):  # (paper: never by scan)
            return self.c.approach_fast_m_s
        return scanned

    def _brake_m(self) -> float:
        """How far before its slow zone the feed steps down from the scan's speed to the fast
        one: three valve lags' travel at the fast speed, ``3 τ v_fast`` (none without the scan's
        speed). Through a first-order lag the speed's excess decays as ``e^(−t/τ)``; over 9 cm
        from 0.20 to 0.15 m/s the feed enters the zone within 7 % of the step at the model's
        lag (0.7 mm more coast into the zone), 18 % at 1.5× it (2.7 mm), 3 % at the simulator's
        (:func:`~controller.rig_model.scan_speed_at_zone_m_s`, which the rig file's zones are
        checked with)."""
        if self._fast_m_s() <= self.c.approach_fast_m_s:
            return 0.0
        return SCAN_STEP_DOWN_LAGS * self.rig.safety.valve_lag_s * self.c.approach_fast_m_s

    def _in_place(self, fb: Feedback) -> bool:
        """The joints settled, or the feeder front within :data:`SETTLE_FUNNEL_M` of its place
        at the hole (as a move hands over): the scan's speed is for the hole's own axis, not for
        a boom still off it (a resume after the boom was moved)."""
        return self._settled or self._front_off_m(fb) <= SETTLE_FUNNEL_M

    def _slid(self, hole: HoleTarget, fb: Feedback) -> bool:
        """With the feed pressure built: did the front slide on its touch beyond what the hole
        allows (``controller/slide.py``)? Then it backs off and collars again, slower, or once
        the tries are spent the hole is skipped with the reason; ``True`` in both cases."""
        touch = fb.q7_m if self._q7_touch is None else self._q7_touch
        c = self.c
        # the touch's reading may be a frame older than the touch: that much travel is allowed
        allowed = c.slide_travel_m + self._touch_m_s * c.feedback_period_s
        slope = hole.slope_deg if self._scan_trusted else None  # a scan found wrong: unknown
        slide = slide_at_contact(
            fb.q7_m - touch, slope, hole.tolerance_m, allowed, c.slide_limit_m, c.seat_give_m
        )
        if slide is None:
            return False
        spent = self._touches > c.recollar_tries
        # tries spent: a slide beyond the limit even at its least skips the hole; any other
        # (of unknown size, or perhaps within) is drilled from this last, slowest touch, and
        # its event says so
        action: Literal["recollar", "kept", "skip"] = (
            "kept"
            if not slide.beyond or (spent and not slide.surely_beyond)
            else "skip"
            if spent
            else "recollar"
        )
        self._event(
            wire.HoleSlid(
                hole=hole.id,
                attempt=self._touches,
                travel_m=slide.travel_m,
                lateral_m=slide.lateral_m,
                limit_m=slide.limit_m,
                action=action,
            )
        )
        if action == "kept":
            self._slide_kept = slide
            return False
        if action == "skip":
            assert slide.least_m is not None  # surely beyond
            about = (
                "of a size the scan's slope cannot tell"
                if slide.lateral_m is None  # a facet scanned nearly square
                else f"about {slide.lateral_m * 100:.1f} cm sideways"
            )
            sideways = f"{about}, at least {slide.least_m * 100:.1f} cm"
            touches = "its touch" if self._touches == 1 else f"each of its {self._touches} touches"
            self._skip(
                hole,
                f"the feeder front slid on {touches} of the rock (the last: "
                f"{slide.travel_m * 1000:.0f} mm of telescope travel, {sideways}; this hole "
                f"allows {slide.limit_m * 100:.1f} cm)",
            )
            self._q7_contact, self._drill_r0 = fb.q7_m, fb.rock_drill_m  # the bit is at the rock
            self._enter(Phase.RETRACT, self._t)
            return True
        self._touches += 1
        self._backoff_to = max(touch - c.recollar_backoff_m, c.retract_setpoint_m)
        # two valve lags at rest before it backs off: no valve thrown from forward to reverse
        self._backoff_after = self._t + 2.0 * self.rig.safety.valve_lag_s
        self._backoff_s = 0.0
        self._recollar_from = touch - RECOLLAR_CREEP_M
        self._recollar_m_s = min(
            c.contact_creep_m_s, max(0.5 * self._touch_m_s, 0.25 * c.contact_creep_m_s)
        )
        return True

    def _drilling_outputs(self, fb: Feedback, dt: float, out: Outputs, feed: float) -> float:
        """The drill's outputs; the depth drilled so far (−inf when a PID fault stopped it)."""
        self._hold_boom(fb, dt, out)
        if self.phase not in ACTIVE:
            return -math.inf  # a PID fault stopped the boom in this cycle
        out.percussion = out.rotation = out.flushing = True
        out.valves[6] = with_deadband(self.c.telescope_hold * VALVE_MAX, self.c.valve_deadband)
        out.valves[7] = round(feed * VALVE_MAX)
        return fb.rock_drill_m - self._drill_r0

    def _collar(self, fb: Feedback, dt: float, out: Outputs) -> None:
        """COLLAR: percussion and rotation on, the rock drill fed at ``collar_feed`` of its
        speed for the first ``collar_depth_m``; then DRILL."""
        self._rock_s += dt
        if self._drilling_outputs(fb, dt, out, self.c.collar_feed) >= self.c.collar_depth_m:
            self._enter(Phase.DRILL, self._t)

    def _drill(self, fb: Feedback, dt: float, out: Outputs) -> None:
        """DRILL: the rock drill fed at full speed to the hole's depth; then RETRACT_DRILL."""
        hole = self.holes[self.index]
        self._rock_s += dt
        depth = self._drilling_outputs(fb, dt, out, 1.0)
        if not depth >= hole.length_m:  # NaN included: never drilled by a reading that is none
            return
        # The controller's own as-drilled estimate (encoders + model): collar where the feed met
        # the rock, toe along the feeder axis x_slew = T[:3, 0] at the drilled depth, as the
        # calibrated feed force bends it about the collar.
        axis = self.rig.drilling_axis(self.rig.pose(fb.q)[:3, 0], self._collar_rig_m)
        toe = self._collar_rig_m + depth * axis
        self._event(
            wire.HoleDrilled(
                hole=hole.id,
                depth_m=depth,
                collar_rig_m=wire.vec3(self._collar_rig_m),
                toe_rig_m=wire.vec3(toe),
            )
        )
        self.drilled.append(hole.id)
        self._rock_m += depth
        self._enter(Phase.RETRACT_DRILL, self._t)

    def _retract_drill(self, fb: Feedback, dt: float, out: Outputs) -> None:
        """RETRACT_DRILL: the rock drill back to its setpoint (overlapped: with the telescope,
        only until the bit is out of the hole); then the next hole's RETRACT."""
        self._hold_boom(fb, dt, out)
        if self.phase not in ACTIVE:
            return  # a PID fault stopped the boom in this cycle
        if self.paper_faithful:
            if fb.rock_drill_m <= self.c.retract_setpoint_m:
                self.index += 1
                self._enter(Phase.RETRACT, self._t)
                return
            out.valves[7] = -int(VALVE_MAX)
            return
        # overlapped: feeder telescope and rock drill come back together; once the bit is out
        # of the hole, the retract phase goes on while the next move may start
        self._retract_feed(fb, out)
        if self._bit_out_m(fb) >= self.c.bit_clear_m:
            self.index += 1
            self._enter(Phase.RETRACT, self._t)

    # ----- the boom's servo ------------------------------------------------------------------
    def _track(
        self, q_d: np.ndarray, v_d: np.ndarray, fb: Feedback, dt: float, out: Outputs
    ) -> None:
        for j, pid in enumerate(self._pids):
            u = pid.update(float(q_d[j]), float(v_d[j]), float(fb.q[j]), dt)
            if pid.fault:
                self._stop(Phase.FAULT, f"{self.rig.joints[j].name}: {pid.fault}")
                return
            out.valves[j] = with_deadband(u, self.c.valve_deadband)

    def _hold_boom(self, fb: Feedback, dt: float, out: Outputs) -> None:
        if self._q_hold is None:
            self._q_hold = fb.q.copy()
        self._track(self._q_hold, np.zeros(len(self._pids)), fb, dt, out)

    def _q7_velocity_valve(self, v_m_s: float) -> int:
        return with_deadband(
            v_m_s / self.rig.feeder_telescope.valve_velocity_max * VALVE_MAX, self.c.valve_deadband
        )
