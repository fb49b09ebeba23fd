"""Plan JSON: the paper's files load, and every bad input is refused whole with hole and field named."""

from __future__ import annotations

import contextlib
import json
import math
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from controller.errors import PlanError
from controller.plans import MAX_HOLES, load_plan
from controller.plans.jsonfmt import dump_plan_json, parse_plan_json
from tests.conftest import PLANS


def _doc(*holes: dict, **top: object) -> str:
    return json.dumps({"holes": list(holes), **top})


def _hole(
    id: object = "1",
    collar: object = (11.0, 0.5, 2.0),
    toe: object = (15.0, 0.5, 2.0),
    **kw: object,
) -> dict:
    return {
        "id": id,
        "collar": list(collar) if isinstance(collar, tuple) else collar,
        "toe": list(toe) if isinstance(toe, tuple) else toe,
        **kw,
    }


def _problems(text: str | bytes) -> list[str]:
    with pytest.raises(PlanError) as e:
        parse_plan_json(text, "p.json")
    assert str(e.value).startswith("p.json: ")
    return [str(p) for p in e.value.problems]


def test_paper_plans_load() -> None:
    fl = load_plan(PLANS / "flekkefjord.json")
    tr = load_plan(PLANS / "traelen.json")
    assert [h.id for h in fl.holes] == ["1", "2", "3", "4"]
    assert tr.holes[6].collar == (11.144, -2.181, 0.666) and tr.holes[6].toe == (
        15.636,
        -2.318,
        0.889,
    )
    assert fl.holes[0].length_m == pytest.approx(4.0)
    assert tr.frame == "rig"


def test_json_round_trip_loses_nothing() -> None:
    tr = load_plan(PLANS / "traelen.json")
    assert parse_plan_json(dump_plan_json(tr)) == tr


def test_integer_ids_are_kept_as_text() -> None:
    plan = parse_plan_json(_doc(_hole(id=7)))
    assert plan.holes[0].id == "7"


@pytest.mark.parametrize(
    "hole, expected",
    [
        (
            _hole(collar=(11.0, float("nan"), 2.0)),
            "hole 1: collar.y: Input should be a finite number",
        ),
        (_hole(toe=(15.0, 0.5, float("inf"))), "hole 1: toe.z: Input should be a finite number"),
        (_hole(collar=(11.0, "0.5", 2.0)), "hole 1: collar.y: Input should be a valid number"),
        (_hole(collar=(11.0, True, 2.0)), "hole 1: collar.y: Input should be a valid number"),
        (_hole(toe=(15.0, 0.5)), "hole 1: toe.z: Field required"),
        ({"id": "1", "collar": [11.0, 0.5, 2.0]}, "hole 1: toe: Field required"),
        (
            _hole(toe=(11.0, 0.5, 2.0)),
            "hole 1: toe: toe is 0.000 m from the collar: a zero-length hole",
        ),
        (
            _hole(toe=(7.0, 0.5, 2.0)),
            "hole 1: toe: toe is behind the collar: the hole drills away from the rig frame's +x",
        ),
        (
            _hole(collar=(11000.0, 500.0, 2000.0), toe=(15000.0, 500.0, 2000.0)),
            "hole 1: toe: hole is 4000 long: the coordinates look like millimetres",
        ),
        (_hole(toe=(50.0, 0.5, 2.0)), "hole 1: toe: hole is 39.0 m long; at most 30.0 m expected"),
        (
            _hole(collar=(600.0, 0.5, 2.0), toe=(604.0, 0.5, 2.0)),
            "hole 1: collar: (600.0, 0.5, 2.0) is more than 500 m from the rig",
        ),
        (_hole(colar=(1, 2, 3)), "hole 1: colar: unknown field"),
        (
            _hole(type="wedge"),
            "hole 1: type: Input should be 'cut', 'stoping', 'contour', 'lifter', 'relief' or 'undefined'",
        ),
        (_hole(diameter_mm=-45), "hole 1: diameter_mm: Input should be greater than 0"),
        (_hole(id=""), "id: String should have at least 1 character"),
        (
            {"collar": [11.0, 0.5, 2.0], "toe": [15.0, 0.5, 2.0]},
            "hole #1 (no id): id: Field required",
        ),
        ("not a hole", "hole #1 (no id): (hole): Input should be a valid dictionary"),
    ],
)
def test_bad_hole_is_named(hole: dict, expected: str) -> None:
    problems = _problems(_doc(hole))
    assert any(expected in p for p in problems), problems


def test_every_problem_is_reported_at_once() -> None:
    problems = _problems(
        _doc(
            _hole("1", collar=(11.0, float("nan"), 2.0)),
            _hole("2"),
            _hole("2"),
            _hole("3", toe=(5.0, 0.5, 2.0)),
        )
    )
    # shape errors and duplicate ids together; geometry is judged only on well-formed holes
    assert problems == [
        "hole 1: collar.y: Input should be a finite number",
        "hole 2: id: duplicate id: hole #3 in the file repeats the id of hole #2",
    ]
    problems = _problems(
        _doc(
            _hole("2"),
            _hole("2"),
            _hole("3", toe=(5.0, 0.5, 2.0)),
            _hole("4", toe=(11.0, 0.5, 2.0)),
        )
    )
    assert problems == [
        "hole 2: id: duplicate id: hole #2 in the file repeats the id of hole #1",
        "hole 3: toe: toe is behind the collar: the hole drills away from the rig frame's +x (towards the face)",
        "hole 4: toe: toe is 0.000 m from the collar: a zero-length hole (at least 0.05 m expected)",
    ]


def test_backward_in_plan_frame_is_against_the_other_holes() -> None:
    holes = [_hole(str(i), collar=(0.0, i, 0.0), toe=(0.0, i, -4.0)) for i in range(5)]
    holes.append(_hole("9", collar=(0.0, 9, 0.0), toe=(0.0, 9, 4.0)))
    problems = _problems(_doc(*holes, frame="plan"))
    assert problems == [
        "hole 9: toe: toe is behind the collar: the hole drills away from the plan's mean drilling direction"
    ]


@pytest.mark.parametrize(
    "text, expected",
    [
        ('{"holes": [', "(file): not valid JSON: Expecting value at line 1 column 12"),
        (b"\xff\xfe{}", "(file): not UTF-8 text (byte 0)"),
        ("[]", "(document): expected an object with a 'holes' list"),
        ('{"holes": []}', "holes: the plan has no holes; at least one expected"),
        ('{"holes": {}}', "holes: Input should be a valid tuple"),
        ('{"holes": [], "frame": "tunnel"}', "frame: Input should be 'rig' or 'plan'"),
        ('{"holes": [], "version": 2}', "version: Input should be 1"),
        ("[" * 100_000 + "]" * 100_000, "(file): JSON nested too deeply"),
    ],
)
def test_bad_document(text: str | bytes, expected: str) -> None:
    problems = _problems(text)
    assert any(expected in p for p in problems), problems


def test_too_many_holes_and_too_large() -> None:
    many = _doc(*[_hole(str(i)) for i in range(MAX_HOLES + 1)])
    assert _problems(many) == [f"holes: too many holes ({MAX_HOLES + 1}; at most {MAX_HOLES})"]
    big = '{"holes": [], "name": "' + "x" * (9 * 1024 * 1024) + '"}'
    [p] = _problems(big)
    assert p == f"(file): file is {len(big)} bytes; at most 8388608 expected"


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(PlanError, match=r"(?s)nope.json: 1 problem.*cannot read: No such file"):
        load_plan(tmp_path / "nope.json")


@given(st.text(max_size=300) | st.binary(max_size=300))
def test_reader_raises_only_plan_error(raw: str | bytes) -> None:
    with contextlib.suppress(PlanError):
        parse_plan_json(raw)


@given(
    st.recursive(
        st.none() | st.booleans() | st.floats() | st.integers() | st.text(max_size=5),
        lambda c: (
            st.lists(c, max_size=4)
            | st.dictionaries(
                st.sampled_from(["id", "collar", "toe", "holes", "type", "x"]), c, max_size=4
            )
        ),
        max_leaves=30,
    )
)
def test_structured_garbage_raises_only_plan_error(data: object) -> None:
    doc = {"holes": [data]} if not isinstance(data, dict) else data
    try:
        plan = parse_plan_json(json.dumps(doc))
    except PlanError:
        return
    for h in plan.holes:  # anything accepted is a valid hole
        assert all(math.isfinite(c) for c in (*h.collar, *h.toe))
