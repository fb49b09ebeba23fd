"""The sequencer's phases and what goes in and out of one tick: feedback, outputs, a hole, an event."""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from controller import wire
from controller.wire import EventData, EventKind


class Phase(enum.IntEnum):
    """A phase of Algorithm 1 or a stop; the number goes to the machine as
    ``CtrlHeartbeat.ctrl_phase`` (controller/can/jumbo.dbc)."""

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


RUN_OUT_CLEARANCE_M = 0.02
"""An overlapped move's feed runs out no nearer than 2 cm to the rock (or the slow zone, if
farther): the scan's rock is at most 4 mm nearer than it says, and a 30° facet across the 2 cm
approach funnel stands 1.2 cm nearer, 1.6 cm in all. The approach goes on from there, fast to its
slow zone while the joints may still settle, and into it only once they have
(:mod:`controller.sequencer.phases`)."""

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
    q7_at_contact_m: float | None = None
    """While the contact switch is closed: the telescope's reading in the machine cycle that
    first said so (``None``: open; NaN: that cycle's JointPosFeed was lost; either way the
    sequencer takes :attr:`q7_m` when it sees the contact)."""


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
    rock_along_m: float | None = None
    """The scanned rock on the hole's axis, from the planned collar (m, + into the rock), or
    ``None`` without a face scan (``controller/facescan.py``)."""
    slope_deg: float | None = None
    """The scanned rock's slope there (angle between the axis and the rock's normal)."""
    tolerance_m: float | None = None
    """The hole type's collar tolerance, for the verdict at contact (``controller/tolerance.py``)."""
    registration_sigma_m: float | None = None
    """The registration's 1σ collar error at the hole."""
    downslope: tuple[float, float, float] | None = None
    """The scanned facet's way down across the axis (rig frame, unit), or ``None``."""

    @classmethod
    def of(cls, h: wire.HoleIn) -> HoleTarget:
        return cls(
            h.id,
            h.collar,
            h.toe,
            h.rock_along_m,
            h.slope_deg,
            h.tolerance_m,
            h.registration_sigma_m,
            h.downslope,
        )

    def to_wire(self) -> wire.HoleIn:
        return wire.HoleIn(
            id=self.id,
            collar=self.collar_m,
            toe=self.toe_m,
            rock_along_m=self.rock_along_m,
            slope_deg=self.slope_deg,
            tolerance_m=self.tolerance_m,
            registration_sigma_m=self.registration_sigma_m,
            downslope=self.downslope,
        )

    @property
    def length_m(self) -> float:
        return math.dist(self.collar_m, self.toe_m)


class StopKind(enum.Enum):
    """How a safety check stops the boom: latched e-stop, fault, or pause."""

    ESTOP = "estop"
    FAULT = "fault"
    PAUSE = "pause"


@dataclass(frozen=True)
class Trip:
    kind: StopKind
    check: str
    """Which check: estop, feedback, manual, supervision, range, jump, envelope, rate, stall."""
    reason: str


@dataclass(frozen=True)
class Demand:
    """What the sequencer is about to expect of the machine this cycle."""

    active: bool
    """A round phase that commands motion (RETRACT … RETRACT_DRILL)."""
    moving: bool
    """MOVE: ``q_ref_rad`` is the trajectory's sample at this time."""
    q_ref_rad: np.ndarray | None
    """Joints 1–6 (rad or m) the boom should be at; ``None``: no reference yet."""
    drilling: bool = False
    """COLLAR or DRILL: the rock drill is in rock."""


@dataclass(frozen=True)
class Emitted:
    """An event as the sequencer emits it: when (its clock, s) and its typed payload."""

    t_s: float
    data: EventData

    @property
    def kind(self) -> EventKind:
        return self.data.kind

    def record(self) -> dict[str, Any]:
        """The flat form the journal keeps and ``jumbo round`` reports: kind, t_s, payload."""
        return {"kind": self.kind, "t_s": self.t_s, **self.data.model_dump(mode="json")}
