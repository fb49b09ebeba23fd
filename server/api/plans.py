"""Plans: upload (JSON, CSV or IREDES), list, read. A plan is immutable: there is no update and
no delete, so a round always drills the plan it was approved with."""

from __future__ import annotations

import hashlib
from datetime import datetime
from typing import Any

from fastapi import APIRouter, HTTPException, UploadFile
from fastapi.responses import Response
from pydantic import BaseModel
from sqlalchemy import select

from controller.errors import InputError
from controller.plans.model import MAX_FILE_BYTES
from server import offload
from server.db import PlanRow
from server.deps import CtxDep, DbDep, Operator, PathId, Viewer
from server.download import attachment, upload_name
from server.responses import SafeJSONResponse, json_in_steps
from server.strictjson import StrictJsonRoute

router = APIRouter(route_class=StrictJsonRoute, prefix="/api/plans", tags=["plans"])


class PlanOut(BaseModel):
    id: int
    name: str
    filename: str
    format: str
    frame: str
    n_holes: int
    sha256: str
    created_by: str
    created_at: datetime


class PlanDetail(PlanOut):
    plan: dict[str, Any]


def problems_response(exc: InputError) -> SafeJSONResponse:
    """422 with every problem: where (hole), which field, what is wrong."""
    return SafeJSONResponse(
        status_code=422,
        content={
            "detail": str(exc).splitlines()[0],
            "source": exc.source,
            "problems": [
                {"hole": p.hole, "field": p.field, "message": p.message} for p in exc.problems
            ],
        },
    )


def _out(row: PlanRow) -> PlanOut:
    return PlanOut.model_validate(row, from_attributes=True)


@router.post("", response_model=PlanOut, status_code=201, responses={422: {}})
def upload_plan(file: UploadFile, caller: Operator, db: DbDep) -> Any:
    """A plain ``def``: FastAPI runs it on a worker thread, so the database never holds the event
    loop, and the parsing runs in a worker process (:mod:`server.offload`), so it holds no GIL
    the e-stop needs."""
    raw = file.file.read(MAX_FILE_BYTES + 1)
    name = upload_name(file.filename, "upload")
    if len(raw) > MAX_FILE_BYTES:
        raise HTTPException(413, f"{name}: larger than {MAX_FILE_BYTES // (1024 * 1024)} MiB")
    try:
        fmt, plan, doc = offload.run(offload.plan_upload, raw, name, source=name)
    except InputError as exc:
        return problems_response(exc)
    row = PlanRow(
        name=plan.name or name,
        filename=name,
        format=fmt,
        frame=plan.frame,
        n_holes=len(plan.holes),
        source=raw,
        doc=doc,
        sha256=hashlib.sha256(raw).hexdigest(),
        created_by=caller.name,
    )
    db.add(row)
    db.flush()
    return _out(row)


@router.get("", response_model=list[PlanOut])
def list_plans(caller: Viewer, db: DbDep) -> list[PlanOut]:
    return [_out(r) for r in db.scalars(select(PlanRow).order_by(PlanRow.id.desc())).all()]


@router.get("/{plan_id}", response_model=PlanDetail)
def get_plan(plan_id: PathId, caller: Viewer, db: DbDep, ctx: CtxDep) -> Response:
    """The plan, its JSON made here a hole at a time (:func:`~server.responses.json_in_steps`)
    once, and kept (a plan row never changes: ``AppContext.kept_plans``)."""
    row = db.get(PlanRow, plan_id)
    if row is None:
        raise HTTPException(404, f"no plan {plan_id}")
    key = (row.id, row.sha256)
    body = ctx.kept_plans.get(key)
    if body is None:
        answer = json_in_steps(PlanDetail(**_out(row).model_dump(), plan=row.doc), "plan", "holes")
        body = ctx.kept_plans.put(key, bytes(answer.body))
    return Response(body, media_type="application/json")


@router.get("/{plan_id}/source")
def get_plan_source(plan_id: PathId, caller: Viewer, db: DbDep) -> Response:
    row = db.get(PlanRow, plan_id)
    if row is None:
        raise HTTPException(404, f"no plan {plan_id}")
    media = {"json": "application/json", "csv": "text/csv", "iredes": "application/xml"}
    return Response(
        row.source,
        media_type=media.get(row.format, "application/octet-stream"),
        headers={"Content-Disposition": attachment(row.filename, f"plan-{row.id}")},
    )
