"""The round's state and its transitions: entering a phase, stopping, skipping a hole, events.

The first layer of the sequencer (then :mod:`.phases`, then :mod:`.machine`): what a round holds
(its holes, where it stands, what was drilled or skipped, the planned moves and the held pose)
and the only ways it changes phase. A stop stands for the rest of its cycle: entering a phase
after it is ignored, so nothing a phase does can undo a stop.
"""

from __future__ import annotations

import numpy as np

from controller import wire
from controller.pid import PID
from controller.predict import HolePrediction, predict_holes, predicted_s
from controller.rig_model import RigModel
from controller.sequencer.safety import SafetyMonitor
from controller.sequencer.types import STOPPED, Emitted, HoleTarget, Outputs, Phase
from controller.slide import Slide
from controller.trajectory import JointMove
from controller.workspace import FaceModel, fit_face

STOP_EVENT: dict[Phase, type[wire.Paused | wire.Estopped | wire.Faulted]] = {
    Phase.PAUSED: wire.Paused,
    Phase.ESTOP: wire.Estopped,
    Phase.FAULT: wire.Faulted,
}


class RoundState:
    """What a round holds, and its transitions (every event goes out through :meth:`_event`)."""

    def __init__(self, rig: RigModel, paper_faithful: bool = False) -> None:
        self.rig = rig
        self.c = rig.control
        self.paper_faithful = paper_faithful
        """The paper's strictly sequential Algorithm 1 (each phase waits for the one before, the
        plain feed-forward of eq. 17); else the phases overlap (:mod:`.phases`)."""
        self.phase = Phase.IDLE
        self.events: list[Emitted] = []
        self.round_id: str | None = None
        self.holes: list[HoleTarget] = []
        self.index = 0
        self.drilled: list[str] = []
        self.skipped: list[dict[str, str]] = []
        self.fault_reason = ""
        self.monitor = SafetyMonitor(rig)
        self._resume_phase = Phase.IDLE
        self._resume_requested = False
        self._operator_estop = False
        self._operator_estop_reason = "operator e-stop"
        self._pause_requested = False
        self._pause_reason = "operator pause"
        self._pids = [PID(j.pid) for j in rig.joints]
        self._last_t: float | None = None
        self._t = 0.0
        self._face: FaceModel | None = None
        self._moves: list[JointMove] = []
        self._move_k = 0
        self._move_t0 = 0.0
        self._q_hold: np.ndarray | None = None
        self._q_target: np.ndarray | None = None
        self._contact_ext = 0.0
        self._slow_zone_m = rig.control.approach_slow_zone_m
        self._creep_contact = False
        self._by_scan = False
        """This hole is approached by the face scan."""
        self._touched = False
        """The front has touched the rock in this hole's approach."""
        self._q7_touch: float | None = None
        """The feeder telescope at that touch (a slide is its travel on from there)."""
        self._feed_speed_m_s = 0.0
        """The speed the feeder telescope was last commanded towards the rock."""
        self._touch_m_s = 0.0
        """That speed when the touch was read (commanded the cycle before: about the speed it
        met the rock at)."""
        self._touches = 1
        """This hole's touches of the rock so far, this one included (collared again: +1)."""
        self._slide_kept: Slide | None = None
        """A slide this hole is drilled from (its verdict at contact counts it)."""
        self._backoff_to: float | None = None
        """Collaring again: the feeder telescope backs off the rock to this extension first."""
        self._backoff_after = 0.0
        """… once this time has come (the feed at rest on the rock)."""
        self._backoff_s = 0.0
        """Time backing off so far (bounded: a front that never leaves the rock is a fault)."""
        self._recollar_m_s: float | None = None
        """Collaring again: the speed of the next touch (half the last one's, at most the
        contact creep, at least a quarter of it)."""
        self._recollar_from = 0.0
        """… from this extension on (1 cm before the last touch); the slow speed before it."""
        self._scan_trusted = True
        """False once a hole met the rock before its scan said (the rest of the round: none)."""
        self._drill_r0 = 0.0
        self._q7_contact: float | None = None
        """The feeder telescope at this round's last contact with the rock (``None``: none yet)."""
        self._settled = True
        """The joints have come within their tolerance of the hole's pose since the move's end
        (overlapped phases hand over to APPROACH a little before: :data:`.phases.SETTLE_FUNNEL_M`)."""
        self._unsettled_s = 0.0
        """Time in APPROACH so far with the joints not yet settled."""
        self._feeding_out = False
        """This cycle, the feeder telescope runs out towards the rock during the move's end."""
        self._ran_out = False
        """It has run out in this move (its retraction is then no longer watched)."""
        self._feed_out0 = (0.0, 0.0)
        """The feeder telescope and the rock drill out when this move began (overlapped)."""
        self._reserve_out_m = 0.0
        """How far the feeder telescope may run out anywhere in this move's last leg: the
        hole's feed reserve, where that leg keeps the workspace margin with the feed so far out
        (overlapped; beyond it, only in the cone about the hole)."""
        self._collar_rig_m = np.zeros(3)
        self._predicted: list[HolePrediction] = []
        """The round's holes' predicted times (controller/predict.py), made at the start."""
        self._rock_s = 0.0
        self._rock_m = 0.0
        """Time and depth in rock so far this round: the penetration the rest is predicted by."""
        self._q_seen: np.ndarray | None = None
        """The joints the last feedback gave (where a prediction starts from)."""
        self._q_stopped: np.ndarray | None = None
        """The joints when the round last stopped (what a resume measures the boom's sag by)."""
        self._planned: tuple[int, np.ndarray, list[JointMove], float, float] | None = None
        """The next hole's index, joints, move, contact extension and feed reserve out in the
        move, planned while the feed still retracts (overlapped phases)."""

    # ----- transitions ---------------------------------------------------------------------
    def _enter(self, phase: Phase, t_s: float) -> None:
        if self.phase in STOPPED:
            return  # a stop in this cycle stands: only resume or reset leaves it
        if phase == Phase.RETRACT:
            self._q_hold = None
        if phase == Phase.MOVE:
            self._move_t0 = t_s
        self._feeding_out = False
        for pid in self._pids:
            pid.reset()
        self.phase = phase
        hole = self.holes[self.index].id if self.index < len(self.holes) else None
        self._event(wire.PhaseEntered(phase=phase.name, hole=hole))

    def _stop(self, phase: Phase, reason: str) -> None:
        self._resume_requested = self._pause_requested = False  # a stop ends what was asked
        self._planned = None  # a move planned before the stop starts from where the boom was
        self._feeding_out = False
        if self.phase not in STOPPED:
            self._resume_phase = self.phase
            self._q_stopped = None if self._q_seen is None else self._q_seen.copy()
        self.phase = phase
        self.fault_reason = reason
        self._event(STOP_EVENT[phase](reason=reason))

    def _skip(self, hole: HoleTarget, reason: str) -> None:
        self.skipped.append({"id": hole.id, "reason": reason})
        self._event(wire.HoleSkipped(hole=hole.id, reason=reason))
        self.index += 1

    def _zero(self, out: Outputs, t_s: float) -> Outputs:
        out.valves = [0] * 8
        out.percussion = out.rotation = out.flushing = False
        out.motion_enable = False
        out.phase = self.phase
        self.monitor.commanded(t_s, out.valves)
        return out

    def price_round(
        self,
        holes: list[HoleTarget],
        face: FaceModel | None = None,
        budget_s: float | None = None,
    ) -> list[HolePrediction]:
        """The holes' predicted times from where the boom is, every move priced as it will be
        planned, round the face where it must (:func:`~controller.predict.predict_holes` with
        the face): about a millisecond a hole, so for a caller off the control loop's thread,
        which hands it to :meth:`start`. ``face``: the face model (default: the holes'); once
        ``budget_s`` of pricing is spent, the moves left are priced direct."""
        q = np.zeros(len(self.rig.joints)) if self._q_seen is None else np.array(self._q_seen)
        face = face_of(holes) if face is None else face
        return predict_holes(self.rig, holes, q, self.paper_faithful, face, budget_s)

    def _predict(self, priced: list[HolePrediction] | None = None) -> float:
        """The round's holes predicted: as :meth:`price_round` priced them (``priced``, when it
        was for these holes), else from where the boom is with every move priced direct (cheap
        enough for the control loop's thread); the whole round's seconds."""
        if priced is not None and _in_order_of(priced, self.holes):
            self._predicted = list(priced)
        else:
            q = np.zeros(len(self.rig.joints)) if self._q_seen is None else self._q_seen
            self._predicted = predict_holes(self.rig, self.holes, q, self.paper_faithful)
        self._rock_s = self._rock_m = 0.0
        return predicted_s(self.rig, self._predicted, self.c.expected_penetration_m_s)

    def _remaining_s(self) -> float:
        """The predicted time of the holes not yet drilled, with the penetration seen so far."""
        done = set(self.drilled) | {s["id"] for s in self.skipped}
        pen = self._rock_m / self._rock_s if self._rock_s > 0 else 0.0
        pen = pen if pen > 0 else self.c.expected_penetration_m_s
        return predicted_s(self.rig, [h for h in self._predicted if h.id not in done], pen)

    def _distrust_scan(self, rock_off_m: float) -> None:
        """The rock met ``rock_off_m`` beyond the scan's place on this hole's axis (negative:
        nearer): the scan is wrong here, so no later hole of the round is approached by it. Said
        once, and journaled, so that a restarted controller does not trust it again."""
        if self._scan_trusted:
            self._scan_trusted = False
            hole = self.holes[self.index].id
            self._event(wire.ScanDistrusted(hole=hole, rock_off_m=round(rock_off_m, 4)))

    def _event(self, data: wire.EventData) -> None:
        self.events.append(Emitted(self._t, data))


def _in_order_of(priced: list[HolePrediction], holes: list[HoleTarget]) -> bool:
    """The priced holes are some of ``holes`` (the reachable ones: the prediction leaves the
    others out), in their order. Which of them are reachable is not judged again here: the
    prediction was made from the same command's holes (:meth:`CommandHandler.price_start`)."""
    priced_ids = [p.id for p in priced]
    kept = set(priced_ids)
    return priced_ids == [h.id for h in holes if h.id in kept]


def face_of(holes: list[HoleTarget]) -> FaceModel:
    """The face plane the planned collars and toes give (:func:`controller.workspace.fit_face`)."""
    return fit_face(np.array([h.collar_m for h in holes]), np.array([h.toe_m for h in holes]))
