"""Every upload fuzzed through the real server (a real SQLite file): plans, surveys and
as-drilled surveys whose names and ids are any text (lone surrogates too, as JSON escapes) and
whose numbers are any double (1e-300 and 5e-324 too). Whatever they hold: never a 5xx, always
a JSON answer, and a refusal changes nothing. A review found three 500s in this space: a lone
surrogate echoed in the refusal (Starlette could not encode it), and a survey's σ of 1e-160
(the fit's weights overflowed)."""

from __future__ import annotations

import copy
import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from server.db import AsDrilledRow, AuditRow, EventRow, PlanRow, RoundRow, SurveyRow
from tests.server_fixtures import Served, drilled, serve, stored

ROOT = Path(__file__).resolve().parents[2]
TABLES = (PlanRow, SurveyRow, RoundRow, EventRow, AuditRow, AsDrilledRow)
PLAN = json.loads((ROOT / "plans" / "traelen.json").read_text(encoding="utf-8"))
SURVEY = json.loads((ROOT / "plans" / "traelen-survey.json").read_text(encoding="utf-8"))
AS_DRILLED = json.loads((ROOT / "plans" / "traelen-as-drilled.json").read_text(encoding="utf-8"))

ANY_TEXT = st.one_of(
    st.text(st.characters(codec=None, exclude_categories=()), max_size=12),
    st.text(st.characters(min_codepoint=0xD800, max_codepoint=0xDFFF), min_size=1, max_size=3),
)
ANY_NUMBER = st.one_of(
    st.floats(allow_nan=False, allow_infinity=False),
    st.sampled_from([1e-300, 5e-324, 1e-160, 1e-7, 1e9, 1e300, -0.0]),
    st.integers(-(10**20), 10**20),
)
FUZZ = settings(
    max_examples=40,
    deadline=None,
    suppress_health_check=list(HealthCheck),
    database=None,
)


@pytest.fixture(scope="module")
def srv(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Served]:
    for s in serve(tmp_path_factory.mktemp("upload-fuzz")):
        c, h = s.as_("operator")
        raw = json.dumps(PLAN).encode()
        assert c.post("/api/plans", files={"file": ("t.json", raw)}, headers=h).status_code == 201
        assert c.post("/api/rounds", json={"plan_id": 1}, headers=h).status_code == 201
        drilled(s, 1, [str(i) for i in range(1, 8)])  # as-drilled: of a round that drilled
        yield s


def _counts(srv: Served) -> tuple[Any, ...]:
    """Every stored row of every table a request could change (``stored``)."""
    return stored(srv, TABLES)


def _answered(srv: Served, r: Any, before: tuple[Any, ...]) -> None:
    assert r.status_code < 500, (r.status_code, r.text[:300])
    body = r.json()  # a JSON answer, whatever it names
    if r.status_code >= 400:
        assert body["detail"], body
        assert _counts(srv) == before


def _mutate(doc: dict[str, Any], path: list[Any], value: object) -> dict[str, Any]:
    out = copy.deepcopy(doc)
    at: Any = out
    for key in path[:-1]:
        at = at[key]
    at[path[-1]] = value
    return out


@FUZZ
@given(
    data=st.data(),
    hole=st.integers(0, len(PLAN["holes"]) - 1),
)
def test_any_plan_is_answered_and_a_refused_one_changes_nothing(
    srv: Served, data: st.DataObject, hole: int
) -> None:
    field = data.draw(st.sampled_from(["id", "type", "collar", "toe", "name"]))
    if field in ("collar", "toe"):
        path: list[Any] = ["holes", hole, field, data.draw(st.integers(0, 2))]
        value: object = data.draw(ANY_NUMBER)
    elif field == "name":
        path, value = ["name"], data.draw(ANY_TEXT)
    else:
        path, value = ["holes", hole, field], data.draw(ANY_TEXT)
    raw = json.dumps(_mutate(PLAN, path, value)).encode()  # a lone surrogate: its JSON escape
    c, h = srv.as_("operator")
    before = _counts(srv)
    _answered(srv, c.post("/api/plans", files={"file": ("p.json", raw)}, headers=h), before)


@FUZZ
@given(data=st.data(), target=st.integers(0, len(SURVEY["rig_targets"]) - 1))
def test_any_survey_is_answered_and_a_refused_one_changes_nothing(
    srv: Served, data: st.DataObject, target: int
) -> None:
    field = data.draw(st.sampled_from(["sigma_m", "rms_tolerance_m", "t.sigma_m", "t.name"]))
    if field.startswith("t."):
        key = field[2:]
        value: object = data.draw(ANY_TEXT if key == "name" else ANY_NUMBER)
        doc = _mutate(SURVEY, ["rig_targets", target, key], value)
    else:
        doc = _mutate(SURVEY, [field], data.draw(ANY_NUMBER))
    c, h = srv.as_("operator")
    before = _counts(srv)
    r = c.post(
        "/api/surveys",
        content=json.dumps(doc).encode(),
        headers=h | {"content-type": "application/json"},
    )
    _answered(srv, r, before)
    assert r.status_code in (200, 201, 422), r.text[:300]  # read and judged, not refused unread


@FUZZ
@given(data=st.data(), hole=st.integers(0, len(AS_DRILLED["holes"]) - 1))
def test_any_as_drilled_survey_is_answered_and_a_refused_one_changes_nothing(
    srv: Served, data: st.DataObject, hole: int
) -> None:
    if data.draw(st.booleans()):
        doc = _mutate(AS_DRILLED, ["holes", hole, "id"], data.draw(ANY_TEXT))
    else:
        axis = data.draw(st.integers(0, 2))
        doc = _mutate(AS_DRILLED, ["holes", hole, "collar", axis], data.draw(ANY_NUMBER))
    c, h = srv.as_("operator")
    before = _counts(srv)
    raw = json.dumps(doc).encode()
    r = c.post("/api/rounds/1/as-drilled", files={"file": ("d.json", raw)}, headers=h)
    _answered(srv, r, before)
    assert r.status_code in (200, 201, 422), r.text[:300]  # read and judged, not refused unread
