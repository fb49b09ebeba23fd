"""A pose program: the boom driven through a list of joint poses and held at each, for a
calibration. Ticked like the sequencer (time as an argument, pure), with the same servo and the
same safety monitor before every cycle's outputs.

Per pose: a Ruckig move from where the boom stands, at ``speed`` of every joint's velocity,
acceleration and jerk limits (a commissioning program moves the whole boom at once, further than
any hole-to-hole move; the workspace is the caller's: the poses come clear of the rock), PID + feed-forward per joint (paper eq. 17) with deadband
compensation, then a hold. Once every joint is within ``hold_tolerance`` of its target for
``settle_s``, the readings are averaged over ``hold_s`` (the encoders' noise) and the pose is
:attr:`PoseProgram.ready`: the caller measures the targets and calls :meth:`PoseProgram.next`.
The feeder telescope and the rock drill stay where they are (valves 0). With a ``face`` (the
controller's model of the rock) every move is planned as the sequencer plans one: direct if every
feed point keeps ``workspace_margin_m`` from it, else via the boom telescope pulled back; a pose
no such move reaches is left out (:attr:`PoseProgram.skipped`). Rock contact stops the program,
and so do a safety trip, a PID fault, or a pose not reached within
``settle_timeout_s`` of its move's end (or of a way point's): every valve goes to 0, motion enable off, and the reason
is in :attr:`PoseProgram.fault`.
"""

from __future__ import annotations

import numpy as np

from controller.errors import TrajectoryError
from controller.pid import PID, with_deadband
from controller.rig_model import RigModel
from controller.sequencer.moves import plan_moves
from controller.sequencer.safety import SafetyMonitor, StopKind
from controller.sequencer.types import Demand, Emitted, Feedback, Outputs, Phase
from controller.trajectory import JointMove, plan_move
from controller.workspace import FaceModel

VIA_TOLERANCE = 0.01
"""rad or m: a leg's end that is a way point (the telescope pulled back), not a pose, is left
for the next leg once every joint is this close to it."""


class PoseProgram:
    def __init__(
        self,
        rig: RigModel,
        poses: list[np.ndarray],
        hold_tolerance: float = 1e-3,
        settle_s: float = 1.0,
        hold_s: float = 0.5,
        speed: float = 0.5,
        face: FaceModel | None = None,
    ) -> None:
        self.rig = rig
        self.face = face
        self._slow = rig.model_copy(
            update={
                "joints": tuple(
                    j.model_copy(
                        update={
                            "velocity_max": j.velocity_max * speed,
                            "acceleration_max": j.acceleration_max * speed,
                            "jerk_max": j.jerk_max * speed,
                        }
                    )
                    for j in rig.joints
                )
            }
        )
        self.poses = [np.asarray(p, dtype=np.float64) for p in poses]
        self.hold_tolerance, self.settle_s, self.hold_s = hold_tolerance, settle_s, hold_s
        self.monitor = SafetyMonitor(rig)
        self.events: list[Emitted] = []
        self._pids = [PID(j.pid) for j in rig.joints]
        self.index = 0
        self.fault = ""
        self.ready: np.ndarray | None = None
        """The averaged readings at the current pose, once held; ``None`` until then."""
        self._move: JointMove | None = None
        self._legs: list[JointMove] = []
        self.trip_kind: StopKind | None = None
        """The safety monitor's kind of the trip that stopped the program, if one did."""
        self.skipped: list[tuple[int, str]] = []
        """Poses no move reaches clear of the rock: (index, why); the program goes on."""
        self._t0 = 0.0
        self._last_t: float | None = None
        self._settled_since: float | None = None
        self._samples: list[np.ndarray] = []

    @property
    def done(self) -> bool:
        return self.index >= len(self.poses) or bool(self.fault)

    def next(self) -> None:
        """The caller has measured this pose: go on to the next one."""
        self.index += 1
        self.ready, self._move, self._settled_since, self._samples = None, None, None, []
        self._legs = []
        for pid in self._pids:
            pid.reset()

    def tick(self, t_s: float, fb: Feedback, supervision_age_s: float | None) -> Outputs:
        dt = 0.0 if self._last_t is None else t_s - self._last_t
        self._last_t = t_s
        out = Outputs(phase=Phase.MOVE, send_valves=fb.auto_mode)
        if self.done:
            return self._zero(out, t_s)
        if self._move is None:  # one pose planned a cycle, at most: a cycle stays short
            legs, why = self._plan(fb.q, self.poses[self.index])
            if legs is None:  # no way there clear of the rock: this pose is left out
                self.skipped.append((self.index, why))
                self.next()
                return self._zero(out, t_s)
            self._legs, self._move = legs[1:], legs[0]
            self._t0 = t_s
            self.monitor.forget()
        if fb.contact:
            self.fault = f"pose {self.index + 1}: the feeder front touched the rock"
            return self._zero(out, t_s)
        move = self._move
        t_rel = t_s - self._t0
        q_d, v_d = move.sample(t_rel)
        # A move lasts until the joints settle on it, as the sequencer's MOVE does. Once the
        # pose is held (its readings taken), the boom must stay where it held them: the hold
        # envelope about them, as a round's holds are judged, however long the measuring takes.
        held = self.ready
        demand = (
            Demand(active=True, moving=True, q_ref_rad=q_d)
            if held is None
            else Demand(active=True, moving=False, q_ref_rad=held)
        )
        trip = self.monitor.check(t_s, fb, demand, supervision_age_s)
        if trip is not None:
            self.fault, self.trip_kind = f"pose {self.index + 1}: {trip.reason}", trip.kind
            return self._zero(out, t_s)
        for j, pid in enumerate(self._pids):
            u = pid.update(float(q_d[j]), float(v_d[j]), float(fb.q[j]), dt)
            if pid.fault:
                self.fault = f"pose {self.index + 1}: {self.rig.joints[j].name}: {pid.fault}"
                return self._zero(out, t_s)
            out.valves[j] = with_deadband(u, self.rig.control.valve_deadband)
        out.motion_enable = True
        self.monitor.commanded(t_s, out.valves)
        if t_rel >= move.duration_s and self._legs:
            if np.all(np.abs(fb.q - move.q_target) <= VIA_TOLERANCE):  # on to the next leg
                self._move, self._legs, self._t0 = self._legs[0], self._legs[1:], t_s
                for pid in self._pids:
                    pid.reset()
            elif t_rel > move.duration_s + self.rig.control.settle_timeout_s:
                self.fault = f"pose {self.index + 1}: the joints did not settle on its way point"
                return self._zero(out, t_s)
        elif t_rel >= move.duration_s and self.ready is None:
            self._hold(t_s, fb, move)
        return out

    def _plan(self, q_from: np.ndarray, q_to: np.ndarray) -> tuple[list[JointMove] | None, str]:
        """The legs to the pose: one Ruckig move, or with a face the sequencer's way round it
        (:func:`~controller.sequencer.moves.plan_moves`)."""
        if self.face is not None:
            return plan_moves(self._slow, self.face, q_from, q_to)
        try:
            return [plan_move(self._slow, q_from, q_to)], ""
        except TrajectoryError as exc:
            return None, f"no trajectory: {exc}"

    def _hold(self, t_s: float, fb: Feedback, move: JointMove) -> None:
        close = bool(np.all(np.abs(fb.q - move.q_target) <= self.hold_tolerance))
        if not close:
            self._settled_since, self._samples = None, []
            if t_s - self._t0 > move.duration_s + self.rig.control.settle_timeout_s:
                self.fault = f"pose {self.index + 1}: the joints did not settle on it"
            return
        if self._settled_since is None:
            self._settled_since = t_s
        if t_s - self._settled_since >= self.settle_s:
            self._samples.append(np.array(fb.q))
        if t_s - self._settled_since >= self.settle_s + self.hold_s:
            self.ready = np.mean(self._samples, axis=0)

    def _zero(self, out: Outputs, t_s: float) -> Outputs:
        out.valves = [0] * 8
        out.motion_enable = False
        out.phase = Phase.FAULT if self.fault else Phase.DONE
        self.monitor.commanded(t_s, out.valves)
        return out
