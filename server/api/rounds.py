"""Rounds: create from plan + survey + rig, check through the controller, exclude holes, approve,
start, pause, resume, abort, e-stop; events. (A round's files, its face scan, as-drilled survey
and report: ``server/api/round_files.py``.)"""

from __future__ import annotations

import hashlib
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime
from typing import Annotated, Any, Literal

import numpy as np
from fastapi import APIRouter, HTTPException, Query, Request
from fastapi.responses import Response
from pydantic import BaseModel, ConfigDict, Field, ValidationError
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from controller import wire
from controller.approval import holes_digest
from controller.errors import JumboError
from controller.facescan import load_scan, scan_fields, scan_refusal
from controller.plans.model import CUT_TYPES, MAX_HOLES
from controller.predict import predict_holes, predicted_s
from controller.rig_model import RigModel
from controller.sequencer import Phase
from controller.sequencer.state import face_of
from controller.sequencer.types import HoleTarget
from controller.sequencing import PlannedSequence, describe, format_ranks, sequence_holes
from controller.tolerance import DEFAULT_TOLERANCES_M, cannot_hold
from controller.wire import CheckReply, EventKind, Vec3
from server.colours import hole_shown
from server.db import (
    AsDrilledRow,
    Database,
    EventRow,
    FaceScanRow,
    PlanRow,
    RoundRow,
    SurveyRow,
    away_from_database,
    lock_again,
    lock_for_change,
    utcnow,
)
from server.deps import (
    MAX_ID,
    ApiIn,
    AppContext,
    Caller,
    CtxDep,
    DbDep,
    Operator,
    PathId,
    QueryCount,
    RawBody,
    Viewer,
    allowed,
    parsed,
)
from server.lanes import in_lane
from server.link import unanswered
from server.responses import json_list, json_with
from server.rounds import (
    ESTOP_RECORD_ATTEMPTS,
    STOPPED,
    TERMINAL,
    ConflictError,
    Item,
    audit,
    audit_apart,
    checklist,
    holes_for_controller,
    latest_face_scan,
    pinned_digest,
    placed,
    placed_far,
    plan_in_rig,
    record_estop,
    rig_round_here,
    round_to_record,
    surveyed,
    viewed_round,
)
from server.rounds import RoundStatus as S
from server.strictjson import StrictJsonRoute

log = logging.getLogger("jumbo.server")

router = APIRouter(route_class=StrictJsonRoute, prefix="/api/rounds", tags=["rounds"])

LATCHED_PHASES = (Phase.ESTOP.name, Phase.FAULT.name)
"""The rig's phases that hold a latched stop: the checklist says so until the reset."""


class RoundIn(ApiIn):
    plan_id: int = Field(ge=1, le=MAX_ID)
    survey_id: int | None = Field(default=None, ge=1, le=MAX_ID)
    rig_id: str = Field(default="r1", min_length=1, max_length=64)


class ExcludedIn(ApiIn):
    holes: list[str] = Field(max_length=MAX_HOLES)


class ItemOut(BaseModel):
    key: str
    ok: bool
    text: str
    holes: list[str] = []
    """The holes the item is about, all of them: an approval accepts those of ``holdable`` and
    ``cut`` by naming them (:class:`ApproveIn`)."""


class RoundOut(BaseModel):
    id: int
    plan_id: int
    survey_id: int | None
    rig_id: str
    status: str
    excluded: list[str]
    approved_by: str | None
    approved_at: datetime | None
    created_by: str
    created_at: datetime
    rig_round: str
    """The id the rig knows this round by (its states and events name it), ``R<id>-<tag>``."""


class HoleOut(BaseModel):
    model_config = ConfigDict(frozen=True)  # kept and shared between reads (``shown_holes``)

    id: str
    type: str
    collar_rig_m: tuple[float, float, float]
    toe_rig_m: tuple[float, float, float]
    reachable: bool | None
    reason: str | None
    move_s: float | None
    excluded: bool
    status: str
    """planned | excluded | unreachable | drilling | drilled | skipped"""
    e_m: float | None
    """The hole's one collar deviation e: the scanner's (``e_source`` surveyed) once an
    as-drilled survey is attached, else the controller's at contact (rig-measured)."""
    e_source: Literal["rig-measured", "surveyed"] | None = None
    collar_drilled_rig_m: tuple[float, float, float] | None = None
    """Where the hole was collared, by the same source as ``e_m``."""
    tolerance_m: float
    """The hole type's collar tolerance (``controller/tolerance.py``)."""
    registration_sigma_m: float | None
    """The registration's 1σ collar error at the hole (none for a rig-frame plan)."""
    cannot_hold: str | None
    """Why the registration alone cannot hold the hole within its tolerance, or none."""
    verdict: str | None
    """The controller's tolerance verdict at contact: within, at risk or out."""
    slides: int = 0
    """Touches of the rock on which the feeder front slid (``hole_slid`` events)."""
    recollars: int = 0
    """How many of them it was collared again after (the rest: kept, or the hole skipped)."""
    shown: str = "planned"
    """How the face and 3D views show it (``server.colours.hole_shown``): its status, or once
    it has an e, within / at risk / out of its type's tolerance."""


class FaceScanOut(BaseModel):
    id: int
    filename: str
    frame: str
    n_points: int
    holes_on_scan: int
    created_by: str
    created_at: datetime


def _scan_out(row: FaceScanRow | None) -> FaceScanOut | None:
    if row is None:
        return None
    on = sum(f.get("rock_along_m") is not None for f in row.holes.values())
    return FaceScanOut(
        id=row.id,
        filename=row.filename,
        frame=row.frame,
        n_points=row.n_points,
        holes_on_scan=on,
        created_by=row.created_by,
        created_at=row.created_at,
    )


class AsDrilledOut(BaseModel):
    """An as-drilled survey uploaded for the round (kept as it came, ``as_drilled_uploads``)."""

    id: int
    filename: str
    sha256: str
    created_by: str
    created_at: datetime


class RoundDetail(RoundOut):
    checklist: list[ItemOut]
    ready: bool
    holes: list[HoleOut]
    move_total_s: float | None
    state: dict[str, Any] | None
    rig_online: bool
    as_drilled_source: str | None
    face_scan: FaceScanOut | None
    """The face scan uploaded for the round (the newest), if any."""
    as_drilled_uploads: list[AsDrilledOut] = []
    """Every as-drilled survey uploaded for the round, oldest first; the newest is the
    report's (``as_drilled_source``)."""
    drill_order: dict[str, Any] | None
    """The order approved (``ids``, ``method``, ``move_s``, ``plan_order_move_s``, ``text``),
    once the round is approved; the start sends it."""
    viewer_round: int | None = None
    """The round whose holes the rig's 3D view shows (the rig's, not the page's:
    :func:`server.rounds.viewed_round`)."""
    check_order: dict[str, Any] | None = None
    """The order the last check found for the holes then kept (the same keys): the approval
    fixes it, unless the exclusions, the rig's model or the order settings changed since."""
    cut_not_drilled: list[str] = []
    """The holes of the round's cut the rig skipped, and once the round ended those it never
    drilled (:func:`cut_not_drilled`): the round page warns, fired so it may not break out."""


class EventOut(BaseModel):
    id: int
    kind: str
    t_s: float
    data: dict[str, Any]
    received_at: datetime


def round_row(db: DbDep, round_id: int, change: bool = False) -> RoundRow:
    """The round; with ``change``, read under the round's lock, as of now (a request changing
    it waits for another's end, so neither undoes the other nor skips its check)."""
    if change:
        lock_for_change(db, "rounds", round_id, hold=True)
    rnd = db.get(RoundRow, round_id, populate_existing=change)
    if rnd is None:
        raise HTTPException(404, f"no round {round_id}")
    return rnd


def _round_after_rig(db: DbDep, round_id: int) -> RoundRow:
    """The round read again under its lock once the rig has answered a check, or the
    approval's slow computation (its order, its prediction) is done: the request went
    :func:`~server.db.away_from_database` meanwhile, and the rig's events may have moved the
    status since. For what moves nothing: refused with a 503 when the round stays busy (what
    a rig did goes by :func:`~server.rounds.round_to_record`, never refused)."""
    lock_again(db, "rounds", round_id)
    rnd = db.get(RoundRow, round_id, populate_existing=True)
    assert rnd is not None  # rounds are never deleted
    return rnd


def _rig_status(ctx: AppContext, rig_id: str) -> tuple[bool, bool | None, dict[str, Any] | None]:
    if ctx.hub is None:
        return False, None, None
    st = ctx.hub.state(rig_id)
    return (
        ctx.hub.online(rig_id),
        st.machine_ok if st else None,
        st.model_dump(mode="json") if st else None,
    )


def _out(rnd: RoundRow) -> RoundOut:
    return RoundOut.model_validate(rnd, from_attributes=True)


HOLE_EVENTS = ("hole_started", "hole_collared", "hole_drilled", "hole_skipped", "hole_slid")
"""The events that say what became of a round's holes."""


@dataclass(frozen=True)
class ShownHoles:
    """A round's holes as its page shows them, the check's total move, and their JSON."""

    holes: list[HoleOut]
    move_total_s: float | None
    json_text: str


def shown_holes(
    db: Session,
    ctx: AppContext,
    rnd: RoundRow,
    plan_row: PlanRow,
    survey: SurveyRow | None,
    keep: bool = False,
) -> ShownHoles:
    """The round's holes, made again only when what they are made from has changed
    (:class:`~server.kept.Kept`): the plan and the survey (immutable rows, named by id and
    digest), the round's check, exclusions and as-drilled survey (counted by the round's
    ``holes_changes``: neither the check nor the survey is loaded to know), and its hole events
    (only ever added: their count and newest id). Each is read before what it names, so what
    is kept is never older than what it is kept as.

    Made, they are kept only with ``keep``: by a request that reads only. Inside a change they
    are not, as the change may still be rolled back (a full disk) and its count then be another
    change's; within its own unit of work (``db.info``) they are made once."""
    db.flush()  # a change this request made is counted (and ``holes_changes`` read back)
    n_events, newest = db.execute(
        select(func.count(EventRow.id), func.max(EventRow.id)).where(
            EventRow.round_id == rnd.id, EventRow.kind.in_(HOLE_EVENTS)
        )
    ).one()
    made_from = (
        (plan_row.id, plan_row.sha256),
        (survey.id, survey.sha256) if survey is not None else None,
        (n_events, newest),
        rnd.holes_changes,
    )
    kept = ctx.kept_holes.get(rnd.id, made_from)
    if kept is not None:
        return kept
    in_this_unit = db.info.setdefault("shown_holes", {})  # a change reads its round twice
    made = in_this_unit.get((rnd.id, made_from))
    if made is None:
        holes, move_total_s = _made_holes(db, ctx, rnd, plan_row, survey)
        made = in_this_unit[(rnd.id, made_from)] = ShownHoles(holes, move_total_s, json_list(holes))
    return ctx.kept_holes.put(rnd.id, made, made_from) if keep else made


def _made_holes(
    db: Session, ctx: AppContext, rnd: RoundRow, plan_row: PlanRow, survey: SurveyRow | None
) -> tuple[list[HoleOut], float | None]:
    plan, sigma_m = placed(ctx.rig, plan_row, survey)
    checked = CheckReply.model_validate(rnd.check) if rnd.check is not None else None
    check = {h.id: h for h in checked.holes} if checked else {}
    events = db.scalars(
        select(EventRow)
        .where(EventRow.round_id == rnd.id, EventRow.kind.in_(HOLE_EVENTS))
        .order_by(EventRow.id)  # the last event of a hole sets its state: in the rig's order
    ).all()
    slides: dict[str, int] = {}
    recollars: dict[str, int] = {}
    status: dict[str, str] = {}
    e_m: dict[str, float] = {}
    verdict: dict[str, str] = {}
    collar_at: dict[str, tuple[float, float, float]] = {}
    for ev in events:
        hid = str(ev.data.get("hole"))
        if ev.kind == EventKind.HOLE_SLID:  # the hole's status is what the other events say
            slides[hid] = slides.get(hid, 0) + 1
            recollars[hid] = recollars.get(hid, 0) + (ev.data.get("action") == "recollar")
            continue
        status[hid] = {
            "hole_started": "drilling",
            "hole_collared": "drilling",
            "hole_drilled": "drilled",
            "hole_skipped": "skipped",
        }[ev.kind]
        if ev.kind == EventKind.HOLE_COLLARED:
            e_m[hid] = float(ev.data.get("e_m", 0.0))
            if isinstance(ev.data.get("collar_rig_m"), list):
                x, y, z = ev.data["collar_rig_m"]
                collar_at[hid] = (float(x), float(y), float(z))
            if isinstance(ev.data.get("verdict"), str):
                verdict[hid] = ev.data["verdict"]
    # One e per hole: the scanner's for a drilled hole its survey measured, else the rig's.
    e_source: dict[str, Literal["rig-measured", "surveyed"]] = dict.fromkeys(e_m, "rig-measured")
    if rnd.as_drilled is not None:
        try:
            by_scanner = surveyed(db, ctx.rig, rnd).holes
        except JumboError:  # refused at upload since; an older row: the rig's values stand
            by_scanner = ()
        for d in by_scanner:
            if d.e is not None and d.drilled_collar and status.get(d.id) == "drilled":
                e_m[d.id], collar_at[d.id], e_source[d.id] = d.e, d.drilled_collar, "surveyed"
                verdict.pop(d.id, None)  # the rig's verdict was on its own e, not this one
    excluded = set(rnd.excluded)
    holes = []
    for h in plan.holes:
        c = check.get(h.id)
        st = status.get(h.id)
        if st is None:
            st = (
                "excluded"
                if h.id in excluded
                else "unreachable"
                if c and not c.reachable
                else "planned"
            )
        holes.append(
            HoleOut(
                id=h.id,
                type=str(h.type),
                collar_rig_m=h.collar,
                toe_rig_m=h.toe,
                reachable=c.reachable if c else None,
                reason=c.reason if c else None,
                move_s=c.move_s if c else None,
                excluded=h.id in excluded,
                status=st,
                e_m=e_m.get(h.id),
                e_source=e_source.get(h.id),
                collar_drilled_rig_m=collar_at.get(h.id),
                tolerance_m=DEFAULT_TOLERANCES_M[h.type],
                registration_sigma_m=sigma_m.get(h.id),
                cannot_hold=cannot_hold(DEFAULT_TOLERANCES_M[h.type], sigma_m.get(h.id)),
                verdict=verdict.get(h.id),
                slides=slides.get(h.id, 0),
                recollars=recollars.get(h.id, 0),
                shown=hole_shown(
                    st, e_m.get(h.id), DEFAULT_TOLERANCES_M[h.type], verdict.get(h.id)
                ),
            )
        )
    return holes, checked.move_total_s if checked else None


def detail(db: DbDep, ctx: AppContext, rnd: RoundRow, keep: bool = False) -> RoundDetail:
    """The round as the console shows it (``keep``: :func:`shown_holes`)."""
    return detail_shown(db, ctx, rnd, keep)[0]


def round_answer(db: DbDep, ctx: AppContext, rnd: RoundRow, keep: bool = False) -> Response:
    """The round as the console shows it, as a route's answer made on the route's thread, its
    holes' JSON as kept (``keep``: :func:`shown_holes`). (Left to FastAPI, a 2000-hole round's
    answer was serialized on the event loop, 20-30 ms.)"""
    d, shown = detail_shown(db, ctx, rnd, keep)
    return json_with(d, "holes", shown.json_text)


def detail_shown(
    db: DbDep, ctx: AppContext, rnd: RoundRow, keep: bool = False
) -> tuple[RoundDetail, ShownHoles]:
    """The round as the console shows it, and its holes with their JSON (``keep``:
    :func:`shown_holes`)."""
    plan_row = db.get(PlanRow, rnd.plan_id)
    survey = db.get(SurveyRow, rnd.survey_id) if rnd.survey_id else None
    assert plan_row is not None
    online, machine_ok, state = _rig_status(ctx, rnd.rig_id)
    phase = state.get("phase") if state else None
    latched = phase if online and phase in LATCHED_PHASES else None
    shown = shown_holes(db, ctx, rnd, plan_row, survey, keep)
    holes = shown.holes
    unreachable = [h.id for h in holes if h.reachable is False and not h.excluded]
    checked = unreachable if rnd.check_digest is not None else None
    items = checklist(db, rnd, checked, online, machine_ok, latched)
    items += [i for i in (_holdable(holes, rnd), _cut_whole(holes, rnd)) if i is not None]
    live = state if state and state.get("round_id") == rnd.rig_round else None
    d = RoundDetail(
        **_out(rnd).model_dump(),
        checklist=[ItemOut(**{**i.__dict__, "holes": list(i.holes)}) for i in items],
        cut_not_drilled=cut_not_drilled(holes, rnd.status),
        ready=all(i.ok for i in items),
        holes=holes,
        move_total_s=shown.move_total_s,
        state=live or rnd.last_state,
        rig_online=online,
        as_drilled_source=rnd.as_drilled_source,
        face_scan=_scan_out(latest_face_scan(db, rnd.id)),
        as_drilled_uploads=[
            AsDrilledOut.model_validate(r, from_attributes=True)
            for r in db.scalars(
                select(AsDrilledRow)
                .where(AsDrilledRow.round_id == rnd.id)
                .order_by(AsDrilledRow.id)
            )
        ],
        drill_order=rnd.drill_order if rnd.approved_by else None,
        check_order=rnd.check_order if rnd.check_digest is not None else None,
        viewer_round=_viewer_round(db, rnd.rig_id, state),
    )
    return d, shown


def _viewer_round(db: DbDep, rig_id: str, state: dict[str, Any] | None) -> int | None:
    shown = viewed_round(db, rig_id, state.get("round_id") if state else None)
    return shown.id if shown is not None else None


HOLDABLE = "holdable"
"""The checklist item of holes the registration cannot hold within their type's tolerance."""


def unheld_ids(holes: list[HoleOut]) -> list[str]:
    """The holes left in the round that the registration cannot hold within their tolerance
    (:func:`controller.tolerance.cannot_hold`: 2σ of its collar error beyond it)."""
    return [h.id for h in holes if h.cannot_hold and not h.excluded]


def _accepted_item(
    key: str,
    ids: list[str],
    rnd: RoundRow,
    order_key: str,
    what: str,
    advice: str,
    older: str | None = None,
) -> Item | None:
    """A checklist item of holes (``ids``) an approval may accept by name: none without
    them; not ok until the approval accepted them (kept in its drilling order under
    ``order_key`` until it is voided). ``what``: the holes' description after "N hole(s)".
    ``older``: what the console checks, for a round approved before it did (no ``order_key``):
    approved as it is."""
    if not ids:
        return None
    named = ", ".join(ids[:10]) + (" …" if len(ids) > 10 else "")
    order = rnd.drill_order or {}
    holes = tuple(ids)
    if older and rnd.approved_by and order_key not in order:
        said = f"{len(ids)} hole(s) {what}, approved before the console checked {older}: {named}"
        return Item(key, True, said, holes)
    accepted = set(order.get(order_key, [])) if rnd.approved_by else set()
    if set(ids) <= accepted:
        said = f"{len(ids)} hole(s) {what}, accepted at the approval: {named}"
        return Item(key, True, said, holes)
    return Item(key, False, f"{len(ids)} hole(s) {what}: {named}; {advice}", holes)


def _holdable(holes: list[HoleOut], rnd: RoundRow) -> Item | None:
    """The checklist item for :func:`unheld_ids` (``accept_unheld``), so no round is approved
    with such holes unless the operator said so."""
    return _accepted_item(
        HOLDABLE,
        unheld_ids(holes),
        rnd,
        "accepted_unheld",
        "the registration cannot hold within their tolerance",
        "leave them out, survey again with targets nearer the face, or approve accepting them",
    )


CUT = "cut"
"""The checklist item of the cut's holes left out of the round."""


def cut_left_out(holes: list[HoleOut]) -> list[str]:
    """The cut's holes (:data:`CUT_TYPES`) left out of the round, in the plan's order."""
    return [h.id for h in holes if h.type in CUT_TYPES and h.excluded]


def cut_not_drilled(holes: list[HoleOut], status: str) -> list[str]:
    """The cut's holes (:data:`CUT_TYPES`) of the round that the rig skipped, and once the
    round ended (``status`` finished or aborted) those it did not drill, in the plan's order.
    (Those left out before the approval were accepted there, by name.)"""
    ended = status in TERMINAL
    return [
        h.id
        for h in holes
        if h.type in CUT_TYPES
        and not h.excluded
        and (h.status == "skipped" or (ended and h.status != "drilled"))
    ]


def _cut_whole(holes: list[HoleOut], rnd: RoundRow) -> Item | None:
    """The checklist item for :func:`cut_left_out` (``accept_cut_left_out``), as
    :func:`_holdable`'s."""
    return _accepted_item(
        CUT,
        cut_left_out(holes),
        rnd,
        "accepted_cut_left_out",
        "of the cut left out",
        "a round fired without its whole cut may not break out: drill them (include them "
        "again), or approve accepting it",
        older="the cut",
    )


@router.post("", response_model=RoundDetail, status_code=201)
def create_round(body: RoundIn, caller: Operator, db: DbDep, ctx: CtxDep) -> Response:
    if body.rig_id not in ctx.settings.rig_ids:
        raise HTTPException(
            422, f"no rig {body.rig_id!r} here (rigs: {', '.join(ctx.settings.rig_ids)})"
        )
    plan_row = db.get(PlanRow, body.plan_id)
    if plan_row is None:
        raise HTTPException(422, f"no plan {body.plan_id}")
    survey = db.get(SurveyRow, body.survey_id) if body.survey_id is not None else None
    if body.survey_id is not None and survey is None:
        raise HTTPException(422, f"no survey {body.survey_id}")
    try:
        in_rig = plan_in_rig(ctx.rig, plan_row, survey)
    except (ConflictError, JumboError) as exc:
        raise HTTPException(422, str(exc)) from None
    far = placed_far(in_rig, plan_row, survey) if survey and plan_row.frame == "plan" else None
    if far is not None:
        raise HTTPException(422, far)
    rnd = RoundRow(
        plan_id=plan_row.id,
        survey_id=survey.id if survey else None,
        rig_id=body.rig_id,
        status=S.CREATED,
        excluded=[],
        created_by=caller.name,
    )
    db.add(rnd)
    db.flush()
    audit(db, caller.name, "create", rnd.id, f"plan {plan_row.id}, rig {body.rig_id}")
    answer = round_answer(db, ctx, rnd)
    answer.status_code = 201
    return answer


@router.get("", response_model=list[RoundOut])
def list_rounds(caller: Viewer, db: DbDep) -> list[RoundOut]:
    return [_out(r) for r in db.scalars(select(RoundRow).order_by(RoundRow.id.desc())).all()]


@router.get("/{round_id}", response_model=RoundDetail)
def get_round(round_id: PathId, caller: Viewer, db: DbDep, ctx: CtxDep) -> Response:
    """The round as the console shows it, its holes' JSON as kept (:func:`shown_holes`: a
    viewer's read of a big round holds no e-stop)."""
    return round_answer(db, ctx, round_row(db, round_id), keep=True)


def refuse_if_started(rnd: RoundRow, what: str) -> None:
    if rnd.status not in (S.CREATED, S.CHECKED, S.APPROVED):
        raise HTTPException(409, f"round {rnd.id} is {rnd.status}: cannot {what} it now")


@router.post("/{round_id}/check", response_model=RoundDetail)
def check_round(round_id: PathId, caller: Operator, db: DbDep, ctx: CtxDep) -> Response:
    """Every hole through the rig's inverse kinematics (the controller answers): reachable or
    why not, joints, feeder telescope, estimated boom move times. Voids an approval."""
    rnd = round_row(db, round_id, change=True)
    refuse_if_started(rnd, "check")
    if ctx.hub is None or not ctx.hub.online(rnd.rig_id):
        raise HTTPException(409, f"rig {rnd.rig_id} is offline: the check needs its controller")
    plan_row = db.get(PlanRow, rnd.plan_id)
    survey = db.get(SurveyRow, rnd.survey_id) if rnd.survey_id else None
    assert plan_row is not None
    plan = plan_in_rig(ctx.rig, plan_row, survey)
    asked = holes_for_controller(plan, [])
    rig_id, excluded = rnd.rig_id, set(rnd.excluded)
    uploaded_scan = latest_face_scan(db, rnd.id) is not None  # bounded at its upload
    away_from_database(db)  # while the rig answers, other writers (its events, logins) go on
    reply = ctx.hub.command(rig_id, "check", {"holes": asked})
    if not reply.ok:
        raise HTTPException(409, f"rig {rnd.rig_id} refused the check: {reply.reason}")
    try:
        answer = CheckReply.model_validate(reply.data)
    except ValidationError as exc:
        raise HTTPException(
            502, f"rig {rnd.rig_id} answered the check with something else: {exc.errors()[0]}"
        ) from None
    if [h.id for h in answer.holes] != [h["id"] for h in asked]:
        raise HTTPException(502, f"rig {rnd.rig_id} answered the check for other holes")
    if not uploaded_scan:
        answer = _bounded_by_sim_scan(ctx, rig_id, answer, asked)
    # the order the approval would fix, for the operator to see before approving: the holes
    # reachable and not left out (the hold keeps the exclusions as they are meanwhile)
    reachable = {c.id for c in answer.holes if c.reachable}
    kept = [
        (h.id, str(h.type), h.collar, h.toe)
        for h in plan.holes
        if h.id in reachable and h.id not in excluded
    ]
    proposed = _proposed_order(ctx, rig_id, kept) if kept else None
    rnd = _round_after_rig(db, round_id)
    refuse_if_started(rnd, "check")
    rnd.check = answer.model_dump(mode="json")
    rnd.check_digest = pinned_digest(plan_row, survey)
    # (holes left out meanwhile, by another server on the same database: none shown)
    rnd.check_order = proposed if set(rnd.excluded) == excluded else None
    void_approval(rnd)
    return round_answer(db, ctx, rnd)


def _bounded_by_sim_scan(
    ctx: AppContext, rig_id: str, answer: CheckReply, asked: list[dict[str, Any]]
) -> CheckReply:
    """The check as the start will find it on ``jumbo up``'s simulated rock: a hole whose scanned
    rock the rig would refuse at the start (:func:`~controller.facescan.scan_refusal`: a plan
    for another face than the one the rig stands at) is not reachable, with the scan's reason,
    so the checklist says so before the approval instead of the start refusing the round. An
    uploaded scan was bounded so at its upload."""
    path = ctx.settings.sim_face_scan.get(rig_id)
    if path is None or not path.exists():
        return answer
    try:
        points = load_scan(path)
    except JumboError as exc:
        raise HTTPException(409, f"the face scan cannot be used: {exc}") from None
    fields = scan_fields(points, [(h["id"], h["collar"], h["toe"]) for h in asked])
    clearance_m = ctx.rig.feeder.approach_clearance_m
    creep_m = ctx.rig.control.approach_slow_zone_m
    holes = []
    for c in answer.holes:
        f = fields[c.id]
        why = scan_refusal(f["rock_along_m"], f["slope_deg"], clearance_m, creep_m)
        if c.reachable and why is not None:
            c = c.model_copy(update={"reachable": False, "reason": f"face scan: {why}"})
        holes.append(c)
    return answer.model_copy(update={"holes": tuple(holes)})


def _proposed_order(
    ctx: AppContext, rig_id: str, kept: list[tuple[str, str, Vec3, Vec3]]
) -> dict[str, Any] | None:
    """The drilling order of ``kept`` (id, type, collar, toe; rig frame) by the rig's model,
    as the check shows it and the approval fixes it (:func:`_order_record`). An order that
    cannot be had is logged and none is shown: the check stands, and the approval solves."""
    rig = _rig_model(ctx, rig_id, "the check")
    try:
        return _order_record(ctx, _drilling_order(ctx, rig, kept), rig)
    except Exception:  # the reachability answer is kept whatever the solver did
        log.exception("rig %s: no drilling order at the check", rig_id)
        return None


def _order_record(ctx: AppContext, order: PlannedSequence, rig: Described) -> dict[str, Any]:
    """An order as the round keeps it: its ids, how it was found, its boom move time against
    the plan's order, its line for a person, and what it was solved with (the server's
    ``sequence`` and ``precedence`` settings, the rig's model and its digest): the approval
    takes the check's order only if all of these still hold."""
    return {
        "ids": order.ids,
        "method": order.method,
        "move_s": order.move_s,
        "plan_order_move_s": order.plan_order_move_s,
        "text": describe(order),
        "model": rig.said,
        "model_digest": _model_digest(rig),
        "settings": _order_settings(ctx),
    }


def _model_digest(rig: Described) -> str:
    """What identifies the rig's model: a controller restarted with another (calibrated again)
    rig file, or in the other mode, describes itself with the same words and another digest."""
    said = rig.model.model_dump_json() + f"; paper_faithful={rig.paper_faithful}"
    return hashlib.sha256(said.encode()).hexdigest()


def _order_settings(ctx: AppContext) -> str:
    """The settings an order is solved with, as they take effect (the ranks, the default's
    included: an empty ``precedence`` is the default's, not none)."""
    return f"sequence={ctx.settings.sequence}; precedence={format_ranks(ctx.settings.ranks())}"


@router.put(
    "/{round_id}/excluded",
    response_model=RoundDetail,
    openapi_extra={
        "requestBody": {
            "required": True,
            "content": {"application/json": {"schema": ExcludedIn.model_json_schema()}},
        }
    },
)
def set_excluded(
    round_id: PathId, raw: RawBody, caller: Operator, db: DbDep, ctx: CtxDep
) -> Response:
    """The holes the operator leaves out of this round. Voids an approval. (Up to a plan's
    2000 ids, some 500 kB: decoded here, on a worker thread.)"""
    body = parsed(ExcludedIn, raw)
    rnd = round_row(db, round_id, change=True)
    refuse_if_started(rnd, "change the exclusions of")
    plan_row = db.get(PlanRow, rnd.plan_id)
    assert plan_row is not None
    ids = {h["id"] for h in plan_row.doc["holes"]}
    unknown = [h for h in body.holes if h not in ids]
    if unknown:
        raise HTTPException(422, f"no hole(s) {', '.join(unknown[:10])} in plan {plan_row.id}")
    if len(set(body.holes)) == len(ids):
        raise HTTPException(422, "every hole excluded: nothing left to drill")
    rnd.excluded = sorted(set(body.holes))
    if rnd.status == S.APPROVED:
        void_approval(rnd)
    audit(db, caller.name, "exclude", rnd.id, ", ".join(rnd.excluded) or "(none)")
    return round_answer(db, ctx, rnd)


def void_approval(rnd: RoundRow) -> None:
    """Back to checked: the approval, who gave it and the drilling order it fixed are gone."""
    rnd.status = S.CHECKED
    rnd.approved_by, rnd.approved_at, rnd.drill_order = None, None, None


def refuse_unanswered(
    database: Database, user: str, verb: str, round_id: int | None, rig_id: str, reply: Any
) -> None:
    """A command the rig did not answer (:func:`server.link.unanswered`) may have reached it
    and been obeyed: audited as sent (nothing else is written), then a 504 that says so. A
    command the rig refused is not audited: it did nothing."""
    if not unanswered(reply):
        return
    audit_apart(database, user, verb, round_id, f"sent to rig {rig_id}", reply.reason)
    raise HTTPException(
        504,
        f"rig {rig_id} did not answer the {verb} ({reply.reason}): it may have acted; "
        "the round's status follows what the rig says next",
    )


def _refuse_unless_ready(d: RoundDetail, what: str, accepted: frozenset[str] = frozenset()) -> None:
    """409 naming every checklist item not ok, but those in ``accepted``."""
    bad = [i for i in d.checklist if not i.ok and i.key not in accepted]
    if bad:
        raise HTTPException(409, f"cannot {what}: " + "; ".join(i.text for i in bad))


class ApproveIn(ApiIn):
    accept_unheld: list[str] | None = Field(default=None, max_length=MAX_HOLES)
    """The holes the registration cannot hold within their tolerance that the operator accepts,
    by id: exactly those the checklist's ``holdable`` item names (its ``holes``). They are
    drilled as planned, and may lie out of it. Without them such a round is not approved."""
    accept_cut_left_out: list[str] | None = Field(default=None, max_length=MAX_HOLES)
    """The holes of the cut left out that the operator accepts, by id (a hole already drilled
    by hand, say): exactly those the checklist's ``cut`` item names. Without them such a round
    is not approved."""


ACCEPTED_BY = {HOLDABLE: "accept_unheld", CUT: "accept_cut_left_out"}
"""The checklist items an approval accepts by naming their holes, and its field for each."""


def _accepting(d: RoundDetail, body: ApproveIn | None) -> frozenset[str]:
    """The items of :data:`ACCEPTED_BY` the approval accepts: those whose holes it names, all
    and no other. Refused (409) when it names others than the item now does (the operator read
    the round before somebody left more holes out, or let one in; or holes when the item
    names none), and when it names none for an item that an earlier approval accepted, or
    that was approved before the console checked it: each approval accepts only what it names."""
    accepting = set()
    items = {i.key: i for i in d.checklist}
    for key, field in ACCEPTED_BY.items():
        item = items.get(key)
        holes = item.holes if item is not None else []
        named = getattr(body, field) if body is not None else None
        if named is None:
            if item is not None and item.ok:
                raise HTTPException(
                    409,
                    f"cannot approve: {item.text}; an approval accepts them again, naming "
                    f"them ({field})",
                )
            continue  # not ok: refused below, by its own text
        if sorted(set(named)) != sorted(holes):
            now = ", ".join(holes) or "no hole"
            raise HTTPException(
                409,
                f"cannot approve: {field} names {', '.join(named) or 'no hole'}, but the "
                f"checklist's {key!r} item now names {now} (the round changed since it was "
                "read): read it again, and accept what it names",
            )
        if holes:
            accepting.add(key)
    return frozenset(accepting)


@router.post("/{round_id}/approve", response_model=RoundDetail)
def approve_round(
    round_id: PathId, caller: Operator, db: DbDep, ctx: CtxDep, body: ApproveIn | None = None
) -> Response:
    """The operator approves the round as checked (every checklist item ok; the holes that
    cannot be held only if ``accept_unheld`` names them, the cut's holes left out only if
    ``accept_cut_left_out`` does): it fixes the drilling order (the check's, unless
    something it was solved with changed) and the round's predicted time, both by the rig's own
    model. Audited, with the holes accepted."""
    rnd = round_row(db, round_id, change=True)
    refuse_if_started(rnd, "approve")
    d = detail(db, ctx, rnd)
    _refuse_unless_ready(d, "approve", _accepting(d, body))
    unheld, cut_out = unheld_ids(d.holes), cut_left_out(d.holes)
    # the order and its prediction take up to a second or two: other writers go on meanwhile,
    # and no other request changes this round (the hold)
    away_from_database(db)
    rig = _rig_model(ctx, rnd.rig_id, "the approval")
    kept = [h for h in d.holes if not h.excluded]
    shown = rnd.check_order
    if not (
        shown
        and sorted(shown["ids"]) == sorted(h.id for h in kept)
        and shown.get("model_digest") == _model_digest(rig)
        and shown.get("settings") == _order_settings(ctx)
    ):  # the holes left out, the rig's model or the settings changed since the check
        kept_holes = [(h.id, h.type, h.collar_rig_m, h.toe_rig_m) for h in kept]
        shown = _order_record(ctx, _drilling_order(ctx, rig, kept_holes), rig)
    shown = {**shown, "model": rig.said}  # (how it was had this time: the words may differ)
    predicted = _predicted_round_s(db, ctx, rig, rnd, d, shown["ids"])
    rnd = _round_after_rig(db, round_id)
    refuse_if_started(rnd, "approve")  # (the hold kept other requests off it: the rig's start)
    rnd.drill_order = {
        **shown,
        "predicted_s": predicted,
        "accepted_unheld": unheld,
        "accepted_cut_left_out": cut_out,
    }
    rnd.status = S.APPROVED
    rnd.approved_by, rnd.approved_at = caller.name, utcnow()
    accepted = f"; accepted {len(unheld)} hole(s) that cannot be held: {', '.join(unheld)}"
    cut = f"; accepted {len(cut_out)} hole(s) of the cut left out: {', '.join(cut_out)}"
    audit(
        db,
        caller.name,
        "approve",
        rnd.id,
        shown["text"] + (accepted if unheld else "") + (cut if cut_out else ""),
    )
    return round_answer(db, ctx, rnd)


@dataclass(frozen=True)
class Described:
    """A rig's model as the console orders and predicts its rounds with: ``model``, what it is
    (``said``, for the round page), and whether its controller runs the paper's Algorithm 1
    (``--paper-faithful``: no feed reserve, no overlapped phases)."""

    model: RigModel
    said: str
    paper_faithful: bool = False


def _rig_model(ctx: AppContext, rig_id: str, what: str) -> Described:
    """The rig's model as its controller describes itself (a calibrated rig file's corrections
    included), for ``what`` (the check's order, the approval's order and prediction), and what
    it is; the console's own (the
    packaged drawing) when the rig cannot say, and why it could not, logged and in the text the
    round page shows. (The rig checks every move itself at the start, whichever model ordered
    them.)"""
    if ctx.hub is None:
        why = "no rig link"
    else:
        reply = ctx.hub.command(rig_id, "describe", timeout_s=DESCRIBE_TIMEOUT_S)
        if not reply.ok:
            why = (
                reply.reason
                if unanswered(reply)
                else f"rig {rig_id} did not describe itself: {reply.reason[:200] or 'no reason'}"
            )
        else:
            try:
                said = wire.DescribeReply.model_validate(reply.data)
                rig = RigModel.model_validate(said.rig)
            except ValueError as exc:
                why = f"rig {rig_id}'s description is not a rig's ({type(exc).__name__})"
                log.warning("rig %s: its description is not a rig's (%s)", rig_id, exc)
            else:
                calibrated = " (calibrated)" if rig.calibration is not None else ""
                paper = ", the paper's Algorithm 1" if said.paper_faithful else ""
                return Described(
                    rig, f"the rig's own model{calibrated}{paper}", said.paper_faithful
                )
    log.warning("%s with the console's model: %s", what, why)
    return Described(ctx.rig, f"the console's model (the rig file's drawing: {why})")


DESCRIBE_TIMEOUT_S = 2.0
"""How long the approval waits for the rig to describe itself before it uses the console's
model."""


def _predicted_round_s(
    db: Session, ctx: AppContext, rig: Described, rnd: RoundRow, d: RoundDetail, ids: list[str]
) -> float:
    """The round's time as the controller will predict it at the start
    (:mod:`controller.predict`), here by the server, with ``rig`` (:func:`_rig_model`): the
    holes in this order, with the face scan's values the start will send, from where the boom
    stands now (its last state; the rig's zeros, as the controller's own, without one), every
    move as it will be planned round the face (about a millisecond a hole, in this request's
    thread)."""
    by_id = {h.id: h for h in d.holes}
    holes: list[dict[str, Any]] = [
        {"id": i, "collar": by_id[i].collar_rig_m, "toe": by_id[i].toe_rig_m} for i in ids
    ]
    _with_face_scan(db, ctx, rnd, holes)
    targets = [
        HoleTarget(h["id"], h["collar"], h["toe"], h.get("rock_along_m"), h.get("slope_deg"))
        for h in holes
    ]
    st = ctx.hub.state(rnd.rig_id, max_age_s=60.0) if ctx.hub is not None else None
    m = rig.model
    q = np.zeros(len(m.joints)) if st is None else np.array(st.joints)
    each = predict_holes(m, targets, q, rig.paper_faithful, face=face_of(targets))  # as planned
    return round(predicted_s(m, each, m.control.expected_penetration_m_s), 1)


def _drilling_order(
    ctx: AppContext, rig: Described, kept: list[tuple[str, str, Vec3, Vec3]]
) -> PlannedSequence:
    """The order of the holes to drill (id, type, collar, toe; rig frame), with ``rig``'s
    model: least boom move time under the precedences, or the plan's (the server's
    ``sequence`` setting; ``controller/sequencing.py``)."""
    return sequence_holes(
        rig.model,
        [i for i, _, _, _ in kept],
        np.array([c for _, _, c, _ in kept]),
        np.array([t for _, _, _, t in kept]),
        [k for _, k, _, _ in kept],
        ctx.settings.sequence,
        ctx.settings.ranks(),
        paper_faithful=rig.paper_faithful,
    )


@router.post("/{round_id}/start", response_model=RoundDetail)
def start_round(round_id: PathId, caller: Operator, db: DbDep, ctx: CtxDep) -> Response:
    """The approved round sent to its rig: its holes in the approved order (rig frame, each
    with its tolerance, registration σ and the face scan's values), signed for the rig
    (:mod:`controller.approval`); the rig checks them itself. Audited."""
    rnd = round_row(db, round_id, change=True)
    if rnd.status != S.APPROVED:
        raise HTTPException(409, f"round {rnd.id} is {rnd.status}: approve it first")
    d = detail(db, ctx, rnd)
    _refuse_unless_ready(d, "start")
    kept = [h for h in d.holes if not h.excluded]
    approved = rnd.drill_order or {}
    if sorted(approved.get("ids", [])) != sorted(h.id for h in kept):
        raise HTTPException(
            409,
            f"round {rnd.id} was approved without the drilling order it would be drilled in "
            "(before the approval kept it): approve it again",
        )
    ids, note = list(approved["ids"]), str(approved["text"])  # the order approved
    by_id = {h.id: h for h in kept}
    holes = [
        {
            "id": i,
            "collar": list(by_id[i].collar_rig_m),
            "toe": list(by_id[i].toe_rig_m),
            "tolerance_m": by_id[i].tolerance_m,
            "registration_sigma_m": by_id[i].registration_sigma_m,
        }
        for i in ids
    ]
    crid, rig_id, by = rnd.rig_round, rnd.rig_id, rnd.approved_by or caller.name
    stops = ctx.stops_not_followed.get(round_id, 0)
    away_from_database(db)  # while the scan is read and the rig answers, other writers go on
    scanned = _with_face_scan(db, ctx, rnd, holes)
    ctx.hub.wait_supervised(rig_id)
    approval = ctx.approval("start", rig_id, crid, by, holes_digest(holes))
    reply = ctx.hub.command(
        rig_id, "start", {"round_id": crid, "holes": holes, "approval": approval}
    )
    refuse_unanswered(ctx.db, caller.name, "start", round_id, rig_id, reply)
    if not reply.ok:
        raise HTTPException(409, f"rig {rig_id} refused the start: {reply.reason}")
    ctx.answered_at[round_id] = time.monotonic()  # the rig's states before it: stale
    note = f"{len(holes)} holes{scanned}; {note}"
    now = round_to_record(db, round_id)
    if now is None:  # the rig drills it: said, not refused
        audit_apart(ctx.db, caller.name, "start", round_id, note)
        return round_answer(db, ctx, round_row(db, round_id))
    # else the rig's own events moved it on already, or it stopped while we waited and the
    # event worker could not record it then: that is its next state's to write
    if now.status == S.APPROVED and ctx.stops_not_followed.get(round_id, 0) == stops:
        now.status = S.RUNNING
    audit(db, caller.name, "start", now.id, note)
    return round_answer(db, ctx, now)


def _with_face_scan(
    db: Session, ctx: AppContext, rnd: RoundRow, holes: list[dict[str, Any]]
) -> str:
    """Each hole given the scanned rock on its axis and its slope (``controller/facescan.py``):
    from the scan uploaded for the round, if one was, else when the rig's face was scanned by
    ``jumbo up``'s simulated scanner; the signature covers them, and the controller bounds them.
    Returns the audit's note."""
    row = latest_face_scan(db, rnd.id)
    if row is not None:
        for h in holes:
            h.update(row.holes.get(h["id"], {"rock_along_m": None, "slope_deg": None}))
        on = sum(h["rock_along_m"] is not None for h in holes)
        return f", face scanned ({on} on the scan {row.filename[:60]}, upload {row.id})"
    path = ctx.settings.sim_face_scan.get(rnd.rig_id)
    if path is None or not path.exists():
        return ""
    try:
        points = load_scan(path)
    except JumboError as exc:
        raise HTTPException(409, f"the face scan cannot be used: {exc}") from None
    scanned = scan_fields(points, [(h["id"], h["collar"], h["toe"]) for h in holes])
    for h in holes:
        h.update(scanned[h["id"]])
    return f", face scanned ({sum(h['rock_along_m'] is not None for h in holes)} on the scan)"


REST_WAIT_S = 0.3
"""A resume the rig refused because its boom still comes to rest from the stop is sent again
this much later (the rig judges the rest on its last 0.1 s of readings)."""


def _command(
    verb: Literal["pause", "resume", "abort"],
    round_id: int,
    caller: Operator,
    db: DbDep,
    ctx: AppContext,
) -> Response:
    # a resume moves the machine: decided under the round's lock; a pause or an abort stops
    # it: sent at once, waiting for no other change of the round; each recorded under the lock
    rnd = round_row(db, round_id, change=verb == "resume")
    if rnd.status not in (S.RUNNING, S.PAUSED, S.FAULT, S.ESTOP):
        raise HTTPException(409, f"round {rnd.id} is {rnd.status}: nothing to {verb}")
    if ctx.hub is None:
        raise HTTPException(409, "no rig link")
    crid, rig_id, seen = rnd.rig_round, rnd.rig_id, rnd.status_changes
    stops = ctx.stops_not_followed.get(round_id, 0)
    payload: dict[str, Any] = {"round_id": crid}
    if verb == "resume":  # it moves the machine: signed, once the rig hears this server
        away_from_database(db)  # while the rig answers, other writers go on
        ctx.hub.wait_supervised(rig_id)
        payload["approval"] = ctx.approval("resume", rig_id, crid, caller.name)
    reply = ctx.hub.command(rig_id, verb, payload)
    if verb == "resume" and not reply.ok and reply.code == wire.COASTING:
        # paused a moment ago, the boom still coasting: once more when it has stopped (the
        # rig holds a resume back until then: its hold would trip on the coast)
        time.sleep(REST_WAIT_S)
        payload["approval"] = ctx.approval("resume", rig_id, crid, caller.name)
        reply = ctx.hub.command(rig_id, verb, payload)
    refuse_unanswered(ctx.db, caller.name, verb, round_id, rig_id, reply)
    if not reply.ok:
        raise HTTPException(409, f"rig {rig_id} refused {verb}: {reply.reason}")
    ctx.answered_at[round_id] = time.monotonic()  # the rig's states before it: stale
    now = round_to_record(db, round_id)  # as it is now, to record what the rig did
    if now is None:  # the rig did it: said, not refused
        audit_apart(ctx.db, caller.name, verb, round_id, "")
        return round_answer(db, ctx, round_row(db, round_id))
    if now.status in TERMINAL:
        pass  # the rig finished or ended it meanwhile: that stays
    elif verb == "resume":
        # no status recorded meanwhile (an e-stop's stays, also one after the rig's running:
        # the same status again), nor a stop the event worker could not record while we waited
        if now.status_changes == seen and ctx.stops_not_followed.get(round_id, 0) == stops:
            now.status = S.RUNNING
    elif not (verb == "pause" and now.status in STOPPED):  # a pause lifts no stop
        now.status = {"pause": S.PAUSED, "abort": S.ABORTED}[verb]
    audit(db, caller.name, verb, now.id)
    return round_answer(db, ctx, now)


@router.post("/{round_id}/pause", response_model=RoundDetail)
def pause_round(round_id: PathId, caller: Operator, db: DbDep, ctx: CtxDep) -> Response:
    return _command("pause", round_id, caller, db, ctx)


@router.post("/{round_id}/resume", response_model=RoundDetail)
def resume_round(round_id: PathId, caller: Operator, db: DbDep, ctx: CtxDep) -> Response:
    return _command("resume", round_id, caller, db, ctx)


@router.post("/{round_id}/abort", response_model=RoundDetail)
def abort_round(round_id: PathId, caller: Operator, db: DbDep, ctx: CtxDep) -> Response:
    return _command("abort", round_id, caller, db, ctx)


def _estop_caller_and_rig(ctx: AppContext, request: Request, round_id: int) -> tuple[Caller, str]:
    """The operator (checked by reading only) and the round's rig."""
    with ctx.db.session() as db:
        caller = allowed(request, db, "operator", touch=False)
        return caller, round_row(db, round_id).rig_id


def _estop_answer(ctx: AppContext, round_id: int) -> Response:
    """The round as it is after an e-stop, by reading only (its record is written after)."""
    with ctx.db.session() as db:
        d, shown = detail_shown(db, ctx, round_row(db, round_id), keep=True)
    if d.status in (S.RUNNING, S.PAUSED, S.FAULT):
        d.status = S.ESTOP
    return json_with(d, "holes", shown.json_text)


def stopped_round(db: Session, rig_id: str, on_rig: str | None, pressed_on: int) -> int | None:
    """The round an e-stop of ``rig_id`` stopped: the one the rig was on (``on_rig``, its
    controller's round id), if this server started it; else the round whose page it was
    pressed on. So an e-stop pressed on a finished round's page while another round drills is
    recorded under the round it stopped, and stops that round's status too."""
    running = rig_round_here(db, rig_id, on_rig)
    return running if running is not None else pressed_on


def unconfirmed(
    ctx: AppContext, user: str, round_of: Callable[[Session], int | None], at: Any, why: str
) -> None:
    """An e-stop pressed and not confirmed by the rig: on the record all the same, under the
    round ``round_of`` finds (after the answer, on the rig-event worker, as a confirmed one's
    record), the round's status untouched."""
    note = f"not confirmed: {why}"

    def record(db: Session) -> None:
        audit(db, user, "estop", round_of(db), note, at=at)

    ctx.hub.defer(lambda: ctx.db.run(record, ESTOP_RECORD_ATTEMPTS))


@router.post("/{round_id}/estop", response_model=RoundDetail)
async def estop_round(round_id: PathId, request: Request, ctx: CtxDep) -> Response:
    """Emergency stop of the round's rig, in any state of the round. The rig is commanded
    first, on the ``estop`` lane (:mod:`server.lanes`); the answer is read, not written; the
    round's status and the audit are written after it, on the rig-event worker (with the
    retries of a locked database), so no write lock ever delays the answer."""
    caller, rig_id = await in_lane("estop", _estop_caller_and_rig, ctx, request, round_id)
    hub = ctx.hub
    if hub is None:
        raise HTTPException(409, "this server has no link to the rigs (started without one)")
    reason = f"console e-stop by {caller.name}"
    reply = await in_lane("estop", hub.command, rig_id, "estop", {"reason": reason})
    at = utcnow()
    st = hub.state(rig_id)  # the rig's round, which its latched stop keeps
    on_rig = st.round_id if st is not None else None

    def stopped(db: Session) -> int | None:
        return stopped_round(db, rig_id, on_rig, round_id)

    if not reply.ok:
        unconfirmed(ctx, caller.name, stopped, at, f"rig {rig_id}: {reply.reason}")
        raise HTTPException(409, f"rig {rig_id} did not confirm the e-stop: {reply.reason}")

    def record(db: Session) -> None:
        rid = stopped(db)
        note = "" if rid == round_id else f"pressed on round {round_id}'s page"
        record_estop(db, caller.name, rid, at, note)

    hub.defer(lambda: ctx.db.run(record, ESTOP_RECORD_ATTEMPTS))
    return await in_lane("estop", _estop_answer, ctx, round_id)


@router.get("/{round_id}/events", response_model=list[EventOut])
def round_events(
    round_id: PathId,
    caller: Viewer,
    db: DbDep,
    after: Annotated[int, Query(ge=0, le=2**63 - 1), QueryCount] = 0,
    limit: Annotated[int, Query(ge=1, le=5000)] = 1000,
) -> list[EventOut]:
    round_row(db, round_id)
    rows = db.scalars(
        select(EventRow)
        .where(EventRow.round_id == round_id, EventRow.id > after)
        .order_by(EventRow.id)
        .limit(min(max(limit, 1), 5000))
    ).all()
    return [EventOut.model_validate(r, from_attributes=True) for r in rows]
