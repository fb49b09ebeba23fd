"""Every message on the rig's Zenoh link, as versioned pydantic models (one module, one version).

Key space per rig (``jumbo/rig/<rig_id>/…``): ``state`` (telemetry, latest wins), ``event``
(round and hole events, reliable), ``cmd/<verb>`` (queryables: describe, check, start, pause,
resume, abort, estop, reset, events; calibrate and pose_measured for a commissioning's pose
program), ``supervisor`` (the supervising client's heartbeat) and the liveliness
token ``alive``. A message of another version or shape is refused with a reason
(:class:`SchemaError`), never half-applied.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from enum import StrEnum
from typing import Annotated, Any, ClassVar, Final, Literal, TypeVar

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from controller.errors import SchemaError
from controller.text import CanonicalVisibleId

VERSION = 1
VERBS = (
    "describe",
    "check",
    "start",
    "pause",
    "resume",
    "abort",
    "estop",
    "reset",
    "events",
    "calibrate",
    "pose_measured",
)

Finite = Annotated[float, Field(strict=True, allow_inf_nan=False)]
Point3 = tuple[Finite, Finite, Finite]
RoundId = Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9._:-]+$")]


class Msg(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")
    v: Literal[1] = 1


class HoleIn(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")
    id: Annotated[CanonicalVisibleId, Field(min_length=1, max_length=64)]
    """Shown to people and matched by eye: canonical, every character visible (``controller/text.py``)."""
    collar: Point3
    toe: Point3
    rock_along_m: Annotated[float | None, Field(ge=-1.0, le=1.0, allow_inf_nan=False)] = None
    """Where a face scan puts the rock on this hole's axis, from the planned collar (m, + into
    the rock; ``controller/facescan.py``). The controller checks it against its rig's approach
    clearance; without it the hole is approached as if the rock were at the collar."""
    slope_deg: Annotated[float | None, Field(ge=0.0, le=90.0, allow_inf_nan=False)] = None
    """The scanned rock's slope there: the angle between the hole's axis and the rock's normal.
    On a steep facet the feed touches the rock at the contact creep (the rig file's)."""
    downslope: Point3 | None = None
    """The scanned facet's way down across the axis, a rig-frame unit vector
    (``controller/facescan.py``): where a front that slides on its touch goes. It sets no motion;
    the controller's collar estimate of a slide it kept counts it (``hole_collared.slide_m``)."""
    tolerance_m: Annotated[float | None, Field(gt=0.0, le=1.0, allow_inf_nan=False)] = None
    """The hole type's collar tolerance (``controller/tolerance.py``): the controller's verdict
    on the collar at contact is held against it. It sets no motion, but the signature covers it
    (``holes_digest``): the verdict is the round's quality record."""
    registration_sigma_m: Annotated[float | None, Field(ge=0.0, le=100.0, allow_inf_nan=False)] = (
        None
    )
    """The registration's 1σ collar error at this hole (m), counted into that verdict."""

    @field_validator("downslope")
    @classmethod
    def _unit(cls, v: Point3 | None) -> Point3 | None:
        if v is not None and not abs(math.hypot(*v) - 1.0) <= 0.01:
            raise ValueError(f"downslope must be a unit vector; its length is {math.hypot(*v):.4g}")
        return v


class Empty(Msg):
    pass


class CheckCmd(Msg):
    holes: tuple[HoleIn, ...] = Field(min_length=1, max_length=2000)


Approval = Annotated[str | None, Field(default=None, max_length=2048)]
"""The server's signed approval (:mod:`controller.approval`) of a command that can move the
machine; required by a controller that has a command key."""


class StartCmd(Msg):
    round_id: RoundId
    holes: tuple[HoleIn, ...] = Field(min_length=1, max_length=2000)
    order: tuple[str, ...] | None = None
    """Hole ids in drilling order (default: as listed)."""
    approval: Approval = None


class RoundCmd(Msg):
    """pause, resume, abort: for this round id (a command for another round is refused)."""

    round_id: RoundId
    approval: Approval = None
    """Resume only (pause and abort stop motion and need none)."""


Joints6 = tuple[Finite, Finite, Finite, Finite, Finite, Finite]
"""Joints 1–6 (rad, the boom telescope's m), in the rig file's order."""

MAX_CALIBRATION_POSES = 200


class CalibrateCmd(Msg):
    """A commissioning's pose program (``jumbo calibrate``): the controller drives the boom to
    each pose in turn, clear of the rock the ``face`` holes span, holds it and says so
    (``pose_held``); it moves on only on ``pose_measured``. It moves the machine: with a command
    key it needs the signed approval of exactly these poses (:func:`controller.approval.poses_digest`)."""

    session_id: RoundId
    poses: tuple[Joints6, ...] = Field(min_length=1, max_length=MAX_CALIBRATION_POSES)
    face: tuple[HoleIn, ...] = Field(min_length=3, max_length=2000)
    """The plan whose rock every move keeps clear of (the controller's face model of it)."""
    approval: Approval = None


class PoseMeasuredCmd(Msg):
    """The targets of the held pose ``index`` are measured: go on to the next pose (a move:
    signed, with the session as the round and the index as the holes' digest)."""

    session_id: RoundId
    index: int = Field(ge=0, lt=MAX_CALIBRATION_POSES)
    approval: Approval = None


class EstopCmd(Msg):
    reason: str = Field(default="operator e-stop", max_length=200)


class ResetCmd(Msg):
    """Clear a latched e-stop (or acknowledge a fault): the rig ends idle or paused, unmoved."""

    by: str = Field(default="", max_length=200)
    approval: Approval = None


class EventsCmd(Msg):
    """The events this controller published since ``(boot, after_seq)``: a supervisor that was
    away (restarted, link cut) asks for what it missed. Another boot than the current one means
    "everything you still have"."""

    boot: str = Field(default="", max_length=64)
    after_seq: int = Field(default=0, ge=0)
    limit: int = Field(default=5000, ge=1, le=20000)


COASTING: Final = "coasting"
"""A refusal's code: the boom still comes to rest from a stop; the same command a moment later
is taken (``controller/commands.py`` ``still_moving``)."""


class Reply(Msg):
    ok: bool
    reason: str = ""
    data: dict[str, Any] = Field(default_factory=dict)
    code: Literal["", "coasting"] = ""
    """What kind of refusal, for a client to act on without reading ``reason`` (for people):
    :data:`COASTING`, or ``""``."""


class HoleCheck(BaseModel):
    """One hole of a check's answer: reachable or why not, the IK joints (``null`` where the
    solver gave no number), the feeder telescope, and the boom's move time (Ruckig) from the
    previous reachable hole, ``null`` for an unreachable one."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    id: str
    reachable: bool
    reason: str
    joints: tuple[float | None, ...]
    feeder_telescope_m: float
    move_s: float | None


class CheckReply(BaseModel):
    """``Reply.data`` of ``cmd/check``: every hole in the order asked, and the sum of the moves."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    holes: tuple[HoleCheck, ...]
    move_total_s: float


class Heartbeat(Msg):
    seq: int = Field(ge=0)


class State(Msg):
    rig_id: str
    t_s: float
    phase: str
    round_id: str | None
    hole: str | None
    joints: tuple[float, ...]
    q7_m: float
    rock_drill_m: float
    valves: tuple[int, ...]
    faults: tuple[str, ...]
    drilled: tuple[str, ...]
    skipped: tuple[dict[str, str], ...]
    supervised: bool
    machine_ok: bool
    """CAN feedback fresh, machine in auto, e-stop released."""
    sent_unix_s: float = 0.0
    """The controller's wall clock when it published this (staleness, telemetry latency)."""
    cycle_p50_ms: float = 0.0
    cycle_p99_ms: float = 0.0
    """Control-cycle period over the last 5 s of wall time (nominal 10 ms at 1x)."""


class EventKind(StrEnum):
    """Every kind of event a controller sends (``Event.kind``); each has its payload model below
    (:data:`EVENT_DATA`), so a new kind is added here first."""

    ROUND_STARTED = "round_started"
    ROUND_RESTORED = "round_restored"
    """The controller came back (restarted) with a round in its journal: restored paused."""
    HOLE_STARTED = "hole_started"
    HOLE_COLLARED = "hole_collared"
    """Carries ``e_m``, the controller's own estimate of the collar error."""
    HOLE_SLID = "hole_slid"
    """The front slid on touching the rock (``controller/slide.py``): collared again, kept, or
    the hole skipped."""
    SCAN_DISTRUSTED = "scan_distrusted"
    """The rock was met where the face scan said it was not: no later hole of the round (a
    restart included) is approached by the scan."""
    HOLE_DRILLED = "hole_drilled"
    HOLE_SKIPPED = "hole_skipped"
    ROUND_FINISHED = "round_finished"
    ROUND_ABORTED = "round_aborted"
    PHASE = "phase"
    PAUSED = "paused"
    ESTOP = "estop"
    FAULT = "fault"
    RESUMED = "resumed"
    RESET = "reset"
    SUPERVISION_LOST = "supervision_lost"
    POSE_HELD = "pose_held"
    CALIBRATION_ENDED = "calibration_ended"


class EventData(BaseModel):
    """The payload of one kind of event (``Event.data``): one model per :class:`EventKind`."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    kind: ClassVar[EventKind]


Vec3 = tuple[float, float, float]
"""A point or offset in the rig frame F_s, m (an estimate: not checked finite, unlike commands)."""


def vec3(xyz: Iterable[float]) -> Vec3:
    """Three numbers (a NumPy vector included) as a :data:`Vec3` of Python floats."""
    x, y, z = (float(v) for v in xyz)
    return (x, y, z)


class SkippedHole(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")
    id: str
    reason: str


class RoundStarted(EventData):
    kind = EventKind.ROUND_STARTED
    round: str
    holes: tuple[HoleIn, ...]
    """In drilling order, collar and toe in F_s (m)."""
    predicted_s: float | None = None
    """The controller's prediction of the round's time, made at its start (controller/predict.py)."""


class RoundRestored(EventData):
    kind = EventKind.ROUND_RESTORED
    round: str
    drilled: tuple[str, ...]
    skipped: tuple[SkippedHole, ...]
    remaining: tuple[str, ...]


class HoleStarted(EventData):
    kind = EventKind.HOLE_STARTED
    hole: str
    joints: tuple[float, ...]
    """The IK solution the boom moves to (rad and m, joints 1–6)."""
    move_s: float
    """Planned duration of the move (Ruckig), s."""
    remaining_s: float | None = None
    """Predicted time of this hole and the rest, the rock's penetration as drilled so far, s."""


class HoleCollared(EventData):
    kind = EventKind.HOLE_COLLARED
    hole: str
    collar_rig_m: Vec3
    """Where the feeder front met the rock, by the encoders and the rig model."""
    deviation_m: Vec3
    """Planned collar − that point."""
    e_m: float
    """``|deviation_m|``: the controller's own estimate of the collar error, not the scanner's."""
    feeder_telescope_m: float
    e_along_m: float | None = None
    """The part of ``deviation_m`` along the planned axis (+ towards the rig): the rock's."""
    e_across_m: float | None = None
    """Its distance from the planned axis: the boom's aim."""
    slide_m: Vec3 | None = None
    """A slide kept at this touch, as a rig-frame vector: its size from the telescope's travel,
    its way from the scan's ``downslope`` (``None``: no slide kept, or its size or way not
    known). The encoders never see it; ``collar_rig_m`` and the deviations above leave it out."""
    e_slid_m: float | None = None
    """``|planned − (collar_rig_m + slide_m)|``: the collar error with the slide counted."""
    tolerance_m: float | None = None
    verdict: Literal["within", "at risk", "out"] | None = None
    """The live tolerance check (``controller/tolerance.py``), when the hole came with its
    tolerance."""
    reason: str = ""


class HoleSlid(EventData):
    kind = EventKind.HOLE_SLID
    hole: str
    attempt: int
    """1 for the hole's first touch, 2 for its first collaring again, …"""
    travel_m: float
    """The feeder telescope's travel from the touch to the feed pressure built."""
    lateral_m: float | None
    """The slide sideways that means by the scanned slope; ``None``: no slope known."""
    limit_m: float
    action: Literal["recollar", "kept", "skip"]
    """Collared again, slower; drilled there (within the hole's limit, or the tries spent on a
    slide not beyond it for sure: of unknown size, or beyond it only by the estimate); or the
    hole skipped (the tries spent on one beyond it even at its least)."""


class ScanDistrusted(EventData):
    kind = EventKind.SCAN_DISTRUSTED
    hole: str
    """The hole whose rock the scan had wrong."""
    rock_off_m: float
    """The feeder telescope where the rock was met, less where the scan put it (m): negative,
    nearer than the scan said (along the feed: met during a move's end, the boom may not be
    on the hole's axis yet)."""


class HoleDrilled(EventData):
    kind = EventKind.HOLE_DRILLED
    hole: str
    depth_m: float
    collar_rig_m: Vec3
    toe_rig_m: Vec3
    """The controller's as-drilled estimate: collar + depth along the feed axis."""


class HoleSkipped(EventData):
    kind = EventKind.HOLE_SKIPPED
    hole: str
    reason: str


class RoundFinished(EventData):
    kind = EventKind.ROUND_FINISHED
    round: str
    drilled: tuple[str, ...]
    skipped: tuple[SkippedHole, ...]


class RoundAborted(EventData):
    kind = EventKind.ROUND_ABORTED
    round: str
    drilled: tuple[str, ...]


class PhaseEntered(EventData):
    kind = EventKind.PHASE
    phase: str
    hole: str | None


class Paused(EventData):
    kind = EventKind.PAUSED
    reason: str


class Estopped(EventData):
    kind = EventKind.ESTOP
    reason: str


class Faulted(EventData):
    kind = EventKind.FAULT
    reason: str


class Resumed(EventData):
    kind = EventKind.RESUMED
    phase: str
    moved_m: float | None = None
    """How far the feeder front moved while the round was stopped (the boom's sag on its
    valves' leakage, or a move by hand), m; ``None`` if not known."""


class ResetDone(EventData):
    kind = EventKind.RESET
    phase: str
    """Where the reset left the rig: IDLE, PAUSED (a round to resume), DONE or ABORTED."""


class SupervisionLost(EventData):
    kind = EventKind.SUPERVISION_LOST
    timeout_s: float


class PoseHeld(EventData):
    kind = EventKind.POSE_HELD
    session: str
    index: int
    readings: tuple[float, ...]
    """The encoders' readings (joints 1–6, through the rig file's zeros), averaged over the hold."""


class SkippedPose(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")
    index: int
    reason: str


class CalibrationEnded(EventData):
    kind = EventKind.CALIBRATION_ENDED
    session: str
    status: Literal["done", "stopped"]
    reason: str = ""
    """Why it stopped (an e-stop, lost feedback, lost supervision, rock contact, an abort)."""
    skipped: tuple[SkippedPose, ...] = ()
    """Poses no move reached clear of the rock, each with why."""


EVENT_DATA: dict[EventKind, type[EventData]] = {
    m.kind: m
    for m in (
        RoundStarted,
        RoundRestored,
        HoleStarted,
        HoleCollared,
        HoleSlid,
        ScanDistrusted,
        HoleDrilled,
        HoleSkipped,
        RoundFinished,
        RoundAborted,
        PhaseEntered,
        Paused,
        Estopped,
        Faulted,
        Resumed,
        ResetDone,
        SupervisionLost,
        PoseHeld,
        CalibrationEnded,
    )
}
"""The payload model of each event kind; every kind has one (tests/controller/test_wire_events.py)."""


class Event(Msg):
    """One event as published: its ``data`` is refused unless it is its kind's payload."""

    rig_id: str
    boot: str = ""
    """Which run of the controller process sent it: ``seq`` restarts with every boot."""
    seq: int
    kind: EventKind
    t_s: float
    data: dict[str, Any]

    @model_validator(mode="after")
    def _data_fits_kind(self) -> Event:
        try:
            EVENT_DATA[self.kind].model_validate(self.data)
        except ValidationError as exc:
            first = exc.errors()[0]
            where = ".".join(str(p) for p in ("data", *first["loc"]))
            raise ValueError(f"{where}: {first['msg']} (not a {self.kind} event)") from None
        return self

    @property
    def payload(self) -> EventData:
        """``data`` as its kind's model."""
        return EVENT_DATA[self.kind].model_validate(self.data)


class StartReply(BaseModel):
    """``Reply.data`` of an accepted ``cmd/start``."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    round_id: str


class ResetReply(BaseModel):
    """``Reply.data`` of a ``cmd/reset`` that cleared something: where it left the rig."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    phase: str


class DescribeReply(BaseModel):
    """``Reply.data`` of ``cmd/describe``: the rig model (the rig file, validated) and its URDF."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    rig_id: str
    rig: dict[str, Any]
    urdf: str
    paper_faithful: bool = False
    """The controller runs the paper's strictly sequential Algorithm 1 (``--paper-faithful``):
    no feed reserve, no overlapped phases; the console orders and predicts its rounds so."""


class EventsReply(BaseModel):
    """``Reply.data`` of ``cmd/events``: the controller's boot and the events asked for."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    boot: str
    events: tuple[Event, ...]


COMMANDS: dict[str, type[Msg]] = {
    "describe": Empty,
    "check": CheckCmd,
    "start": StartCmd,
    "pause": RoundCmd,
    "resume": RoundCmd,
    "abort": RoundCmd,
    "estop": EstopCmd,
    "reset": ResetCmd,
    "events": EventsCmd,
    "calibrate": CalibrateCmd,
    "pose_measured": PoseMeasuredCmd,
}
"""The request model of each ``cmd/<verb>`` queryable."""

M = TypeVar("M", bound=BaseModel)


def parse(model: type[M], raw: bytes | str | None) -> M:
    """Decode a message; the version is checked first so an old or new peer gets a clear reason."""
    try:
        doc = json.loads(raw or b"{}")
    except (ValueError, RecursionError) as exc:  # bad JSON or UTF-8, a 5000-digit integer
        raise SchemaError(f"{model.__name__}: not JSON ({exc})") from None
    if not isinstance(doc, dict):
        raise SchemaError(f"{model.__name__}: expected a JSON object")
    if doc.get("v", VERSION) != VERSION:
        raise SchemaError(
            f"{model.__name__}: message version {doc.get('v')!r} is not supported (this rig speaks version {VERSION})"
        )
    try:
        return model.model_validate(doc)
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(p) for p in first["loc"]) or "(message)"
        raise SchemaError(
            f"{model.__name__}: {where}: {first['msg']} ({exc.error_count()} problem(s))"
        ) from None


def dump(msg: BaseModel) -> bytes:
    return msg.model_dump_json().encode()
