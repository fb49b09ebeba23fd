"""A round's files: the face scan and the scanner's as-drilled survey uploaded for it (parsed in
a worker process, the round read again under its lock after), and its hole accuracy report
downloaded (JSON, CSV, HTML, IREDES)."""

from __future__ import annotations

import hashlib
from typing import Annotated, Any, Literal

from fastapi import APIRouter, HTTPException, Query, UploadFile
from fastapi.responses import Response

from controller.errors import InputError, JumboError, Problem
from controller.facescan import MAX_SCAN_BYTES, MIN_POINTS, scan_refusal
from controller.plans.model import MAX_FILE_BYTES
from controller.report_render import render_report
from server import offload
from server.api.plans import problems_response
from server.api.rounds import RoundDetail, refuse_if_started, round_answer, round_row, void_approval
from server.db import AsDrilledRow, FaceScanRow, PlanRow, SurveyRow
from server.deps import CtxDep, DbDep, Operator, PathId, Viewer
from server.download import attachment, upload_name
from server.rounds import RoundStatus as S
from server.rounds import (
    audit,
    drilled_order,
    plan_in_rig,
    registration_of,
    report_for,
    survey_problems,
    surveyed,
)
from server.strictjson import StrictJsonRoute

router = APIRouter(route_class=StrictJsonRoute, prefix="/api/rounds", tags=["rounds"])


@router.post("/{round_id}/face-scan", response_model=RoundDetail, responses={422: {}})
def upload_face_scan(
    round_id: PathId,
    file: UploadFile,
    caller: Operator,
    db: DbDep,
    ctx: CtxDep,
    frame: Annotated[Literal["rig", "scanner"], Query()] = "rig",
) -> Any:
    """The survey scanner's scan of the face for this round (binary or ASCII PLY), in the rig
    frame or in the scanner's own (``frame=scanner``: brought into the rig's by the round's
    survey, whose rig targets the same scanner measured). Read in a worker process; what it says
    on each hole's axis is kept with the file, and the start sends it with the holes. Voids an
    approval. Refused, naming the file, when it is no point cloud or covers none of the holes."""
    rnd = round_row(db, round_id)
    refuse_if_started(rnd, "give a face scan to")
    raw = file.file.read(MAX_SCAN_BYTES + 1)
    name = upload_name(file.filename, "face-scan.ply")
    if len(raw) > MAX_SCAN_BYTES:
        raise HTTPException(413, f"{name}: larger than {MAX_SCAN_BYTES // (1024 * 1024)} MiB")
    plan_row = db.get(PlanRow, rnd.plan_id)
    survey = db.get(SurveyRow, rnd.survey_id) if rnd.survey_id else None
    assert plan_row is not None
    T_rig_scan = None
    if frame == "scanner":
        if survey is None:
            raise HTTPException(
                409,
                f"{name}: a scan in the scanner's frame needs the round's survey (its rig "
                "targets place the scanner); this round has none: upload it with frame=rig",
            )
        T_rig_scan = registration_of(ctx.rig, survey).rig_fit.T.tolist()
    plan = plan_in_rig(ctx.rig, plan_row, survey)
    axes = [(h.id, list(h.collar), list(h.toe)) for h in plan.holes]
    try:
        n, fields = offload.run(offload.face_scan_upload, raw, name, T_rig_scan, axes, source=name)
    except InputError as exc:
        return problems_response(exc)
    refused = [
        Problem(hid, "rock_along_m", why)
        for hid, f in fields.items()
        if (
            why := scan_refusal(
                f["rock_along_m"],
                f["slope_deg"],
                ctx.rig.feeder.approach_clearance_m,
                ctx.rig.control.approach_slow_zone_m,
            )
        )
    ]
    if refused:  # the rig would refuse the start for these: say so now, naming the holes
        return problems_response(InputError(name, refused))
    on = sum(f["rock_along_m"] is not None for f in fields.values())
    if on == 0:
        why = (
            f"none of the round's {len(axes)} holes has {MIN_POINTS} scanned points within 5 cm "
            f"of its axis near its collar: is it this face, and in the {frame} frame?"
        )
        return problems_response(InputError(name, [Problem(None, "(file)", why)]))
    # the parse took a while: the round as it is now, under its lock (approved or started
    # meanwhile: refused, or its approval voided below, never a stale copy written back)
    rnd = round_row(db, round_id, change=True)
    refuse_if_started(rnd, "give a face scan to")
    db.add(
        FaceScanRow(
            round_id=rnd.id,
            filename=name,
            frame=frame,
            n_points=n,
            holes=fields,
            source=raw,
            sha256=hashlib.sha256(raw).hexdigest(),
            created_by=caller.name,
        )
    )
    if rnd.status == S.APPROVED:  # the approach changes with the scan: approve it again
        void_approval(rnd)
    audit(db, caller.name, "face-scan", rnd.id, f"{name}: {n} points, {on} of {len(axes)} holes")
    db.flush()
    return round_answer(db, ctx, rnd)


@router.post("/{round_id}/as-drilled", response_model=RoundDetail, responses={422: {}})
def upload_as_drilled(
    round_id: PathId, file: UploadFile, caller: Operator, db: DbDep, ctx: CtxDep
) -> Any:
    """The scanner's as-drilled survey of the round (JSON, CSV or IREDES DRPQual, rig frame);
    the report uses it instead of the controller's own estimate. Kept as it came (table
    ``as_drilled_uploads``): a later upload becomes the round's, the earlier stays. Refused
    (409) for a round that has drilled no hole, and (422, naming each) with a collar over 1 m
    from its plan's or a toe behind its collar (:func:`~server.rounds.survey_problems`); the
    report takes of it the holes the round drilled. (On a worker thread.)"""
    rnd = round_row(db, round_id)
    raw = file.file.read(MAX_FILE_BYTES + 1)
    name = upload_name(file.filename, "as-drilled")
    if len(raw) > MAX_FILE_BYTES:
        raise HTTPException(413, f"{name}: larger than {MAX_FILE_BYTES // (1024 * 1024)} MiB")
    try:
        doc = offload.run(offload.as_drilled_upload, raw, name, source=name)  # in a worker process
        report = surveyed(db, ctx.rig, rnd, doc)  # comparable with the round's plan, or 422
    except InputError as exc:
        return problems_response(exc)
    except JumboError as exc:
        raise HTTPException(422, f"{name}: {exc}") from None
    rnd = round_row(db, round_id, change=True)  # as it is now: the parse took a while
    if not drilled_order(db, rnd.id):
        raise HTTPException(
            409,
            f"{name}: round {rnd.id} ({rnd.status}) has drilled no hole yet: an as-drilled "
            "survey measures the holes a round drilled; is it this round's?",
        )
    wrong = survey_problems(report)
    if wrong:
        return problems_response(InputError(name, wrong))
    kept = doc.model_dump(mode="json", exclude_none=True)
    digest = hashlib.sha256(raw).hexdigest()
    db.add(
        AsDrilledRow(
            round_id=rnd.id, filename=name, doc=kept, source=raw, sha256=digest,
            created_by=caller.name,
        )
    )  # fmt: skip
    rnd.as_drilled = kept  # the round's from now on; an earlier upload stays in its table
    rnd.as_drilled_source = f"survey upload {name[:40]} by {caller.name}"
    audit(db, caller.name, "as-drilled", rnd.id, f"{name[:200]} (sha256 {digest[:12]})")
    db.flush()
    return round_answer(db, ctx, rnd)


_MEDIA = {
    "json": "application/json",
    "csv": "text/csv",
    "html": "text/html",
    "iredes": "application/xml",
}


@router.get("/{round_id}/report")
def round_report(
    round_id: PathId,
    caller: Viewer,
    db: DbDep,
    ctx: CtxDep,
    format: Literal["json", "csv", "html", "iredes"] = "json",
    download: bool = False,
) -> Response:
    """The hole accuracy report: per hole dx, dy, dz, e (paper eq. 19), summary, plots (HTML)."""
    rnd = round_row(db, round_id)
    got = report_for(db, ctx.rig, rnd)
    if got is None:
        raise HTTPException(409, f"round {round_id} has no drilled hole yet")
    report, source = got
    body = render_report(report, format)
    headers = {"X-Jumbo-As-Drilled-Source": source.encode("ascii", "replace").decode()}
    if download:
        ext = {"iredes": "xml"}.get(format, format)
        headers["Content-Disposition"] = attachment(f"round-{round_id}-report.{ext}")
    return Response(body, media_type=_MEDIA[format], headers=headers)
