"""The accuracy report: the paper's Table 5, toes and tolerances, and every output format."""

from __future__ import annotations

import json
import re
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controller.errors import JumboError, PlanError
from controller.plans import HoleType, load_plan
from controller.plans.asdrilled import (
    dump_as_drilled_json,
    load_as_drilled,
    parse_as_drilled_csv,
    parse_as_drilled_iredes,
    parse_as_drilled_json,
    validate_as_drilled,
)
from controller.plans.model import validate_plan_data
from controller.report import build_report
from controller.report_render import render_report, report_iredes
from controller.tolerance import DEFAULT_TOLERANCES_M
from tests.conftest import PLANS

TABLE5_TRAELEN = [0.076, 0.300, 0.124, 0.269, 0.188, 0.191, 0.190]
TABLE4_D = [
    (0.060, 0.012, -0.044),
    (0.286, 0.000, -0.090),
    (0.053, -0.112, -0.007),
    (0.089, -0.253, -0.018),
    (-0.096, -0.158, -0.033),
    (-0.087, -0.152, -0.077),
    (-0.102, -0.155, -0.040),
]


def _traelen():  # type: ignore[no-untyped-def]
    return build_report(
        load_plan(PLANS / "traelen.json"), load_as_drilled(PLANS / "traelen-as-drilled.json")
    )


def test_reproduces_paper_table_5_traelen() -> None:
    """Per hole within 1 mm of Table 5 (the paper's e comes from unrounded survey coordinates; the
    published 3-decimal tables move e by up to ~1 mm), and the mean 0.191 m exactly at 3 decimals."""
    r = _traelen()
    for h, e, d in zip(r.holes, TABLE5_TRAELEN, TABLE4_D, strict=True):
        assert h.e == pytest.approx(e, abs=0.001), h.id
        assert (h.dx, h.dy, h.dz) == pytest.approx(d, abs=0.0011)  # Table 4, same rounding
    assert round(r.summary.mean_e, 3) == 0.191
    assert r.summary.drilled == 7 and r.summary.not_drilled == ()


def test_sign_is_planned_minus_drilled() -> None:
    h = _traelen().holes[1]  # Table 4 hole 2: dx = +0.286 (drilled collar nearer the rig)
    assert h.dx == pytest.approx(11.271 - 10.985)


def test_json_has_holes_and_summary() -> None:
    doc = json.loads(render_report(_traelen(), "json"))
    assert [round(h["e"], 3) for h in doc["holes"]][1] == 0.300
    assert set(doc["holes"][0]) >= {"id", "dx", "dy", "dz", "e"}
    assert round(doc["summary"]["mean_e"], 3) == 0.191
    assert doc["summary"]["within_tolerance"] == 0


_unit = st.tuples(*[st.floats(-1, 1)] * 3).filter(lambda v: 0.3 < float(np.linalg.norm(v)) < 1)
_metres = st.floats(-0.5, 0.5)


@settings(max_examples=200, deadline=None)
@given(axis=_unit, along=_metres, across=_metres, turn=st.floats(0, 6.3))
def test_e_splits_into_across_and_along_the_planned_axis(
    axis: tuple[float, float, float], along: float, across: float, turn: float
) -> None:
    """A drilled collar ``along`` metres towards the rig on the planned axis and ``across`` metres
    off it, in any direction square to it: the report gives back both, and e² = across² + along²."""
    a = np.array(axis) / np.linalg.norm(axis)
    if a[0] < 0.3:
        a[0] = 0.3  # the plan refuses holes drilled back towards the rig
        a /= np.linalg.norm(a)
    u = np.cross(a, [0.0, 0.0, 1.0] if abs(a[2]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    w = np.cross(a, u)
    collar = np.array([10.0, 0.5, 2.0])
    drilled = collar - along * a + across * (np.cos(turn) * u + np.sin(turn) * w)
    plan = validate_plan_data(
        {
            "frame": "rig",
            "holes": [{"id": "1", "collar": collar.tolist(), "toe": (collar + 4 * a).tolist()}],
        },
        "p.json",
    )
    r = build_report(
        plan,
        validate_as_drilled(
            {"frame": "rig", "holes": [{"id": "1", "collar": drilled.tolist()}]}, "d.json"
        ),
    )
    [h] = r.holes
    assert h.e_along == pytest.approx(along, abs=1e-9)
    assert h.e_across == pytest.approx(abs(across), abs=1e-9)
    assert h.e**2 == pytest.approx(h.e_across**2 + h.e_along**2, abs=1e-12)
    assert r.summary.mean_e_across == pytest.approx(abs(across), abs=1e-9)


def test_traelen_e_splits_into_the_booms_aim_and_the_rocks_standoff() -> None:
    """The paper's Trælen holes: hole 2's 30 cm is 28 cm along the planned axis (the rock 28 cm
    nearer the rig than the plan's face) and 10.6 cm across it; over the round the boom's aim
    accounts for a mean 14.6 cm of the 19.1."""
    r = _traelen()
    h2 = r.holes[1]
    assert h2.e_along == pytest.approx(0.280, abs=0.001)
    assert h2.e_across == pytest.approx(0.106, abs=0.001)
    assert r.summary.mean_e_across == pytest.approx(0.146, abs=0.001)
    doc = json.loads(render_report(r, "json"))
    assert doc["summary"]["mean_e_across"] == pytest.approx(r.summary.mean_e_across)
    assert "e_across" in render_report(r, "csv").splitlines()[5]
    assert "e across" in render_report(r, "html")


def test_toes_angle_and_depth_with_source() -> None:
    plan = load_plan(PLANS / "flekkefjord.json")
    drilled = parse_as_drilled_json(
        json.dumps(
            {
                "frame": "rig",
                "holes": [
                    {
                        "id": "1",
                        "collar": [10.659, 0.675, 2.238],
                        "toe": [10.659 + 3.8 * 0.9998477, 0.675, 2.238 + 3.8 * 0.0174524],
                    },
                    {
                        "id": "2",
                        "collar": [10.390, 1.592, 1.419],
                        "toe": [14.390, 1.592, 1.419],
                        "toe_source": "nominal",
                    },
                    {"id": "9", "collar": [10.0, 0.0, 1.0]},
                ],
            }
        ).encode(),
        "d.json",
    )
    r = build_report(plan, drilled)
    h1, h2, h3, h4 = r.holes
    assert h1.e == pytest.approx(0.020) and h1.within_tolerance is True  # undefined: 5 cm
    assert h1.angle_deviation_deg == pytest.approx(1.0, abs=0.01)
    assert h1.depth_deviation_m == pytest.approx(-0.2, abs=1e-6)
    assert h1.toe_source == "measured" and h2.toe_source == "nominal"
    assert h3.e is None and h4.e is None
    assert r.summary.not_drilled == ("3", "4") and r.summary.unplanned == ("9",)
    assert r.summary.drilled == 2
    html = render_report(r, "html")
    assert "nominal</b> (computed from collar, length and angles, not measured)" in html
    assert "Not drilled: 3, 4." in html and "not in the plan (ignored): 9." in html


def test_tolerance_classes_per_type() -> None:
    assert DEFAULT_TOLERANCES_M[HoleType.CONTOUR] < DEFAULT_TOLERANCES_M[HoleType.STOPING]
    r = build_report(
        load_plan(PLANS / "traelen.json"),
        load_as_drilled(PLANS / "traelen-as-drilled.json"),
        {HoleType.UNDEFINED: 0.2},
    )
    assert r.summary.within_tolerance == 5  # e = 0.300 and 0.269 are over 0.2 m
    assert r.summary.by_type["undefined"]["tolerance_m"] == 0.2


def test_frames_must_agree() -> None:
    with pytest.raises(JumboError, match="register the plan first"):
        build_report(
            load_plan(PLANS / "face-demo.json"), load_as_drilled(PLANS / "traelen-as-drilled.json")
        )


class _Collect(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.tags: list[str] = []
        self.urls: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self.tags.append(tag)
        self.urls += [v or "" for k, v in attrs if k in ("src", "href")]


def test_html_is_one_self_contained_printable_file() -> None:
    page = render_report(_traelen(), "html")
    p = _Collect()
    p.feed(page)
    assert p.tags.count("svg") == 2 and "script" not in p.tags and "link" not in p.tags
    assert all(u.startswith("url(#") or u.startswith("#") for u in p.urls)
    assert not re.search(r"(src|href)=\"https?:", page)
    assert "@media print" in page
    assert page.count("<tr>") >= 7 + 3
    assert "arrows ×2" in page  # magnified deviation arrows with a scale
    assert "e, cm" in page  # histogram axis


def test_csv_report() -> None:
    lines = render_report(_traelen(), "csv").splitlines()
    header = next(i for i, ln in enumerate(lines) if ln.startswith("id,"))
    assert lines[header].split(",")[8:12] == ["dx", "dy", "dz", "e"]
    assert lines[header + 2].split(",")[11] == "0.2998"
    assert any("mean_e: 0.1908" in ln for ln in lines[:header])


def test_iredes_quality_log_reads_back_as_an_as_drilled_survey(tmp_path: Path) -> None:
    xml = report_iredes(_traelen())
    assert "<DRPQual" in xml and "<HoleQualityData>" in xml and "<DrillSeq>7</DrillSeq>" in xml
    back = parse_as_drilled_iredes(xml.encode(), "q.xml")
    assert back == load_as_drilled(PLANS / "traelen-as-drilled.json").model_copy(
        update={"name": back.name}
    )
    (tmp_path / "q.xml").write_text(xml)
    assert load_as_drilled(tmp_path / "q.xml").holes[6].collar == (11.246, -2.026, 0.706)


def test_the_iredes_quality_logs_drill_sequence_is_the_order_drilled() -> None:
    """DrillSeq is the order the round drilled the holes (its events), not the plan's; without
    a round's events the plan's order is all there is."""
    import dataclasses

    r = _traelen()
    seq = re.compile(r"<HoleId>([^<]+)</HoleId>.*?<DrillSeq>(\d+)</DrillSeq>", re.S)
    assert [m[0] for m in seq.findall(report_iredes(r))] == [h.id for h in r.holes]
    order = ("7", "3", "1", "2", "6", "5", "4")
    xml = report_iredes(dataclasses.replace(r, drilled_order=order))
    assert seq.findall(xml) == [(hid, str(i)) for i, hid in enumerate(order, start=1)]
    xml = report_iredes(dataclasses.replace(r, drilled_order=("5", "2")))  # the rest after
    assert [m[0] for m in seq.findall(xml)] == ["5", "2", "1", "3", "4", "6", "7"]


def test_as_drilled_csv_like_table_4() -> None:
    text = (
        "i,x,y,z,dx,dy,dz\n1,10.635,1.952,3.202,0.060,0.012,-0.044\n"
        "2,10.985,2.020,2.478,0.286,0.000,-0.090\n"
    )
    d = parse_as_drilled_csv(text.encode(), "t4.csv")
    assert [h.collar for h in d.holes] == [(10.635, 1.952, 3.202), (10.985, 2.020, 2.478)]
    assert d.holes[0].toe is None


@pytest.mark.parametrize(
    "text, expected",
    [
        ("id,x,y\n1,2,3\n", "(header): missing column(s) z"),
        ("id,x,y,z\n1,2,q,3\n", "hole 1: y: not a number: 'q' (row 2)"),
        ("id,x,y,z\n1,2,3,4\n1,2,3,5\n", "hole 1: id: duplicate id"),
        (
            "id,x,y,z,x2,y2,z2,toe_source\n1,2,3,4,6,3,4,guessed\n",
            "hole 1: toe_source: Input should be 'measured' or 'nominal'",
        ),
    ],
)
def test_as_drilled_errors(text: str, expected: str) -> None:
    with pytest.raises(PlanError) as e:
        parse_as_drilled_csv(text.encode(), "a.csv")
    assert any(expected in str(p) for p in e.value.problems), e.value.problems


def test_as_drilled_json_round_trip() -> None:
    d = load_as_drilled(PLANS / "traelen-as-drilled.json")
    assert parse_as_drilled_json(dump_as_drilled_json(d).encode(), "x") == d


def test_toe_source_without_toe_is_refused() -> None:
    with pytest.raises(PlanError, match="toe_source given without a toe"):
        parse_as_drilled_json(
            b'{"holes": [{"id": "1", "collar": [1, 2, 3], "toe_source": "nominal"}]}', "x"
        )


@pytest.mark.parametrize("fmt", ["json", "csv", "iredes"])
def test_as_drilled_written_in_every_format_reads_back(fmt: str) -> None:
    from controller.plans.asdrilled import dump_as_drilled

    d = parse_as_drilled_json(
        json.dumps(
            {
                "frame": "rig",
                "name": "sim",
                "holes": [
                    {
                        "id": "1",
                        "collar": [10.6587, 0.6751, 2.199],
                        "toe": [14.6587, 0.6751, 2.1918],
                    },
                    {"id": "2", "collar": [10.39, 1.592, 1.4007]},
                ],
            }
        ).encode(),
        "x",
    )
    text = dump_as_drilled(d, fmt).encode()
    back = {
        "json": parse_as_drilled_json,
        "csv": parse_as_drilled_csv,
        "iredes": parse_as_drilled_iredes,
    }[fmt](text, "x")
    assert back == d


@settings(max_examples=60)
@given(
    kinds=st.lists(st.sampled_from(list(HoleType)), min_size=7, max_size=7),
    drilled=st.lists(st.booleans(), min_size=7, max_size=7),
)
def test_the_report_names_every_hole_of_the_cut_not_drilled(
    kinds: list[HoleType], drilled: list[bool]
) -> None:
    """Whatever the holes' types and which of them were drilled: the summary's
    ``cut_not_drilled`` is the cut and relief holes not drilled, in the plan's order, and every
    rendering says so (HTML in a warning, CSV in its summary line, JSON); none when the cut is
    whole."""
    doc = json.loads((PLANS / "traelen.json").read_text())
    for hole, kind in zip(doc["holes"], kinds, strict=True):
        hole["type"] = kind.value
    plan = validate_plan_data(doc, "typed.json")
    survey = load_as_drilled(PLANS / "traelen-as-drilled.json")
    kept = tuple(h for h, d in zip(survey.holes, drilled, strict=True) if d)
    r = build_report(plan, survey.model_copy(update={"holes": kept}))
    expected = [
        h.id
        for h, k, d in zip(plan.holes, kinds, drilled, strict=True)
        if k in (HoleType.CUT, HoleType.RELIEF) and not d
    ]
    assert list(r.summary.cut_not_drilled) == expected
    assert json.loads(render_report(r, "json"))["summary"]["cut_not_drilled"] == expected
    html, csv = render_report(r, "html"), render_report(r, "csv")
    if expected:
        assert f"{len(expected)} hole(s) of the cut not drilled ({', '.join(expected)})" in html
        assert f"cut not drilled: {json.dumps(expected)}" in csv
    else:
        assert "cut-not-drilled" not in html and "cut not drilled" not in csv
