"""A round's life on the server: the plan in the rig frame, the check, the approval checklist,
the commands to the rig, the controller's events, and the report.

    created → checked → approved → running ⇄ paused → finished | aborted | fault | estop

The checklist is enforced, not shown: :func:`checklist` is evaluated again at approve and at
start, and a failing item refuses the request (409) with the item named. What the approval
covered (plan, survey, exclusions, check result) is pinned by a digest taken at the check.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import re
from dataclasses import dataclass
from datetime import UTC, datetime
from enum import StrEnum
from typing import Any

import numpy as np
from sqlalchemy import select
from sqlalchemy.exc import OperationalError
from sqlalchemy.orm import Session

from controller.errors import JumboError, Problem
from controller.plans import Plan
from controller.plans.asdrilled import AsDrilled, validate_as_drilled
from controller.plans.model import validate_plan_data
from controller.report import Report, build_report
from controller.rig_model import RigModel
from controller.survey import Registration, Survey, plan_to_rig, register
from controller.timing import hole_phase_s
from controller.wire import EventKind
from server.db import (
    AuditRow,
    Database,
    EventRow,
    FaceScanRow,
    PlanRow,
    RoundRow,
    SurveyRow,
    lock_again,
    lock_for_change,
    utcnow,
)
from server.kept import Kept


class RoundStatus(StrEnum):
    """A round's status in the console (stored as its value). From ``created`` through
    ``checked`` and ``approved`` it is the console's; from the start it follows the rig's phase
    (:data:`PHASE_STATUS`) until it is ``finished`` or ``aborted``."""

    CREATED = "created"
    CHECKED = "checked"
    APPROVED = "approved"
    RUNNING = "running"
    PAUSED = "paused"
    FAULT = "fault"
    ESTOP = "estop"
    FINISHED = "finished"
    ABORTED = "aborted"


S = RoundStatus
TERMINAL = (S.FINISHED, S.ABORTED)
SENT_TO_RIG = (S.APPROVED, S.RUNNING, S.PAUSED, S.FAULT, S.ESTOP, S.FINISHED, S.ABORTED)
"""A round's statuses once the server may have sent it to its rig (the start goes out while it
is ``approved``): a rig's event is filed under a round only then."""
FOLLOWS_RIG = (S.APPROVED, S.RUNNING, S.PAUSED, S.FAULT, S.ESTOP)
"""The statuses the rig's phase moves on (:func:`apply_state`)."""
STOPPED = (S.FAULT, S.ESTOP)
PHASE_STATUS = {
    "DONE": S.FINISHED,
    "ABORTED": S.ABORTED,
    "PAUSED": S.PAUSED,
    "FAULT": S.FAULT,
    "ESTOP": S.ESTOP,
}
STOP_PHASES = tuple(p for p, status in PHASE_STATUS.items() if status in (S.PAUSED, *STOPPED))
"""The rig's phases that stop a round without ending it."""


class ConflictError(JumboError):
    """The request is understood but the round's state refuses it (HTTP 409)."""


def digest(obj: Any) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()


PLANS_KEPT = 32
"""How many validated plans :func:`plan_of` keeps (a 2000-hole plan is some 2 MB of objects)."""
_plans: Kept[tuple[int, str], Plan] = Kept(PLANS_KEPT)


def plan_of(row: PlanRow) -> Plan:
    """The stored plan, validated once: a plan row never changes (it has no update and no
    delete), so its id and its file's SHA-256 name it. Validated again on every read, a
    2000-hole plan cost a round's read some 80 ms of the GIL, and four viewers reading it held
    the e-stop (an attack review)."""
    key = (row.id, row.sha256)
    plan = _plans.get(key)
    return plan if plan is not None else _plans.put(key, validate_plan_data(row.doc, row.filename))


def registration_of(rig: RigModel, survey: SurveyRow) -> Registration:
    return register(Survey.model_validate(survey.doc), rig, survey.name)


def plan_in_rig(rig: RigModel, plan_row: PlanRow, survey: SurveyRow | None) -> Plan:
    """The plan's holes in the rig frame: as they are for a rig-frame plan, through the survey's
    ``T_rig_plan`` for a plan-frame (site) plan."""
    return placed(rig, plan_row, survey)[0]


PLACED_LIMIT_M = 100.0
"""A site plan's hole placed by a survey farther than this from the rig is not in front of it
(a boom reaches ~12 m; the face stands within ~20 m): the survey is of another site."""


def placed_far(plan: Plan, plan_row: PlanRow, survey: SurveyRow) -> str | None:
    """Why ``survey`` cannot be the one of ``plan``'s site (its holes, placed by it, lie beyond
    :data:`PLACED_LIMIT_M` from the rig), or ``None``. The check would blame the boom's reach."""
    far = np.linalg.norm(plan.collars_m(), axis=1)
    if not len(far) or float(far.max()) <= PLACED_LIMIT_M:
        return None
    worst = plan.holes[int(np.argmax(far))].id
    return (
        f"survey {survey.id} places plan {plan_row.id}'s holes up to {float(far.max()):.0f} m "
        f"from the rig (hole {worst}; within {PLACED_LIMIT_M:.0f} m expected): its plan targets "
        "are of another site than this plan's"
    )


def placed(
    rig: RigModel, plan_row: PlanRow, survey: SurveyRow | None
) -> tuple[Plan, dict[str, float]]:
    """:func:`plan_in_rig`, and the registration's 1σ collar error at each hole (m; none for a
    rig-frame plan)."""
    plan = plan_of(plan_row)
    if plan.frame == "rig":
        return plan, {}
    if survey is None:
        raise ConflictError(f"plan {plan_row.id} is in the site frame: the round needs a survey")
    reg = registration_of(rig, survey)
    sigma = reg.point_sigma_m(plan.collars_m())
    return plan_to_rig(plan, reg), {h.id: float(s) for h, s in zip(plan.holes, sigma, strict=True)}


def latest_face_scan(db: Session, round_id: int) -> FaceScanRow | None:
    """The round's face scan: the newest uploaded (earlier ones are kept, never used again)."""
    return db.scalars(
        select(FaceScanRow)
        .where(FaceScanRow.round_id == round_id)
        .order_by(FaceScanRow.id.desc())
        .limit(1)
    ).first()


ESTOP_RECORD_ATTEMPTS = 40
"""An e-stop's record, written after the answer, waits out a locked database this many times
(about 35 s) rather than be dropped."""


def record_estop(
    db: Session, user: str, round_id: int | None, at: datetime, detail: str = ""
) -> None:
    """After an e-stop's answer: the audit row (stamped with the time of the e-stop) and the
    round's status, unless a later act on the round (a reset, a resume) was recorded first."""
    rnd = None
    if round_id:  # as of now, under its database lock (a finish recorded meanwhile stays)
        lock_for_change(db, "rounds", round_id)
        rnd = db.get(RoundRow, round_id, populate_existing=True)
    audit(db, user, "estop", round_id, detail, at=at)
    if rnd is None or rnd.status not in (S.RUNNING, S.PAUSED, S.FAULT):
        return
    later = db.scalar(
        select(AuditRow.id).where(AuditRow.round_id == rnd.id, AuditRow.at > at).limit(1)
    )
    if later is None:
        rnd.status = S.ESTOP


def audit(
    db: Session,
    user: str,
    action: str,
    round_id: int | None,
    detail: str = "",
    at: datetime | None = None,
) -> None:
    """``at``: when it was done, if the record is written later (the e-stop's)."""
    db.add(
        AuditRow(username=user, action=action, round_id=round_id, detail=detail, at=at or utcnow())
    )


def round_to_record(db: Session, round_id: int) -> RoundRow | None:
    """The round read again under its lock, to record what its rig has just done (a start, a
    pause, an abort, a resume, a reset), with :func:`~server.db.lock_again`'s patience.

    ``None`` if another request of this server keeps the round, or the database stays locked,
    past that patience. The rig has acted all the same, so the request is not refused with
    "nothing changed": the caller audits it on its own (:func:`audit_apart`) and leaves the
    round's status to the rig's phase, which the event worker follows within a second
    (``server/ingest.py``)."""
    try:
        lock_again(db, "rounds", round_id)
    except OperationalError:
        db.rollback()
        return None
    rnd = db.get(RoundRow, round_id, populate_existing=True)
    assert rnd is not None  # rounds are never deleted
    return rnd


def audit_apart(
    database: Database,
    user: str,
    action: str,
    round_id: int | None,
    detail: str,
    why: str = "the round was busy",
) -> None:
    """The audit of what a rig did, or may have done, in a unit of work of its own: when the
    round could not be had to record it with (:func:`round_to_record`), or the rig did not
    answer (``why``)."""
    note = f"{detail}; the round's status left to the rig's phase ({why})"
    database.run(lambda s: audit(s, user, action, round_id, note.lstrip("; ")))


@dataclass(frozen=True)
class Item:
    key: str
    ok: bool
    text: str
    holes: tuple[str, ...] = ()
    """The holes the item is about, all of them (its text names at most ten): those an
    approval accepts by name (``holdable``, ``cut``)."""


def checklist(
    db: Session,
    rnd: RoundRow,
    unreachable: list[str] | None,
    online: bool,
    machine_ok: bool | None,
    latched: str | None = None,
) -> list[Item]:
    """What approve and start need, each item with what it says now. ``unreachable``: the holes
    the round's check found unreachable and that are not excluded, in the plan's order; ``None``
    before the check. ``latched``: the rig's phase when it holds a latched stop (ESTOP, FAULT):
    the item says so (a round may still be approved meanwhile; the rig itself refuses the start
    until the reset)."""
    plan_row = db.get(PlanRow, rnd.plan_id)
    assert plan_row is not None
    survey = db.get(SurveyRow, rnd.survey_id) if rnd.survey_id else None
    items: list[Item] = []
    if plan_row.frame == "plan" and survey is None:
        items.append(Item("registration", False, "the plan is in the site frame: add a survey"))
    elif survey is not None:
        reg = survey.registration
        ok = reg["rms_m"] <= reg["rms_tolerance_m"]
        unused = (
            "; the plan is in the rig frame: the survey places none of its holes (only a face "
            "scan in the scanner's frame)"
            if plan_row.frame == "rig"
            else ""
        )
        items.append(
            Item(
                "registration",
                ok,
                f"registration RMS {reg['rms_m'] * 1000:.1f} mm (tolerance {reg['rms_tolerance_m'] * 1000:.0f} mm)"
                + unused,
            )
        )
    else:
        items.append(Item("registration", True, "the plan is in the rig frame: no registration"))
    if unreachable is None:
        items.append(Item("reachable", False, "not checked yet: run the check"))
    else:
        bad = unreachable
        items.append(
            Item(
                "reachable",
                not bad,
                "every hole reachable or excluded"
                if not bad
                else f"{len(bad)} hole(s) unreachable and not excluded: {', '.join(bad[:10])}",
            )
        )
        same = rnd.check_digest == pinned_digest(plan_row, survey)
        items.append(
            Item(
                "unchanged",
                same,
                "plan and survey unchanged since the check"
                if same
                else "plan or survey changed since the check: check again",
            )
        )
    items.append(
        Item(
            "online", online, f"rig {rnd.rig_id} online" if online else f"rig {rnd.rig_id} offline"
        )
    )
    if latched and machine_ok:  # approvable; the rig refuses the start until the reset
        machine = Item(
            "machine",
            True,
            f"machine ready, but rig {rnd.rig_id} holds a latched {latched}: "
            "reset it before the start",
        )
    elif machine_ok:
        machine = Item(
            "machine", True, "machine ready: e-stop released, auto mode, CAN feedback fresh"
        )
    else:
        machine = Item(
            "machine", False, "machine not ready: e-stop pressed, manual mode, or no CAN feedback"
        )
    items.append(machine)
    return items


def pinned_digest(plan_row: PlanRow, survey: SurveyRow | None) -> str:
    """What the check covered: the plan's and the survey's bytes. (Both are immutable rows
    today; the digest keeps the promise even if an edit path is ever added.)"""
    return digest([plan_row.sha256, survey.sha256 if survey else None])


def holes_for_controller(plan: Plan, excluded: list[Any]) -> list[dict[str, Any]]:
    skip = set(excluded)
    return [
        {"id": h.id, "collar": list(h.collar), "toe": list(h.toe)}
        for h in plan.holes
        if h.id not in skip
    ]


_CONTROLLER_ROUND_ID = re.compile(r"R([0-9]{1,18})(?:-[0-9a-f]{1,16})?")


def round_of_controller_id(name: str | None) -> int | None:
    """The database id in a controller's round id ``R<id>[-<tag>]``; whether that row is the
    round the controller means is :func:`started_here`'s question, which compares the tag."""
    m = _CONTROLLER_ROUND_ID.fullmatch(name) if isinstance(name, str) else None
    return int(m.group(1)) if m else None


def started_here(db: Session, rid: int | None, rig_id: str, name: str | None) -> int | None:
    """``rid`` if it is a round this server sent to ``rig_id`` and, when the controller's
    ``name`` of the round is given, the round of that tag; else ``None``. So the rig's events
    of any other round are kept as the rig's, never filed under a round not theirs."""
    if rid is None:
        return None
    rnd = db.get(RoundRow, rid)
    if rnd is None or rnd.rig_id != rig_id or rnd.status not in SENT_TO_RIG:
        return None
    if name is not None and name != rnd.rig_round:
        return None
    return rid


def _status_of(rnd: RoundRow, phase: str) -> str:
    """The round's status the controller's phase says (IDLE says nothing)."""
    return PHASE_STATUS.get(phase, S.RUNNING if phase not in ("IDLE",) else rnd.status)


def status_disagrees(rnd: RoundRow, phase: str) -> bool:
    """Whether :func:`apply_state` would change the round's status."""
    return rnd.status in FOLLOWS_RIG and _status_of(rnd, phase) != rnd.status


def apply_state(rnd: RoundRow, phase: str, state_doc: dict[str, Any]) -> bool:
    """Follow the controller's phase; ``True`` when the status changed."""
    rnd.last_state = state_doc
    if status_disagrees(rnd, phase):
        rnd.status = _status_of(rnd, phase)
        return True
    return False


def store_event(db: Session, ev_round: int | None, ev: Any) -> EventRow | None:
    """Insert one controller event once (``rig_id, boot, seq`` is unique); ``None`` if seen."""
    exists = db.scalar(
        select(EventRow.id).where(
            EventRow.rig_id == ev.rig_id, EventRow.boot == ev.boot, EventRow.seq == ev.seq
        )
    )
    if exists is not None:
        return None
    row = EventRow(
        round_id=ev_round,
        rig_id=ev.rig_id,
        boot=ev.boot,
        seq=ev.seq,
        kind=ev.kind,
        t_s=ev.t_s,
        data=ev.data,
    )
    db.add(row)
    return row


def drilled_order(db: Session, round_id: int) -> tuple[str, ...]:
    """The holes the rig has said it drilled in the round, in the order it drilled them (its
    ``hole_drilled`` events)."""
    rows = db.scalars(
        select(EventRow.data)
        .where(EventRow.round_id == round_id, EventRow.kind == EventKind.HOLE_DRILLED)
        .order_by(EventRow.id)
    )
    return tuple(dict.fromkeys(str(d.get("hole")) for d in rows))


def rig_round_here(db: Session, rig_id: str, on_rig: str | None) -> int | None:
    """The round the rig is on (``on_rig``, its controller's round id), if this server
    started it there (:func:`started_here`)."""
    return started_here(db, round_of_controller_id(on_rig), rig_id, on_rig)


def viewed_round(db: Session, rig_id: str, on_rig: str | None) -> RoundRow | None:
    """The round a rig's 3D view shows: the one its controller says it is on (``on_rig``), if
    this server sent it there, else the rig's newest. So a round drilling while a newer one is
    planned shows its own holes under the boom."""
    rid = rig_round_here(db, rig_id, on_rig)
    if rid is not None:
        return db.get(RoundRow, rid)
    return db.scalar(select(RoundRow).where(RoundRow.rig_id == rig_id).order_by(RoundRow.id.desc()))


MAX_SURVEYED_E_M = 1.0
"""A surveyed collar this far from its planned one is not this hole's (the paper's worst,
Table 4: 0.30 m): the survey is of another plan or frame, or in other units."""


def survey_problems(report: Report) -> list[Problem]:
    """What in an as-drilled survey of a round's plan cannot be its: a collar more than
    :data:`MAX_SURVEYED_E_M` from its plan's, a toe behind its collar (the hole's axis more
    than 90° from the plan's)."""
    out = []
    for h in report.holes:
        if h.e is None:
            continue
        if h.e > MAX_SURVEYED_E_M:
            out.append(
                Problem(
                    h.id,
                    "collar",
                    f"{h.e:.2f} m from its planned collar; at most {MAX_SURVEYED_E_M:g} m expected "
                    "(is the survey of this plan, in its frame, in metres?)",
                )
            )
        elif h.angle_deviation_deg is not None and h.angle_deviation_deg > 90.0:
            out.append(
                Problem(
                    h.id,
                    "toe",
                    f"the drilled hole points {h.angle_deviation_deg:.0f}° from its planned axis: "
                    "the toe is behind the collar",
                )
            )
    return out


def controller_as_drilled(db: Session, rnd: RoundRow) -> AsDrilled | None:
    """The controller's own as-drilled estimate from its ``hole_drilled`` events (encoders and
    the model: it does not see the boom's droop), until a scanner survey replaces it."""
    rows = db.scalars(
        select(EventRow)
        .where(EventRow.round_id == rnd.id, EventRow.kind == EventKind.HOLE_DRILLED)
        .order_by(EventRow.id)
    ).all()
    holes: dict[str, dict[str, Any]] = {}
    for r in rows:
        if "collar_rig_m" in r.data:
            holes[r.data["hole"]] = {
                "id": r.data["hole"],
                "collar": r.data["collar_rig_m"],
                "toe": r.data["toe_rig_m"],
                # computed (collar + depth along the modelled feed axis), not measured
                "toe_source": "nominal",
            }
    if not holes:
        return None
    return validate_as_drilled(
        {"name": f"round {rnd.id}, controller", "frame": "rig", "holes": list(holes.values())},
        f"round {rnd.id} controller events",
    )


def _rig_plan(db: Session, rig: RigModel, rnd: RoundRow) -> Plan:
    plan_row = db.get(PlanRow, rnd.plan_id)
    assert plan_row is not None
    survey = db.get(SurveyRow, rnd.survey_id) if rnd.survey_id else None
    return plan_in_rig(rig, plan_row, survey).model_copy(update={"frame": "rig"})


def surveyed(db: Session, rig: RigModel, rnd: RoundRow, drilled: AsDrilled | None = None) -> Report:
    """The round's plan against a scanner's as-drilled survey (``drilled``, or the round's own):
    no timings (they need every phase event; the round page asks for this on every view).
    Raises :class:`JumboError` when the survey cannot be compared with the plan."""
    if drilled is None:
        assert rnd.as_drilled is not None
        drilled = validate_as_drilled(rnd.as_drilled, f"round {rnd.id} as-drilled survey")
    return build_report(_rig_plan(db, rig, rnd), drilled)


def drilled_part(doc: AsDrilled, drilled: set[str], plan_ids: set[str]) -> AsDrilled:
    """A survey as the round's report takes it: of the plan's holes, those the round drilled
    (a scanner surveys the whole face: holes left out, or not reached, are not the round's);
    holes not in the plan stay, and the report lists them as unplanned."""
    kept = tuple(h for h in doc.holes if h.id in drilled or h.id not in plan_ids)
    return doc.model_copy(update={"holes": kept})


TIMED = (
    EventKind.PHASE,
    EventKind.PAUSED,
    EventKind.ESTOP,
    EventKind.FAULT,
    EventKind.RESUMED,
    EventKind.ROUND_FINISHED,
    EventKind.ROUND_ABORTED,
)
"""The events a round's per-hole times are summed from (:func:`controller.timing.hole_phase_s`):
the phases, the stops and resumes (a stop's time is no hole's), and the round's end."""


def report_for(db: Session, rig: RigModel, rnd: RoundRow) -> tuple[Report, str] | None:
    """The round's accuracy report: of the holes the round drilled, from the scanner's survey
    if one was uploaded, else from the controller's own estimate."""
    order = drilled_order(db, rnd.id)
    against: tuple[tuple[str, str], ...] = ()
    if rnd.as_drilled is not None:
        doc = validate_as_drilled(rnd.as_drilled, f"round {rnd.id} as-drilled survey")
        plan = _rig_plan(db, rig, rnd)
        doc = drilled_part(doc, set(order), {h.id for h in plan.holes})
        report, source = build_report(plan, doc), rnd.as_drilled_source or "survey"
        own = controller_as_drilled(db, rnd)
        if own is not None:
            against = (
                ("the rig's own estimate", survey_against_rig(report, build_report(plan, own))),
            )
    else:
        got = controller_as_drilled(db, rnd)
        if got is None:
            return None
        report = build_report(_rig_plan(db, rig, rnd), got)
        source = "controller (encoders and model, not a scanner survey)"
    phases = db.scalars(
        select(EventRow)
        .where(EventRow.round_id == rnd.id, EventRow.kind.in_(TIMED))
        .order_by(EventRow.id)
    ).all()
    timings = hole_phase_s([{**r.data, "kind": r.kind, "t_s": r.t_s} for r in phases])
    return (
        dataclasses.replace(
            report,
            timings=timings,
            drilled_order=order,
            record=round_record(rnd, source) + against,
        ),
        source,
    )


SURVEY_DISAGREES_M = 0.05
"""A survey's collars this far from the rig's own on average: worth a look. The rig measures
its collars through its encoders and model to a few centimetres (``hole_collared``); a
survey further from them is of another frame or registration, or the rig's calibration is off."""


def survey_against_rig(survey: Report, rig_own: Report) -> str:
    """How the scanner's survey compares with the rig's own measurement of the same holes: the
    rig's mean e, and the mean distance between their collars; flagged beyond
    :data:`SURVEY_DISAGREES_M`."""
    own = {h.id: h for h in rig_own.holes if h.drilled_collar is not None and h.e is not None}
    pairs = [
        (np.array(h.drilled_collar), np.array(own[h.id].drilled_collar), own[h.id].e)
        for h in survey.holes
        if h.drilled_collar is not None and h.id in own
    ]
    if not pairs:
        return "no hole of the survey is one the rig measured"
    apart = float(np.mean([np.linalg.norm(a - b) for a, b, _ in pairs]))
    mean_e = sum(float(e or 0.0) for _, _, e in pairs) / len(pairs)
    text = (
        f"mean e {mean_e * 100:.1f} cm over {len(pairs)} holes; the survey's collars are "
        f"{apart * 100:.1f} cm from the rig's on average"
    )
    if apart > SURVEY_DISAGREES_M:
        text += (
            f": more than {SURVEY_DISAGREES_M * 100:.0f} cm, check the survey's frame and "
            "registration, or the rig's calibration"
        )
    return text


def round_record(rnd: RoundRow, source: str) -> tuple[tuple[str, str], ...]:
    """What a round's report is the record of: the round, its rig, its status, who created
    and approved it and when (UTC), where its as-drilled collars come from."""

    def when(t: datetime | None) -> str:
        return "" if t is None else f"{t:%Y-%m-%d %H:%M} UTC"

    approved = (
        f"{when(rnd.approved_at) or 'at a time not recorded'} by {rnd.approved_by}"
        if rnd.approved_by
        else "not approved"
    )
    return (
        ("round", str(rnd.id)),
        ("rig", rnd.rig_id),
        ("status", rnd.status),
        ("created", f"{when(rnd.created_at)} by {rnd.created_by}"),
        ("approved", approved),
        ("as-drilled collars", source),
        ("report made", when(datetime.now(UTC))),
    )
