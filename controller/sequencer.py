"""Algorithm 1 of the paper as a pure state machine, ticked at a fixed rate with time as an argument.

    for each hole:
      RETRACT        feeder telescope and rock drill back to their retract setpoints
      (plan)         IK for the hole, a Ruckig move, the workspace check (else skip the hole)
      MOVE           sample θ_d(t), θ̇_d(t) → PID + feed-forward per joint, until |θ_t − θ_c| ≤ θ_tol
      APPROACH       extend the feeder telescope, fast then creeping, until the front is on the rock
      COLLAR         percussion, rotation, flushing on; feed slowly for the collaring depth
      DRILL          feed to the hole's depth
      RETRACT_DRILL  rock drill back to its start; next hole

Safety first: every tick, in every phase, the :class:`~controller.safety.SafetyMonitor` checks
the machine against what is commanded before the phase acts; a trip stops the boom in that same
cycle (valves 0, motion enable off) and the phase cannot override it. The e-stop (the machine's
button or the operator's command) latches in any phase, idle and done included; only
:meth:`Sequencer.reset` clears it, and a reset moves nothing (afterwards: idle, or paused with
the round to resume). :meth:`Sequencer.abort` ends the round in every state, a latched e-stop
included. A machine in manual gets no valve commands at all. Rock contact during a move is a
fault. A hole that cannot be reached, moved to without entering the workspace margin, or
collared, is skipped with its reason and the round goes on.

Outputs are valve commands in ±10000 for the seven joints and the rock-drill feed, and the drill
functions. Events (round and hole transitions) queue in :attr:`Sequencer.events`.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from controller.errors import RoundError
from controller.kinematics import fk
from controller.model import RigModel
from controller.pid import PID, VALVE_MAX, with_deadband
from controller.reach import check_holes
from controller.safety import Demand, SafetyMonitor, StopKind
from controller.schema import EventKind
from controller.trajectory import JointMove, TrajectoryError, plan_move
from controller.workspace import FaceModel, fit_face, move_clearance

_VIA_BACK_OFF_M = 0.6


class Phase(enum.IntEnum):
    IDLE = 0
    RETRACT = 1
    MOVE = 3
    APPROACH = 4
    COLLAR = 5
    DRILL = 6
    RETRACT_DRILL = 7
    PAUSED = 8
    ESTOP = 9
    FAULT = 10
    DONE = 11
    ABORTED = 12


ACTIVE = {Phase.RETRACT, Phase.MOVE, Phase.APPROACH, Phase.COLLAR, Phase.DRILL, Phase.RETRACT_DRILL}
STOPPED = {Phase.PAUSED, Phase.ESTOP, Phase.FAULT}


@dataclass(frozen=True)
class Feedback:
    """What the machine last said, as the CAN adapter saw it."""

    q: np.ndarray
    """Joints 1–6, rad and m."""
    q7_m: float
    rock_drill_m: float
    feed_pressure_bar: float
    contact: bool
    estop: bool
    auto_mode: bool
    hydraulics_on: bool
    fresh: bool
    """Every feedback frame within the timeout and the machine's alive counter moving."""
    stale_reason: str = ""
    sample_t_s: float | None = None
    """The positions' sample time on the controller's clock (``None``: now)."""
    machine_t_s: float | None = None
    """The same on the machine's own clock, its cycle count × period (exact differences)."""
    sample_x: np.ndarray | None = None
    """That sample's 8 axes (joints 1–7, rock drill) from one machine cycle's frames, for the
    safety monitor's rates (``None``: the fields above)."""


@dataclass
class Outputs:
    valves: list[int] = field(default_factory=lambda: [0] * 8)
    """Joints 1–7 and the rock-drill feed, ±10000."""
    percussion: bool = False
    rotation: bool = False
    flushing: bool = False
    send_valves: bool = True
    """False in manual mode: the operator's controls own the valves."""
    motion_enable: bool = False
    """Pilot pressure to the valves (CtrlHeartbeat.motion_enable): on only while a phase moves
    the machine and no check has tripped; off, the machine's load-holding valves lock every
    cylinder whatever a spool does (a stuck valve included)."""
    phase: Phase = Phase.IDLE


@dataclass(frozen=True)
class HoleTarget:
    id: str
    collar_m: tuple[float, float, float]
    toe_m: tuple[float, float, float]

    @property
    def length_m(self) -> float:
        return math.dist(self.collar_m, self.toe_m)


class Sequencer:
    def __init__(self, rig: RigModel) -> None:
        self.rig = rig
        self.c = rig.control
        self.phase = Phase.IDLE
        self.events: list[dict[str, Any]] = []
        self.round_id: str | None = None
        self.holes: list[HoleTarget] = []
        self.index = 0
        self.drilled: list[str] = []
        self.skipped: list[dict[str, str]] = []
        self.fault_reason = ""
        self._resume_phase = Phase.IDLE
        self._resume_requested = False
        self._operator_estop = False
        self._operator_estop_reason = "operator e-stop"
        self._pause_requested = False
        self._pause_reason = "operator pause"
        self._pids = [PID(j.pid) for j in rig.joints]
        self.monitor = SafetyMonitor(rig)
        self._last_t: float | None = None
        self._t = 0.0
        self._face: FaceModel | None = None
        self._moves: list[JointMove] = []
        self._move_k = 0
        self._move_t0 = 0.0
        self._q_hold: np.ndarray | None = None
        self._q_target: np.ndarray | None = None
        self._contact_ext = 0.0
        self._drill_r0 = 0.0
        self._collar_rig_m = np.zeros(3)

    # ----- operator commands ----------------------------------------------------------------
    def start(self, round_id: str, holes: list[HoleTarget]) -> None:
        if not self.can_start:
            raise RoundError(f"a round ({self.round_id}) is already running")
        if not holes:
            raise RoundError("a round needs at least one hole")
        self.round_id, self.holes, self.index = round_id, list(holes), 0
        self.drilled, self.skipped, self.fault_reason = [], [], ""
        self._q_hold = self._q_target = None
        self._face = fit_face(
            np.array([h.collar_m for h in holes]), np.array([h.toe_m for h in holes])
        )
        self.monitor.forget()
        self._enter(Phase.RETRACT, self._t)
        self._event(
            EventKind.ROUND_STARTED,
            round=round_id,
            holes=[{"id": h.id, "collar": list(h.collar_m), "toe": list(h.toe_m)} for h in holes],
        )

    def restore(
        self,
        round_id: str,
        holes: list[HoleTarget],
        drilled: list[str],
        skipped: list[dict[str, str]],
    ) -> None:
        """Come back from a journal: the round paused, its finished holes never drilled again.

        Holes already drilled or skipped are dropped; a hole that was in progress when the
        controller stopped is drilled again from its start (it was not finished). ``resume``
        retracts the feed and goes on with the next undrilled hole.
        """
        done = set(drilled) | {s["id"] for s in skipped}
        self.round_id = round_id
        self.holes = [h for h in holes if h.id not in done]
        self.index = 0
        self.drilled, self.skipped = list(drilled), list(skipped)
        self._face = fit_face(
            np.array([h.collar_m for h in holes]), np.array([h.toe_m for h in holes])
        )
        self._resume_phase = Phase.RETRACT if self.holes else Phase.DONE
        self.phase = Phase.PAUSED
        self.fault_reason = "restarted from the journal: resume to continue"
        self._event(
            EventKind.ROUND_RESTORED,
            round=round_id,
            drilled=list(drilled),
            skipped=list(skipped),
            remaining=[h.id for h in self.holes],
        )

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
        self._event(EventKind.ROUND_ABORTED, round=self.round_id, drilled=list(self.drilled))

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
        self._event(EventKind.RESET, phase=self.phase.name)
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
                self._event(
                    EventKind.SUPERVISION_LOST, timeout_s=self.rig.safety.supervision_timeout_s
                )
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

    # ----- phases --------------------------------------------------------------------------
    def _retract(self, fb: Feedback, dt: float, out: Outputs) -> None:
        self._hold_boom(fb, dt, out)
        if self.phase not in ACTIVE:
            return  # a PID fault stopped the boom in this cycle
        done7 = fb.q7_m <= self.c.retract_setpoint_m
        done_rd = fb.rock_drill_m <= self.c.retract_setpoint_m
        out.valves[6] = 0 if done7 else self._q7_velocity_valve(-self.c.approach_fast_m_s)
        out.valves[7] = 0 if done_rd else -int(VALVE_MAX)
        if done7 and done_rd:
            self._plan_next(fb, out)

    def _plan_next(self, fb: Feedback, out: Outputs) -> None:
        """Algorithm 1's 'request the next hole, IK, trajectory', skipping what cannot be drilled."""
        if self.phase not in ACTIVE:
            return  # stopped in this cycle (a PID fault): nothing moves on
        while self.index < len(self.holes):
            hole = self.holes[self.index]
            [reach] = check_holes(
                self.rig, [hole.id], np.array([hole.collar_m]), np.array([hole.toe_m])
            )
            if not reach.reachable:
                self._skip(hole, f"not reachable: {reach.reason}")
                continue
            q_target = np.array(reach.joints)
            moves, why = self._plan_moves(fb.q, q_target)
            if moves is None:
                self._skip(hole, why)
                continue
            self._q_target, self._moves, self._move_k = q_target, moves, 0
            self._contact_ext = reach.feeder_telescope_m
            self._event(
                EventKind.HOLE_STARTED,
                hole=hole.id,
                joints=q_target.tolist(),
                move_s=sum(m.duration_s for m in moves),
            )
            self._enter(Phase.MOVE, self._t)
            return
        self.phase = Phase.DONE
        self._event(
            EventKind.ROUND_FINISHED,
            round=self.round_id,
            drilled=list(self.drilled),
            skipped=list(self.skipped),
        )

    def _plan_moves(
        self, q_from: np.ndarray, q_to: np.ndarray
    ) -> tuple[list[JointMove] | None, str]:
        """A direct move, or via the boom telescope pulled back, that keeps the workspace margin."""
        assert self._face is not None
        margin = self.c.workspace_margin_m
        try:
            direct = plan_move(self.rig, q_from, q_to)
            clear, _ = move_clearance(self.rig, self._face, direct, 0.0)
            if clear >= margin:
                return [direct], ""
            j3 = self.rig.joints[2]
            back = max(j3.min, min(q_from[2], q_to[2]) - _VIA_BACK_OFF_M)
            via_a = q_from.copy()
            via_a[2] = back
            via_b = q_to.copy()
            via_b[2] = back
            legs = [
                plan_move(self.rig, q_from, via_a),
                plan_move(self.rig, via_a, via_b),
                plan_move(self.rig, via_b, q_to),
            ]
            worst = min(move_clearance(self.rig, self._face, m, 0.0)[0] for m in legs)
            if worst >= margin:
                return legs, ""
            return (
                None,
                f"no move keeps {margin:.2f} m from the face (closest {min(clear, worst):.3f} m)",
            )
        except TrajectoryError as exc:
            return None, f"no trajectory: {exc}"

    def _move(self, fb: Feedback, dt: float, out: Outputs) -> None:
        if fb.contact:
            self._stop(Phase.FAULT, "feeder front touched the rock during a move")
            return
        move = self._moves[self._move_k]
        t_rel = self._t - self._move_t0
        try:
            q_d, v_d = move.sample(t_rel)
        except TrajectoryError as exc:
            self._stop(Phase.FAULT, str(exc))
            return
        self._track(q_d, v_d, fb, dt, out)
        if self.phase not in ACTIVE:
            return  # a PID fault stopped the boom in this cycle
        if t_rel >= move.duration_s:
            if np.all(np.abs(move.q_target - fb.q) <= self.c.joint_tolerance):
                if self._move_k + 1 < len(self._moves):
                    self._move_k += 1
                    self._move_t0 = self._t
                else:
                    self._q_hold = self._q_target
                    self._enter(Phase.APPROACH, self._t)
            elif t_rel > move.duration_s + self.c.settle_timeout_s:
                self._stop(
                    Phase.FAULT,
                    f"joints did not settle within {self.c.settle_timeout_s} s of the move's end",
                )

    def _approach(self, fb: Feedback, dt: float, out: Outputs) -> None:
        self._hold_boom(fb, dt, out)
        if self.phase not in ACTIVE:
            return  # a PID fault stopped the boom in this cycle
        hole = self.holes[self.index]
        if fb.contact and fb.feed_pressure_bar >= self.c.contact_pressure_bar:
            T = fk(self.rig.screws_s, self.rig.M, fb.q)
            front = T[:3, 3] + (self.rig.feeder.slew_to_front_m + fb.q7_m) * T[:3, 0]
            d = np.array(hole.collar_m) - front
            self._event(
                EventKind.HOLE_COLLARED,
                hole=hole.id,
                collar_rig_m=front.tolist(),
                deviation_m=d.tolist(),
                e_m=float(np.linalg.norm(d)),
                feeder_telescope_m=fb.q7_m,
            )
            self._drill_r0 = fb.rock_drill_m
            self._collar_rig_m = front
            self._enter(Phase.COLLAR, self._t)
            return
        if fb.q7_m >= self.rig.feeder_telescope.max - self.c.retract_setpoint_m:
            self._skip(hole, "no contact with the face within the feeder telescope's reach")
            self._enter(Phase.RETRACT, self._t)
            return
        slow = fb.q7_m >= self._contact_ext - self.c.approach_slow_zone_m
        out.valves[6] = self._q7_velocity_valve(
            self.c.approach_slow_m_s if slow else self.c.approach_fast_m_s
        )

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
        if self._drilling_outputs(fb, dt, out, self.c.collar_feed) >= self.c.collar_depth_m:
            self._enter(Phase.DRILL, self._t)

    def _drill(self, fb: Feedback, dt: float, out: Outputs) -> None:
        hole = self.holes[self.index]
        depth = self._drilling_outputs(fb, dt, out, 1.0)
        if depth >= hole.length_m:
            # The controller's own as-drilled estimate (encoders + model): collar where the feed
            # met the rock, toe along the feeder axis x_slew = T[:3, 0] at the drilled depth.
            axis = fk(self.rig.screws_s, self.rig.M, fb.q)[:3, 0]
            toe = self._collar_rig_m + depth * axis
            self._event(
                EventKind.HOLE_DRILLED,
                hole=hole.id,
                depth_m=depth,
                collar_rig_m=self._collar_rig_m.tolist(),
                toe_rig_m=toe.tolist(),
            )
            self.drilled.append(hole.id)
            self._enter(Phase.RETRACT_DRILL, self._t)

    def _retract_drill(self, fb: Feedback, dt: float, out: Outputs) -> None:
        self._hold_boom(fb, dt, out)
        if self.phase not in ACTIVE:
            return  # a PID fault stopped the boom in this cycle
        if fb.rock_drill_m <= self.c.retract_setpoint_m:
            self.index += 1
            self._enter(Phase.RETRACT, self._t)
            return
        out.valves[7] = -int(VALVE_MAX)

    # ----- helpers -------------------------------------------------------------------------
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

    def _enter(self, phase: Phase, t_s: float) -> None:
        if self.phase in STOPPED:
            return  # a stop in this cycle stands: only resume or reset leaves it
        if phase == Phase.RETRACT:
            self._q_hold = None
        if phase == Phase.MOVE:
            self._move_t0 = t_s
        for pid in self._pids:
            pid.reset()
        self.phase = phase
        self._event(
            EventKind.PHASE,
            phase=phase.name,
            hole=self.holes[self.index].id if self.index < len(self.holes) else None,
        )

    def _stop(self, phase: Phase, reason: str) -> None:
        self._resume_requested = self._pause_requested = False  # a stop ends what was asked
        if self.phase not in STOPPED:
            self._resume_phase = self.phase
        self.phase = phase
        self.fault_reason = reason
        self._event(
            {
                Phase.PAUSED: EventKind.PAUSED,
                Phase.ESTOP: EventKind.ESTOP,
                Phase.FAULT: EventKind.FAULT,
            }[phase],
            reason=reason,
        )

    def _do_resume(self, fb: Feedback) -> None:
        resume_to = self._resume_phase
        if resume_to not in ACTIVE:
            self.phase = resume_to
            self._event(EventKind.RESUMED, phase=resume_to.name)
            return
        self.fault_reason = ""
        if resume_to == Phase.MOVE and self._q_target is not None:
            moves, why = self._plan_moves(fb.q, self._q_target)
            if moves is None:
                self._stop(Phase.FAULT, f"cannot resume the move: {why}")
                return
            self._moves, self._move_k = moves, 0
        for pid in self._pids:
            pid.reset()
        self.monitor.forget()
        self.phase = resume_to
        if resume_to == Phase.MOVE:
            self._move_t0 = self._t
        self._event(EventKind.RESUMED, phase=resume_to.name)

    def _skip(self, hole: HoleTarget, reason: str) -> None:
        self.skipped.append({"id": hole.id, "reason": reason})
        self._event(EventKind.HOLE_SKIPPED, hole=hole.id, reason=reason)
        self.index += 1

    def _zero(self, out: Outputs, t_s: float) -> Outputs:
        out.valves = [0] * 8
        out.percussion = out.rotation = out.flushing = False
        out.motion_enable = False
        out.phase = self.phase
        self.monitor.commanded(t_s, out.valves)
        return out

    def _event(self, kind: EventKind, **data: Any) -> None:
        self.events.append({"kind": kind, "t_s": self._t, **data})
