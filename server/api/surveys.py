"""Target surveys: submit (the console's form or an uploaded file, as the survey JSON), list,
read with its registration, and the per-hole registration uncertainty for a plan."""

from __future__ import annotations

import hashlib
from datetime import datetime
from typing import Any

from fastapi import APIRouter, HTTPException
from pydantic import BaseModel
from sqlalchemy import select

from controller.errors import InputError
from controller.survey import MAX_SURVEY_BYTES, Survey, register
from server import offload
from server.api.plans import problems_response
from server.db import PlanRow, SurveyRow
from server.deps import CtxDep, DbDep, Operator, PathId, QueryId, RawBody, Viewer
from server.rounds import plan_of
from server.strictjson import StrictJsonRoute

router = APIRouter(route_class=StrictJsonRoute, prefix="/api/surveys", tags=["surveys"])


class SurveyOut(BaseModel):
    id: int
    name: str
    sha256: str
    created_by: str
    created_at: datetime
    registration: dict[str, Any]


class SurveyDetail(SurveyOut):
    survey: dict[str, Any]


class HoleSigma(BaseModel):
    id: str
    sigma_m: float


def _out(row: SurveyRow) -> SurveyOut:
    return SurveyOut.model_validate(row, from_attributes=True)


@router.post(
    "",
    response_model=SurveyOut,
    status_code=201,
    openapi_extra={
        "requestBody": {
            "required": True,
            "content": {"application/json": {"schema": {"type": "object"}}},
        }
    },
)
def submit_survey(raw: RawBody, caller: Operator, db: DbDep, ctx: CtxDep) -> Any:
    """The body is a survey document (``plans/face-demo-survey.json`` is one). Refused with
    every reason when the survey cannot give a trustworthy registration. (On a worker thread:
    only reading the body is async.)"""
    if len(raw) > MAX_SURVEY_BYTES:
        raise HTTPException(413, f"a survey is at most {MAX_SURVEY_BYTES // 1024} KiB")
    try:
        survey, registration = offload.run(
            offload.survey_upload, raw, ctx.rig, source="survey"
        )  # in a worker
    except InputError as exc:
        return problems_response(exc)
    row = SurveyRow(
        name=survey.name or "survey",
        doc=survey.model_dump(mode="json", exclude_none=True),
        registration=registration,
        sha256=hashlib.sha256(raw).hexdigest(),
        created_by=caller.name,
    )
    db.add(row)
    db.flush()
    return _out(row)


@router.get("", response_model=list[SurveyOut])
def list_surveys(caller: Viewer, db: DbDep) -> list[SurveyOut]:
    return [_out(r) for r in db.scalars(select(SurveyRow).order_by(SurveyRow.id.desc())).all()]


def _get(db: DbDep, survey_id: int) -> SurveyRow:
    row = db.get(SurveyRow, survey_id)
    if row is None:
        raise HTTPException(404, f"no survey {survey_id}")
    return row


@router.get("/{survey_id}", response_model=SurveyDetail)
def get_survey(survey_id: PathId, caller: Viewer, db: DbDep) -> SurveyDetail:
    row = _get(db, survey_id)
    return SurveyDetail(**_out(row).model_dump(), survey=row.doc)


@router.get("/{survey_id}/uncertainty", response_model=list[HoleSigma])
def hole_uncertainty(
    survey_id: PathId, plan_id: QueryId, caller: Viewer, db: DbDep, ctx: CtxDep
) -> list[HoleSigma]:
    """1σ collar position error that this registration alone causes at each hole of a site-frame
    plan (rotation error grows with the distance from the rig's targets)."""
    row = _get(db, survey_id)
    plan_row = db.get(PlanRow, plan_id)
    if plan_row is None:
        raise HTTPException(404, f"no plan {plan_id}")
    plan = plan_of(plan_row)
    if plan.frame != "plan":
        raise HTTPException(
            409, f"plan {plan_id} is in the rig frame: registration does not move its holes"
        )
    reg = register(Survey.model_validate(row.doc), ctx.rig, row.name)
    sig = reg.point_sigma_m(plan.collars_m())
    return [HoleSigma(id=h.id, sigma_m=float(s)) for h, s in zip(plan.holes, sig, strict=True)]
