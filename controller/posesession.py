"""A calibration's pose program run by the controller's own loop: ``cmd/calibrate`` and
``cmd/pose_measured`` (``jumbo calibrate --processes``; a commissioning on a real rig).

The rules are a round's (:mod:`controller.commands`), checked here whoever sent the command:

- ``calibrate`` moves the machine, so with a command key it needs the server's signed approval
  of exactly these poses and this rock (:func:`~controller.approval.poses_digest`); it is refused
  while a round is open or the e-stop is latched (or taken this cycle), while another
  calibration runs, unless the machine is ready, the supervisor's heartbeat fresh, the boom at
  rest and the feed in (feeder telescope and rock drill at most ``[control]
  retract_setpoint_m`` out: the moves are planned so), and for any pose
  outside the joints' limits or with its feed nearer the rock than ``[control]
  workspace_margin_m`` (the controller's face model of the ``face`` holes, ``fit_face``);
- each pose is driven by a :class:`~controller.posedrive.PoseProgram` (a Ruckig move around the
  rock as a round's moves go, PID, the same safety monitor before every cycle's outputs), held,
  and announced (``pose_held``, the readings averaged); ``pose_measured`` for that pose, signed
  as well (the session as the round, the index as the digest), moves on to the next;
- the e-stop, an abort or a pause of the session, the machine's e-stop, lost CAN feedback, lost
  supervision, rock contact or a fault end it with every valve 0 in the cycle they are seen
  (``calibration_ended``, ``stopped`` with the reason); the last pose measured ends it ``done``.
  A stop by the machine's e-stop is latched as the operator's is (:attr:`ended_by_estop`; the
  node latches it in the sequencer): only a reset clears it.

Pure: time, feedback and the supervision age come in as arguments.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from controller import wire
from controller.approval import Verifier, poses_digest
from controller.commands import machine_not_ready, not_supervised
from controller.posedrive import PoseProgram
from controller.rig_model import RigModel
from controller.sequencer import Feedback, Outputs, Sequencer
from controller.sequencer.safety import AT_REST, StopKind
from controller.sequencer.types import Demand, Emitted
from controller.wire import Reply
from controller.workspace import feed_points, fit_face

CALIBRATING = "CALIBRATING"
"""The state's phase while a pose program runs."""


class PoseSession:
    def __init__(
        self,
        rig: RigModel,
        rig_id: str,
        verifier: Verifier | None = None,
        clock: Callable[[], float] = time.time,
    ) -> None:
        self.rig, self.rig_id = rig, rig_id
        self.verifier, self.clock = verifier, clock
        self.program: PoseProgram | None = None
        self.session_id = ""
        self.events: list[Emitted] = []
        self._held_said = -1
        self._t_s = 0.0
        self.ended_by_estop = False
        """The last session ended on the machine's e-stop (to be latched)."""

    @property
    def active(self) -> bool:
        return self.program is not None

    @property
    def index(self) -> int | None:
        return None if self.program is None else self.program.index

    def _unapproved(self, verb: str, session_id: str, digest: str, token: str | None) -> str:
        if self.verifier is None:
            return ""
        why, _ = self.verifier.check(token, verb, self.rig_id, session_id, self.clock(), digest)
        return why

    def calibrate(
        self,
        msg: wire.CalibrateCmd,
        fb: Feedback,
        supervision_age_s: float | None,
        estop_latched: bool,
        round_open: bool,
        boom_speed: float,
    ) -> Reply:
        why = self._unapproved(
            "calibrate", msg.session_id, poses_digest(msg.poses, msg.face), msg.approval
        )
        if why:
            return Reply(ok=False, reason=why)
        if self.program is not None:
            return Reply(
                ok=False, reason=f"calibration {self.session_id} is running; abort it first"
            )
        if estop_latched:
            return Reply(ok=False, reason="the e-stop is latched: reset it first")
        if round_open:
            return Reply(ok=False, reason="a round is open on this rig; abort it first")
        why = machine_not_ready(fb) or not_supervised(
            supervision_age_s, self.rig.safety.supervision_timeout_s
        )
        if why:
            return Reply(ok=False, reason=why)
        if boom_speed > AT_REST:
            return Reply(
                ok=False, reason="the boom is still coming to rest; try again", code=wire.COASTING
            )
        back = self.rig.control.retract_setpoint_m  # the moves are planned with the feed in
        if not (fb.q7_m <= back and fb.rock_drill_m <= back):
            return Reply(
                ok=False,
                reason=f"the feed is out (feeder telescope {fb.q7_m:.2f} m, rock drill "
                f"{fb.rock_drill_m:.2f} m; at most {back} m): retract it first",
            )
        face = fit_face(np.array([h.collar for h in msg.face]), np.array([h.toe for h in msg.face]))
        margin = self.rig.control.workspace_margin_m
        for n, q in enumerate(msg.poses, start=1):
            qa = np.array(q)
            if np.any(qa < self.rig.q_min) or np.any(qa > self.rig.q_max):
                return Reply(ok=False, reason=f"pose {n}: outside the joints' limits")
            gap = float(face.clearance_m(feed_points(self.rig, qa, 0.0)).min())
            if gap < margin:
                return Reply(
                    ok=False,
                    reason=f"pose {n}: the feed comes {gap:.2f} m from the rock "
                    f"(at least {margin} m kept)",
                )
        self.program = PoseProgram(self.rig, [np.array(q) for q in msg.poses], face=face)
        self.session_id, self._held_said = msg.session_id, -1
        return Reply(ok=True)

    def measured(
        self, msg: wire.PoseMeasuredCmd, fb: Feedback, supervision_age_s: float | None
    ) -> Reply:
        why = self._unapproved("pose_measured", msg.session_id, str(msg.index), msg.approval)
        if why:
            return Reply(ok=False, reason=why)
        program = self.program
        if program is None or msg.session_id != self.session_id:
            return Reply(ok=False, reason=f"no calibration {msg.session_id!r} is running")
        if msg.index != program.index or program.ready is None:
            return Reply(ok=False, reason=f"pose {msg.index + 1} is not the pose held")
        why = machine_not_ready(fb) or not_supervised(
            supervision_age_s, self.rig.safety.supervision_timeout_s
        )
        if why:
            return Reply(ok=False, reason=why)
        program.next()
        return Reply(ok=True)

    def stop(self, reason: str) -> None:
        """End the session now: the next tick's valves are 0 (an e-stop, an abort, a pause)."""
        if self.program is not None and not self.program.done:
            self.program.fault = reason

    def tick(self, t_s: float, fb: Feedback, supervision_age_s: float | None) -> Outputs:
        program = self.program
        assert program is not None
        self._t_s = t_s
        out = program.tick(t_s, fb, supervision_age_s)
        if program.ready is not None and self._held_said != program.index:
            self._held_said = program.index
            self._emit(
                wire.PoseHeld(
                    session=self.session_id,
                    index=program.index,
                    readings=tuple(float(v) for v in program.ready),
                )
            )
        if program.done:
            skipped = tuple(wire.SkippedPose(index=i, reason=why) for i, why in program.skipped)
            self._emit(
                wire.CalibrationEnded(
                    session=self.session_id,
                    status="stopped" if program.fault else "done",
                    reason=program.fault,
                    skipped=skipped,
                )
            )
            self.ended_by_estop = program.trip_kind == StopKind.ESTOP
            self.program = None
        return out

    def route(
        self,
        verb: str,
        msg: wire.Msg,
        fb: Feedback,
        supervision_age_s: float | None,
        seq: Sequencer,
    ) -> Reply | None:
        """The answer to a command that is this session's, or ``None`` for the round's handler
        (:class:`~controller.commands.CommandHandler`). The e-stop ends a running program (every
        valve 0 this cycle) and is latched by the round's handler as always; while a program
        runs any abort or pause ends it (no round is open then), a start or a resume is refused."""
        if isinstance(msg, wire.CalibrateCmd):
            return self.calibrate(
                msg,
                fb,
                supervision_age_s,
                seq.estop_latched,
                seq.round_open,
                seq.monitor.boom_speed(),
            )
        if isinstance(msg, wire.PoseMeasuredCmd):
            return self.measured(msg, fb, supervision_age_s)
        if isinstance(msg, wire.EstopCmd):
            self.stop(f"e-stop: {msg.reason}")
            return None
        if not self.active:
            return None
        if verb in ("abort", "pause"):
            self.stop(f"{'aborted' if verb == 'abort' else 'paused'} by the supervisor")
            return Reply(ok=True)
        if verb in ("start", "resume"):
            return Reply(
                ok=False, reason=f"calibration {self.session_id} is running; abort it first"
            )
        return None

    def tick_with(
        self, seq: Sequencer, t_s: float, fb: Feedback, supervision_age_s: float | None
    ) -> Outputs:
        """:meth:`tick` in the sequencer's place: the sequencer's monitor sees the cycle too (its
        boom speed is what the next start's "at rest" is judged by), and a stop by the machine's
        e-stop is latched in the sequencer, as in a round."""
        seq.monitor.check(
            t_s, fb, Demand(active=False, moving=False, q_ref_rad=None), supervision_age_s
        )
        out = self.tick(t_s, fb, supervision_age_s)
        seq.monitor.commanded(t_s, out.valves)
        if not self.active and self.ended_by_estop:
            seq.estop("machine e-stop")
        return out

    def _emit(self, data: wire.EventData) -> None:
        self.events.append(Emitted(self._t_s, data))
