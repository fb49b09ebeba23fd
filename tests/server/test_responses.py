"""A big answer made in steps (server/responses.py ``json_in_steps``) is the app's own answer:
the same JSON as FastAPI's serialization through :class:`SafeJSONResponse`, whatever the text
(lone surrogates too) and numbers it holds, and the plan and round a viewer reads come so."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import BaseModel

from server.responses import SafeJSONResponse, json_in_steps
from tests.server_fixtures import serve

ROOT = Path(__file__).resolve().parents[2]

TEXT = st.text(st.characters(codec=None, exclude_categories=()), max_size=8)
VALUE = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | TEXT,
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(TEXT, inner, max_size=3),
    max_leaves=8,
)


class Item(BaseModel):
    name: str
    value: Any


class Inner(BaseModel):
    holes: list[Item] | None
    note: str


class Outer(BaseModel):
    id: int
    inner: Inner
    extra: dict[str, Any]


def _default(model: BaseModel) -> Any:
    return json.loads(SafeJSONResponse(model.model_dump(mode="json")).body)


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.builds(Item, name=TEXT, value=VALUE), max_size=5) | st.none(),
    TEXT,
    st.dictionaries(TEXT, VALUE, max_size=3),
)
def test_an_answer_in_steps_is_the_default_answer(
    holes: list[Item] | None, note: str, extra: dict[str, Any]
) -> None:
    model = Outer(id=1, inner=Inner(holes=holes, note=note), extra=extra)
    try:
        want = _default(model)
    except UnicodeEncodeError:  # pydantic cannot dump a lone surrogate as a key inside an Any
        with pytest.raises(UnicodeEncodeError):  # (no input reaches a model so: text.py)
            json_in_steps(model, "inner", "holes")
        return
    stepped = json_in_steps(model, "inner", "holes")
    assert stepped.media_type == "application/json"
    assert json.loads(stepped.body) == want


def test_a_lone_surrogate_key_fails_in_steps_as_it_fails_by_default() -> None:
    """The example Hypothesis found in CI's neighbourhood: both ways raise the same."""
    model = Outer(id=1, inner=Inner(holes=[Item(name="a", value={"\ud800": 1})], note=""), extra={})
    with pytest.raises(UnicodeEncodeError):
        _default(model)
    with pytest.raises(UnicodeEncodeError):
        json_in_steps(model, "inner", "holes")


def test_a_viewer_reads_the_plan_and_the_round_as_before(tmp_path: Path) -> None:
    for srv in serve(tmp_path):
        c, h = srv.as_("operator")
        raw = (ROOT / "plans" / "traelen.json").read_bytes()
        plan = c.post("/api/plans", files={"file": ("t.json", raw)}, headers=h).json()
        rnd = c.post("/api/rounds", json={"plan_id": plan["id"]}, headers=h).json()
        v, _ = srv.as_("viewer")
        got = v.get(f"/api/plans/{plan['id']}")
        assert got.status_code == 200 and got.headers["content-type"] == "application/json"
        assert [x["id"] for x in got.json()["plan"]["holes"]] == [str(i) for i in range(1, 8)]
        sent = [x["collar"] for x in json.loads(raw)["holes"]]
        assert [x["collar"] for x in got.json()["plan"]["holes"]] == sent
        r = v.get(f"/api/rounds/{rnd['id']}")
        assert r.status_code == 200 and len(r.json()["holes"]) == 7
        assert {k for k in r.json()} == set(rnd)  # every field the round's other answers give
        return
