"""CSV and IREDES plan files: round trips, aliases, checksums, hostile XML, and fuzzing."""

from __future__ import annotations

import contextlib
import json
import re

import jsonschema
import pytest
from hypothesis import given
from hypothesis import strategies as st

from controller.errors import PlanError
from controller.plans import (
    FORMATS,
    Hole,
    HoleType,
    Plan,
    csvfmt,
    dump_plan,
    load_plan,
    parse_plan,
    plan_json_schema,
)
from controller.plans.asdrilled import parse_as_drilled_csv
from controller.plans.csvfmt import parse_plan_csv
from controller.plans.iredes import checksum_readings, crc32_of, parse_plan_iredes
from controller.plans.jsonfmt import parse_plan_json
from tests.conftest import PLANS, ROOT

EXT = {"json": "p.json", "csv": "p.csv", "iredes": "p.xml"}


def _problems(fn, raw: bytes | str) -> list[str]:  # type: ignore[no-untyped-def]
    with pytest.raises(PlanError) as e:
        fn(raw.encode() if isinstance(raw, str) else raw, "f")
    return [str(p) for p in e.value.problems]


finite = st.floats(-300, 300, allow_nan=False).map(lambda v: round(v, 6))
holes = st.builds(
    lambda i, name, kind, c, d, dia: Hole(
        id=f"h{i}",
        name=name,
        type=kind,
        collar=c,
        toe=(c[0] + d[0], c[1] + d[1], c[2] + d[2]),
        diameter_mm=dia,
    ),
    st.integers(0, 10**6),
    st.none()
    | st.text(
        st.characters(codec="utf-8", categories=["L", "N", "Zs"]), min_size=1, max_size=12
    ).filter(str.strip),
    st.sampled_from(list(HoleType)),
    st.tuples(finite, finite, finite),
    st.tuples(st.floats(1, 6), st.floats(-0.5, 0.5), st.floats(-0.5, 0.5)),
    st.none() | st.floats(20, 200).map(lambda v: round(v, 1)),
)
plans = st.builds(
    lambda hs, name: Plan(name=name, frame="plan", holes=tuple({h.id: h for h in hs}.values())),
    st.lists(holes, min_size=1, max_size=12),
    st.text(st.characters(codec="utf-8", categories=["L", "N", "Zs"]), max_size=30),
)


@given(plans, st.sampled_from(FORMATS), st.sampled_from(FORMATS))
def test_round_trips_lose_nothing(plan: Plan, a: str, b: str) -> None:
    """JSON ⇄ CSV ⇄ IREDES, in any order."""
    once = parse_plan(dump_plan(plan, a).encode(), EXT[a])  # type: ignore[arg-type]
    twice = parse_plan(dump_plan(once, b).encode(), EXT[b])  # type: ignore[arg-type]
    assert once == plan and twice == plan


@pytest.mark.parametrize("name", ["face-demo.csv", "face-demo.xml"])
def test_face_demo_formats_agree(name: str) -> None:
    assert load_plan(PLANS / name) == load_plan(PLANS / "face-demo.json")


def test_paper_table_as_csv_with_aliases_and_semicolons() -> None:
    text = (
        "Hole;Collar X [m];Collar Y [m];Collar Z [m];Toe X;Toe Y;Toe Z;Hole type;Dia (mm)\n"
        "1;10,695;1,963;3,158;15,776;2,251;3,423;Cut;45\n"
    )
    plan = parse_plan_csv(text.encode(), "t.csv")
    h = plan.holes[0]
    assert (h.id, h.collar, h.toe, h.type, h.diameter_mm) == (
        "1",
        (10.695, 1.963, 3.158),
        (15.776, 2.251, 3.423),
        HoleType.CUT,
        45.0,
    )


def test_csv_with_derived_columns_and_bom() -> None:
    text = "\ufeffi,x1,y1,z1,x2,y2,z2,length\n1,10.659,0.675,2.218,14.659,0.675,2.218,4.0\n"
    assert parse_plan_csv(text.encode(), "t.csv").holes[0].toe == (14.659, 0.675, 2.218)


@pytest.mark.parametrize(
    "text, expected",
    [
        ("x1,y1,z1,x2,y2,z2\n1,2,3,4,5,6\n", "(header): missing column(s) id"),
        ("id,x1,y1,z1,x2,y2,z2,colour\n", "column 8: unknown header 'colour'"),
        ("id,x1,x1,y1,z1,x2,y2,z2\n", "column 3: header 'x1' repeats column x1"),
        ("id,x1,y1,z1,x2,y2,z2\n7,11,abc,2,15,0.5,2\n", "hole 7: y1: not a number: 'abc' (row 2)"),
        ("id,x1,y1,z1,x2,y2,z2\n7,11,,2,15,0.5,2\n", "hole 7: y1: empty (row 2)"),
        (
            "id,x1,y1,z1,x2,y2,z2\n7,11,0.5,2,15,0.5\n",
            "hole 7: row 2: has 6 cells; the header has 7",
        ),
        (
            "id,x1,y1,z1,x2,y2,z2\n7,11,nan,2,15,0.5,2\n",
            "hole 7: y1: not a number: 'nan' (row 2)",
        ),
        (  # Python's float reads these; no plan means them
            "id,x1,y1,z1,x2,y2,z2\n7,1_1,\u0661,2,15,0.5,2\n",
            "hole 7: x1: not a number: '1_1' (row 2)",
        ),
        (
            "# frame: rig\n# frame: plan\nid,x1,y1,z1,x2,y2,z2\n7,11,0,2,15,0.5,2\n",
            "# frame: given twice (line 2); once expected",
        ),
        (  # a key no reader uses may repeat: the file is read (its own error shows that)
            "# note: a\n# note: b\nid,x1,y1,z1,x2,y2,z2\n7,11,zz,2,15,0.5,2\n",
            "hole 7: y1: not a number: 'zz' (row 2)",
        ),
        (
            "id,x1,y1,z1,x2,y2,z2\n7,11000,500,2000,15000,500,2000\n",
            "hole 7: toe: hole is 4000 long: the coordinates look like millimetres",
        ),
        (
            "id,x1,y1,z1,x2,y2,z2\n7,11,0.5,2,15,0.5,2\n7,11,1.5,2,15,1.5,2\n",
            "hole 7: id: duplicate id: hole #2 in the file repeats the id of hole #1",
        ),
        ("", "(file): no header row"),
        ('id,x1,y1,z1,x2,y2,z2\n"7,11,0.5\n', "(file): not valid CSV"),
        (
            "# frame: tunnel\nid,x1,y1,z1,x2,y2,z2\n7,11,0.5,2,15,0.5,2\n",
            "frame: Input should be 'rig' or 'plan'",
        ),
    ],
)
def test_csv_errors_name_row_and_column(text: str, expected: str) -> None:
    problems = _problems(parse_plan_csv, text)
    assert any(expected in p for p in problems), problems


def test_csv_every_problem_at_once() -> None:
    text = "id,x1,y1,z1,x2,y2,z2\na,1,x,2,5,0,2\nb,1,0,y,5,0,2\nc,1,0,2,5,0,2\n"
    assert len(_problems(parse_plan_csv, text)) == 2


def _xml() -> bytes:
    return dump_plan(load_plan(PLANS / "traelen.json"), "iredes").encode()


def test_iredes_checksum_is_written_and_verified() -> None:
    raw = _xml()
    m = re.search(rb"<IR:ChkSum>(\d+)</IR:ChkSum>", raw)
    assert m and int(m.group(1)) == crc32_of(raw)
    assert parse_plan_iredes(raw, "x").holes[0].collar == (10.695, 1.963, 3.158)
    tampered = raw.replace(b"<IR:PointZ>3.158</IR:PointZ>", b"<IR:PointZ>3.159</IR:PointZ>", 1)
    [p] = _problems(parse_plan_iredes, tampered)
    assert (
        p.startswith("IR:ChkSum: checksum mismatch: the file says ")
        and "was changed or damaged" in p
    )
    assert _problems(
        parse_plan_iredes, re.sub(rb"<IR:GenTrailer>.*</IR:GenTrailer>", b"", raw, flags=re.S)
    ) == ["IR:ChkSum: missing: an IREDES file ends with IR:GenTrailer/IR:ChkSum"]


def test_iredes_axes_are_northing_easting() -> None:
    """PointX is northing (our y), PointY easting (our x)."""
    raw = _xml().decode()
    first = raw[raw.index("<StartPoint>") : raw.index("</StartPoint>")]
    assert "<IR:PointX>1.963</IR:PointX>" in first and "<IR:PointY>10.695</IR:PointY>" in first


def test_iredes_hex_checksum_and_vendor_types() -> None:
    raw = _xml().replace(
        b"<TypeOfHole>Undefined</TypeOfHole>", b"<TypeOfHole>Perimeter</TypeOfHole>"
    )
    crc = crc32_of(raw)
    raw = re.sub(rb"<IR:ChkSum>\d+</IR:ChkSum>", f"<IR:ChkSum>{crc:08X}</IR:ChkSum>".encode(), raw)
    assert parse_plan_iredes(raw, "x").holes[0].type is HoleType.CONTOUR


@given(st.integers(0, 0xFFFFFFFF), st.integers(0, 0xFFFFFFFF))
def test_a_checksum_is_read_in_decimal_or_hex_whatever_its_digits(crc: int, other: int) -> None:
    """Any CRC written as decimal, ``%08X``, ``%x`` or ``0x%08x`` is accepted, whatever digits it
    happens to have (hex of only 0–9 reads as decimal too: a real CI failure on one day's
    date in the file); a value that no reading of the text gives is refused."""
    for text in (str(crc), f"{crc:08X}", f"{crc:x}", f"0x{crc:08x}"):
        assert crc in checksum_readings(text), text
    for text in (str(other), f"{other:08X}"):
        readings = checksum_readings(text)
        assert other in readings and len(readings) <= 2
        if any(c in "ABCDEF" for c in text):
            assert readings == {other}  # unambiguous: a different CRC never matches


def test_an_iredes_file_signed_in_hex_verifies_on_any_day() -> None:
    """The same plan signed in hex, over many dates in its trailer: every one verifies."""
    base = _xml().decode()
    for day in range(1, 29):
        raw = re.sub(r"\d{4}-\d\d-\d\dT", f"2026-02-{day:02d}T", base).encode()
        raw = re.sub(rb"<IR:ChkSum>\d+</IR:ChkSum>", b"<IR:ChkSum>0</IR:ChkSum>", raw)
        crc = crc32_of(raw)
        raw = raw.replace(b"<IR:ChkSum>0</IR:ChkSum>", f"<IR:ChkSum>{crc:08X}</IR:ChkSum>".encode())
        assert parse_plan_iredes(raw, "x").holes


def _signed(body: str) -> bytes:
    raw = body.encode()
    return re.sub(
        rb"<IR:ChkSum>0</IR:ChkSum>", f"<IR:ChkSum>{crc32_of(raw)}</IR:ChkSum>".encode(), raw
    )


def test_iredes_tmatrix_is_applied() -> None:
    raw = _xml().decode()
    # Translate by 100 m in IREDES x (northing): our y grows by 100.
    raw = raw.replace(
        "<IR:x>0</IR:x>\n            <IR:y>0</IR:y>\n            <IR:z>0</IR:z>\n            <IR:w>1</IR:w>",
        "<IR:x>100</IR:x>\n            <IR:y>0</IR:y>\n            <IR:z>0</IR:z>\n            <IR:w>1</IR:w>",
    )
    raw = re.sub(r"<IR:ChkSum>\d+</IR:ChkSum>", "<IR:ChkSum>0</IR:ChkSum>", raw)
    assert parse_plan_iredes(_signed(raw), "x").holes[0].collar == pytest.approx(
        (10.695, 101.963, 3.158)
    )


@pytest.mark.parametrize(
    "body, expected",
    [
        (
            '<?xml version="1.0"?><!DOCTYPE d [<!ENTITY a "aaaaaaaaaa"><!ENTITY b "&a;&a;&a;&a;&a;&a;&a;&a;">]><DRPPlan>&b;</DRPPlan>',
            "refused XML: DTDForbidden",
        ),
        (
            '<?xml version="1.0"?><!DOCTYPE d [<!ENTITY x SYSTEM "file:///etc/passwd">]><DRPPlan>&x;</DRPPlan>',
            "refused XML",
        ),
        ("<DRPPlan><DrillPlan>", "not well-formed XML"),
        ("<Other/>", "root element is 'Other'; 'DRPPlan' expected"),
        ("\xff", "not well-formed XML"),
    ],
)
def test_hostile_or_broken_xml(body: str, expected: str) -> None:
    problems = _problems(
        parse_plan_iredes, body.encode("latin-1") if body == "\xff" else body.encode()
    )
    assert any(expected in p for p in problems), problems


def test_iredes_hole_errors_name_the_hole() -> None:
    raw = _xml().decode()
    raw = raw.replace("<IR:PointZ>3.158</IR:PointZ>", "<IR:PointZ>high</IR:PointZ>", 1)
    raw = raw.replace("<NumberOfHoles>7</NumberOfHoles>", "<NumberOfHoles>8</NumberOfHoles>")
    raw = re.sub(r"<IR:ChkSum>\d+</IR:ChkSum>", "<IR:ChkSum>0</IR:ChkSum>", raw)
    assert _problems(parse_plan_iredes, _signed(raw)) == [
        "NumberOfHoles: says 8 but the file has 7 Hole elements"
    ]
    raw = raw.replace("<NumberOfHoles>8</NumberOfHoles>", "<NumberOfHoles>7</NumberOfHoles>")
    assert _problems(parse_plan_iredes, _signed(raw)) == [
        "hole 1: collar.z: Input should be a valid number"
    ]


def test_published_schema_matches_the_model() -> None:
    published = (ROOT / "plans" / "plan.schema.json").read_text(encoding="utf-8")
    assert published == plan_json_schema()
    schema = json.loads(published)
    assert schema["properties"]["frame"]["enum"] == ["rig", "plan"]
    for name in ("flekkefjord.json", "traelen.json", "face-demo.json"):
        jsonschema.validate(json.loads((PLANS / name).read_text()), schema)


@given(st.binary(max_size=400))
def test_csv_reader_raises_only_plan_error(raw: bytes) -> None:
    with contextlib.suppress(PlanError):
        parse_plan_csv(raw, "f.csv")


@given(st.text(alphabet='id,xyz12;.\n-0123456789"# :', max_size=300))
def test_csv_reader_on_csv_like_text(text: str) -> None:
    with contextlib.suppress(PlanError):
        parse_plan_csv(("id,x1,y1,z1,x2,y2,z2\n" + text).encode(), "f.csv")


@given(
    st.binary(max_size=400)
    | st.text(alphabet='<>/DRPlan IR:ChkSum="xmlns0123456789', max_size=300).map(str.encode)
)
def test_iredes_reader_raises_only_plan_error(raw: bytes) -> None:
    with contextlib.suppress(PlanError):
        parse_plan_iredes(raw, "f.xml")


@given(st.integers(0, 2000), st.sampled_from([b"<", b">", b"x", b"0", b"\x00", b"&"]))
def test_iredes_reader_on_damaged_real_files(at: int, byte: bytes) -> None:
    raw = _xml()
    with contextlib.suppress(PlanError):
        parse_plan_iredes(raw[:at] + byte + raw[at + 1 :], "f.xml")


def _resigned(raw: str) -> bytes:
    return _signed(re.sub(r"<IR:ChkSum>\d+</IR:ChkSum>", "<IR:ChkSum>0</IR:ChkSum>", raw))


def _first_hole(raw: str) -> tuple[int, int]:
    return raw.index("<Hole>"), raw.index("</Hole>")


@pytest.mark.parametrize("element", ["HoleId", "StartPoint", "EndPoint", "TypeOfHole"])
def test_an_iredes_hole_element_given_twice_is_refused_naming_the_hole(element: str) -> None:
    """Two of what a hole has once: which one was meant is not known (the reader took the
    first). Any of them, and a point's coordinate given twice."""
    raw = _xml().decode()
    a, b = _first_hole(raw)
    hole = raw[a:b]
    m = re.search(rf"<{element}>.*?</{element}>", hole, flags=re.S)
    assert m
    twice = hole[: m.end()] + m.group(0) + hole[m.end() :]
    problems = _problems(parse_plan_iredes, _resigned(raw[:a] + twice + raw[b:]))
    who = "#1" if element == "HoleId" else "1"
    assert problems == [
        f"hole {who}: Hole/{element}: given twice; once expected (which one was meant is not known)"
    ]
    point = hole.replace(
        "<IR:PointX>1.963</IR:PointX>", "<IR:PointX>1.963</IR:PointX><IR:PointX>9</IR:PointX>", 1
    )
    assert point != hole
    [p] = _problems(parse_plan_iredes, _resigned(raw[:a] + point + raw[b:]))
    assert p.startswith("hole 1: StartPoint/PointX: given twice")


@pytest.mark.parametrize("element", ["DrillPosPlan", "DrillPlan", "PlanName"])
def test_an_iredes_plan_element_given_twice_is_refused(element: str) -> None:
    """Also the error itself pickles: it comes back from the server's parser process (two
    DrillPlan elements broke that pool twice; tests/server/hostile/plan-two-drillplans.xml)."""
    import pickle

    from controller.plans.iredes import ElementError

    raw = _xml().decode()
    start = raw.index(f"<{element}") if element != "PlanName" else raw.index("<IR:PlanName")
    close = f"</{element}>" if element != "PlanName" else "</IR:PlanName>"
    end = raw.index(close) + len(close)
    raw = raw[:end] + raw[start:end] + raw[end:]
    assert _problems(parse_plan_iredes, _resigned(raw)) == [
        f"DRPPlan/{element}: given twice; once expected (which one was meant is not known)"
    ]
    again = pickle.loads(pickle.dumps(ElementError("DRPPlan", element)))
    assert (again.parent, again.name) == ("DRPPlan", element)


def test_an_iredes_as_drilled_element_given_twice_is_refused_naming_the_hole() -> None:
    from controller.plans.asdrilled import parse_as_drilled_iredes, quality_log_iredes

    holes = [(str(i), (10.0, float(i), 2.0), (14.0, float(i), 2.0)) for i in range(1, 5)]
    raw = quality_log_iredes("p", "p", "rig", holes)
    assert len(parse_as_drilled_iredes(raw.encode(), "q.xml").holes) == 4
    fourth = raw.index("<HoleId>4</HoleId>")
    a = raw.index("<StartPoint>", fourth)
    b = raw.index("</StartPoint>", fourth) + len("</StartPoint>")
    twice = raw[:b] + raw[a:b] + raw[b:]
    assert _problems(parse_as_drilled_iredes, _resigned(twice)) == [
        "hole 4: Hole/StartPoint: given twice; once expected (which one was meant is not known)"
    ]


TMATRIX = re.compile(r"<IR:TMatrix>.*</IR:TMatrix>", flags=re.S)


def _with_tmatrix(columns: list[list[str]]) -> bytes:
    cols = "".join(
        "<IR:Col>"
        + "".join(f"<IR:{a}>{v}</IR:{a}>" for a, v in zip("xyzw", c, strict=True))
        + "</IR:Col>"
        for c in columns
    )
    return _resigned(TMATRIX.sub(f"<IR:TMatrix>{cols}</IR:TMatrix>", _xml().decode()))


I4 = [["1", "0", "0", "0"], ["0", "1", "0", "0"], ["0", "0", "1", "0"], ["0.5", "0", "0", "1"]]


@pytest.mark.parametrize(
    "columns, says",
    [
        (I4[:3], "four IR:Col of finite"),  # three columns: was ignored, the identity used
        ([I4[0], ["0", "nan", "0", "0"], I4[2], I4[3]], "four IR:Col of finite"),
        ([I4[0], ["0", "1_0", "0", "0"], I4[2], I4[3]], "four IR:Col of finite"),
        ([I4[0], ["0", "-1", "0", "0"], I4[2], I4[3]], "not a rigid transform"),  # a mirror
        ([["3", "0", "0", "0"], ["0", "3", "0", "0"], ["0", "0", "3", "0"], I4[3]], "not a rigid"),
        ([I4[0], I4[1], I4[2], ["0.5", "0", "0", "2"]], "not a rigid transform"),
    ],
)
def test_an_iredes_tmatrix_is_a_rigid_4x4_or_refused(columns: list[list[str]], says: str) -> None:
    """Ignored, a broken TMatrix dropped its translation (the holes 0.5 m off); applied, a
    mirror or a scale moved every hole."""
    [p] = _problems(parse_plan_iredes, _with_tmatrix(columns))
    assert p.startswith("IR:TMatrix: ") and says in p, p


def test_an_iredes_tmatrix_of_a_turn_and_a_shift_is_applied_as_written_to_4_decimals() -> None:
    """Judged by what it does to the file's points: a 30° turn written to 4 decimals (5e-5 off
    orthonormal) moves Trælen's points (some 11 m out) well under 1 mm from a true rotation's
    place, and is taken; the same turn scaled by 1.001 moves them 11 mm, and is refused."""
    turned = [["0.6", "0.8", "0", "0"], ["-0.8", "0.6", "0", "0"], I4[2], I4[3]]
    plan = parse_plan_iredes(_with_tmatrix(turned), "x")  # a turn (53°) and a shift: taken
    n, e = 1.963, 10.695  # the first collar's northing and easting; ours is (x, y) = (e, n)
    assert plan.holes[0].collar == pytest.approx(
        (0.8 * n + 0.6 * e, 0.6 * n - 0.8 * e + 0.5, 3.158)
    )
    c, s_ = "0.8660", "0.5000"
    four = [[c, s_, "0", "0"], ["-" + s_, c, "0", "0"], I4[2], I4[3]]
    plan = parse_plan_iredes(_with_tmatrix(four), "x")
    cos, sin = 0.8660, 0.5
    assert plan.holes[0].collar == pytest.approx(
        (sin * n + cos * e, cos * n - sin * e + 0.5, 3.158)
    )
    scaled = [
        [f"{1.001 * 0.866:.6f}", f"{1.001 * 0.5:.6f}", "0", "0"],
        [f"{-1.001 * 0.5:.6f}", f"{1.001 * 0.866:.6f}", "0", "0"],
        I4[2],
        I4[3],
    ]
    [p] = _problems(parse_plan_iredes, _with_tmatrix(scaled))
    assert (
        p.startswith("IR:TMatrix: not a rigid transform") and "mm off the nearest rotation" in p
    ), p


def test_an_unknown_iredes_hole_type_is_refused_naming_the_known_ones() -> None:
    raw = (
        _xml()
        .decode()
        .replace("<TypeOfHole>Undefined</TypeOfHole>", "<TypeOfHole>Cutt</TypeOfHole>", 1)
    )
    [p] = _problems(parse_plan_iredes, _resigned(raw))
    assert p.startswith("hole 1: TypeOfHole: 'Cutt' is no hole type; one of ") and "cut" in p


@pytest.mark.parametrize(
    ("text", "where"),
    [
        (
            '{"frame": "rig", "holes": [{"id": "1", "collar": [10, 0, 2], "toe": [14, 0, 2]}],'
            ' "holes": [{"id": "2", "collar": [10, 1, 2], "toe": [14, 1, 2]}]}',
            'holes: the key "holes"',
        ),
        (
            '{"frame": "rig", "holes": [{"id": "1", "collar": [10, 0, 2], "toe": [14, 0, 2]},'
            ' {"id": "H\u200b2", "collar": [10, 0, 2], "collar": [10, 5, 2], "toe": [14, 0, 2]}]}',
            'hole H\\u200b2: collar: the key "collar"',
        ),
        (
            '{"frame": "rig", "holes": [{"collar": [10, 0, 2], "toe": [14, 0, 2], "toe": [1, 2, 3]}]}',
            'hole #1: toe: the key "toe"',
        ),
    ],
)
def test_a_json_key_given_twice_is_refused_where_it_is(text: str, where: str) -> None:
    """JSON readers keep the last of two (a plan of 7 holes, then 1, was stored with 1). The
    refusal names the hole (by its id, written so that it shows, or its number) and the key."""
    [p] = _problems(parse_plan_json, text)
    assert p.startswith(where) and "is given twice in one object; once expected" in p, p


@pytest.mark.parametrize("version", ["true", "1.0"])
def test_a_files_version_is_the_integer_1(version: str) -> None:
    """``true`` and ``1.0`` are equal to 1 and were taken as the version."""
    from controller.errors import SurveyError
    from controller.survey import parse_survey

    text = (
        f'{{"version": {version}, "frame": "rig",'
        ' "holes": [{"id": "1", "collar": [10, 0, 2], "toe": [14, 0, 2]}]}'
    )
    assert _problems(parse_plan_json, text) == [
        "version: Value error, the format's version is the integer 1"
    ]
    with pytest.raises(SurveyError, match="the format's version is the integer 1"):
        parse_survey(f'{{"version": {version}, "rig_targets": []}}', "s.json")


def test_an_iredes_element_holding_elements_where_text_is_expected_is_refused() -> None:
    """Only the text before a child was read: ``<IR:PointX>1.963<IR:b/>9</IR:PointX>`` as
    1.963, where XPath's string value is 1.9639."""
    raw = (
        _xml()
        .decode()
        .replace("<IR:PointX>1.963</IR:PointX>", "<IR:PointX>1.963<IR:b/>9</IR:PointX>", 1)
    )
    assert _problems(parse_plan_iredes, _resigned(raw)) == [
        "hole 1: StartPoint/PointX: holds elements where its text is expected (which reading "
        "was meant is not known)"
    ]


@pytest.mark.parametrize("brk", ["\x1c", "\x0c", "\x85", "\u2028", "\x0b"])
def test_csv_lines_break_where_a_csv_reader_breaks_them(brk: str) -> None:
    """``str.splitlines`` broke lines at these too: ``# name: demo<FS># frame: plan`` set the
    frame, and a row with one in it became two holes."""
    text = f"# name: demo{brk}# frame: plan\nid,x1,y1,z1,x2,y2,z2\n1,11,0,2,15,0,2\n"
    try:  # one name line: the frame is not set by it (and a control character is refused)
        assert parse_plan_csv(text, "p.csv").frame == "rig"
    except PlanError as exc:
        assert [p.field for p in exc.problems] == ["name"], exc.problems
    two = f"id,x1,y1,z1,x2,y2,z2\n1,11,0,2,15,0,2{brk}2,11,1,2,15,1,2\n"
    with pytest.raises(PlanError):  # one malformed row, not two holes
        parse_plan_csv(two, "p.csv")


@pytest.mark.parametrize("column", ["id", *csvfmt.COLUMN_UNITS])
@pytest.mark.parametrize("unit", ["m", "mm"])
@pytest.mark.parametrize("style", ["{} [{}]", "{}({})", "{} ( {} )"])
def test_a_columns_unit_in_its_header_is_the_one_it_is_read_in(
    column: str, unit: str, style: str
) -> None:
    """A ``Diameter [m]`` column was read as millimetres (a 45 mm bit written 0.045 became
    0.045 mm), and ``x1 [mm]`` as metres: a header's unit in brackets must be its column's
    (coordinates in metres, the bit in millimetres; an id has none), in plans and as-drilled
    surveys, else the file is refused naming the column and the unit it is read in."""
    header = ["id", "x1", "y1", "z1", "x2", "y2", "z2", "diameter_mm"]
    header[header.index(column)] = style.format(column, unit)
    text = ",".join(header) + "\n1,10,0,2,14,0,2,45\n"
    want = csvfmt.COLUMN_UNITS.get(column)
    if unit == want:
        plan = parse_plan_csv(text, "p.csv")
        assert plan.holes[0].diameter_mm == 45.0 and plan.holes[0].collar == (10.0, 0.0, 2.0)
    else:
        with pytest.raises(PlanError) as err:
            parse_plan_csv(text, "p.csv")
        [problem] = err.value.problems
        read_in = "has no unit" if want is None else f"is read in {UNIT_NAMES[want]}"
        assert f"gives its unit as {unit}; {column} {read_in}" in problem.message
    survey = {"x1": "x", "y1": "y", "z1": "z"}.get(column, column)
    if survey in ("id", "x", "y", "z", "x2", "y2", "z2"):
        cells = ["id", "x", "y", "z", "x2", "y2", "z2"]
        cells[cells.index(survey)] = style.format(survey, unit)
        raw = (",".join(cells) + "\n1,10,0,2,14,0,2\n").encode()
        if unit == ("m" if survey != "id" else None):
            assert parse_as_drilled_csv(raw, "a.csv").holes[0].collar == (10.0, 0.0, 2.0)
        else:
            with pytest.raises(PlanError, match=f"gives its unit as {unit}; {survey} "):
                parse_as_drilled_csv(raw, "a.csv")


UNIT_NAMES = {"m": "metres (m)", "mm": "millimetres (mm)"}


def test_an_as_drilled_surveys_column_given_twice_is_refused() -> None:
    """``x`` and ``collar_x`` both: which is the collar? (the last was taken, silently)."""
    with pytest.raises(PlanError, match="header 'collar_x' repeats column x"):
        parse_as_drilled_csv(b"id,x,collar_x,y,z\n1,10,11,0,2\n", "a.csv")


@given(
    st.lists(st.sampled_from([",", "."]), min_size=12, max_size=12), st.sampled_from([";", "\t"])
)
def test_a_semicolon_csv_writes_its_decimals_with_one_mark(marks: list[str], delim: str) -> None:
    """With ``;`` or tab a decimal comma is read, and so is a point; a file that writes both is
    refused at the first cell written with the other mark (in ``10,7`` a file's ``1.234`` may be
    1234), naming the hole, the column and the row; a file of one mark is read as written."""
    values = ["10.5", "1.25", "3.75", "15.5", "2.25", "3.5"] * 2
    cells = [v.replace(".", m) for v, m in zip(values, marks, strict=True)]
    text = delim.join(["id", "x1", "y1", "z1", "x2", "y2", "z2"]) + "\n"
    text += delim.join(["1", *cells[:6]]) + "\n" + delim.join(["2", *cells[6:]]) + "\n"
    names = ["x1", "y1", "z1", "x2", "y2", "z2"] * 2
    if len(set(marks)) == 1:
        plan = parse_plan_csv(text, "p.csv")
        assert plan.holes[1].collar == (10.5, 1.25, 3.75) and plan.holes[1].toe == (15.5, 2.25, 3.5)
        return
    k = next(i for i, m in enumerate(marks) if m != marks[0])
    with pytest.raises(PlanError) as exc:
        parse_plan_csv(text, "p.csv")
    first = str(exc.value).splitlines()[1]
    assert f"hole {k // 6 + 1}: {names[k]}: {cells[k]!r} (row {k // 6 + 2})" in first, first
    assert "one decimal mark per file expected" in first


def test_an_as_drilled_csv_writes_its_decimals_with_one_mark() -> None:
    text = "id;x;y;z\n1;10,5;1,25;3,75\n2;10.5;1,25;3,75\n"
    with pytest.raises(PlanError) as exc:
        parse_as_drilled_csv(text, "a.csv")
    assert (
        "hole 2: x: '10.5' (row 3) writes its decimals with a point, row 2 (x) with a comma"
        in str(exc.value)
    )
    assert parse_as_drilled_csv(text.replace("10.5", "10,5"), "a.csv").holes[1].collar[0] == 10.5


@pytest.mark.parametrize(
    ("name", "frame"),
    [("rig", "rig"), ("Rig", "rig"), ("RIG", "rig"), (" rig ", "rig"), ("\uff52\uff49\uff47", "rig"),
     ("SWEREF99 TM", "plan"), ("Trigonometric", "plan"), ("Local origin", "plan"), (None, "plan")],
)  # fmt: skip
def test_iredes_coordsysname_rig_in_any_case_is_the_rigs_frame(
    name: str | None, frame: str
) -> None:
    """A plan and an as-drilled survey: ``rig`` in any case is the rig's frame (``RIG`` was read
    as a site frame, and the registration moved the rig-frame holes); a site's name, or none,
    is a site frame."""
    from controller.plans.asdrilled import dump_as_drilled, load_as_drilled, parse_as_drilled_iredes

    said = "" if name is None else f"<IR:CoordSysName>{name}</IR:CoordSysName>"
    sub = (r"<IR:CoordSysName>[^<]*</IR:CoordSysName>", said)
    raw = _resigned(re.sub(*sub, _xml().decode()))
    assert parse_plan_iredes(raw, "x").frame == frame
    doc = load_as_drilled(PLANS / "traelen-as-drilled.json")
    raw = _resigned(re.sub(*sub, dump_as_drilled(doc, "iredes")))
    assert parse_as_drilled_iredes(raw, "d").frame == frame


@pytest.mark.parametrize(
    "name",
    ["rig frame", "RIG 2", "the rig", "rig_frame", "RigFrame", "rigframe", "RIG1", "drill_rig"],
)
def test_iredes_coordsysname_that_only_mentions_the_rig_is_refused_naming_it(name: str) -> None:
    from controller.plans.asdrilled import dump_as_drilled, load_as_drilled, parse_as_drilled_iredes

    sub = (
        r"<IR:CoordSysName>[^<]*</IR:CoordSysName>",
        f"<IR:CoordSysName>{name}</IR:CoordSysName>",
    )
    expected = f"Coordsystem/CoordSysName: {name!r}: 'rig' (the rig's frame) or a site frame's"
    [p] = _problems(parse_plan_iredes, _resigned(re.sub(*sub, _xml().decode())))
    assert p.startswith(expected), p
    raw = _resigned(
        re.sub(*sub, dump_as_drilled(load_as_drilled(PLANS / "traelen-as-drilled.json"), "iredes"))
    )
    [p] = _problems(parse_as_drilled_iredes, raw)
    assert p.startswith(expected), p


HEAD = "id,x1,y1,z1,x2,y2,z2"


@pytest.mark.parametrize("units", ["ft", "mm", "feet", "in"])
def test_a_csv_in_other_units_than_metres_is_refused_naming_the_line(units: str) -> None:
    """``# units: ft`` was read as metres (a 5 m hole 5 ft long, 3.3x too far), in plans and
    as-drilled surveys alike; metres however spelled are taken."""
    text = f"# units: {units}\n{HEAD}\na,1,0,2,5,0,2\n"
    expected = f"# units: {units!r}: coordinates are read in metres (m)"
    assert _problems(parse_plan_csv, text)[0].startswith(expected)
    drilled = f"# units: {units}\nid,x,y,z\na,1,0,2\n"
    assert _problems(parse_as_drilled_csv, drilled)[0].startswith(expected)
    for metres in ("m", "Metres", "meters"):
        assert parse_plan_csv(f"# units: {metres}\n{HEAD}\na,1,0,2,5,0,2\n").holes[0].id == "a"
    with pytest.raises(PlanError, match="given twice"):
        parse_plan_csv(f"# units: m\n# units: ft\n{HEAD}\na,1,0,2,5,0,2\n")
    for key in ("length unit", "unit(s)", "uom", "unit of measure", "coordinate units"):
        [p] = _problems(parse_plan_csv, f"# {key}: ft\n{HEAD}\na,1,0,2,5,0,2\n")
        assert p.startswith(f"# {key}: 'ft': coordinates are read in metres"), p
    assert parse_plan_csv(f"# community: Kiruna\n{HEAD}\na,1,0,2,5,0,2\n").holes[0].id == "a"


def test_a_header_that_gives_two_units_is_refused() -> None:
    [p] = _problems(parse_plan_csv, "id,x1 [m] [mm],y1,z1,x2,y2,z2\na,1,0,2,5,0,2\n")
    assert p == "column 2: header 'x1 [m] [mm]' gives 2 units; one expected", p


def test_a_length_or_depth_column_that_contradicts_the_collar_and_toe_is_refused() -> None:
    """The hole is 4 m from collar to toe: a depth of 4.0 (or 4.05, or the advance of a hole
    angled 10° out) is taken; 5.2 is not dropped but refused, naming hole, column and row."""
    ok = f"{HEAD},depth\na,1,0,2,5,0,2,4.0\nb,1,0,2,5,0.7,2,3.95\nc,1,0,2,5,0,2,\n"
    assert [h.id for h in parse_plan_csv(ok).holes] == ["a", "b", "c"]
    bad = f"{HEAD},Length [m]\na,1,0,2,5,0,2,4.0\nb,1,0,2,5,0,2,5.2\n"
    assert _problems(parse_plan_csv, bad) == [
        "hole b: Length [m]: 5.2 m, but the collar and toe are 4.000 m apart (row 3): the toe's "
        "coordinates are drilled; one of them is wrong"
    ]
    semi = "id;x1;y1;z1;x2;y2;z2;depth\na;1;0;2;5;0;2;4,0\nb;1;0;2;5;0;2;4,5\n"
    [p] = _problems(parse_plan_csv, semi)
    assert p.startswith("hole b: depth: 4.5 m, but the collar and toe are 4.000 m apart"), p


def test_a_diameter_in_metres_is_refused_naming_the_hole() -> None:
    doc = {"frame": "rig", "holes": [
        {"id": "a", "collar": [10, 0, 2], "toe": [15, 0, 2], "diameter_mm": 45},
        {"id": "b", "collar": [10, 1, 2], "toe": [15, 1, 2], "diameter_mm": 0.045},
    ]}  # fmt: skip
    assert _problems(parse_plan_json, json.dumps(doc)) == [
        "hole b: diameter_mm: 0.045 mm: a drill bit of 10 mm or more expected (in millimetres: "
        "a 45 mm bit is 45, not 0.045)"
    ]


def test_a_site_plan_whose_holes_drill_opposite_ways_is_refused() -> None:
    """Two holes drilling at each other: their mean direction is nothing, and the backward
    check had nothing to compare with; now the plan is refused for it. A face's holes, splayed
    up to 60° from their mean, are taken."""
    doc = {"frame": "plan", "holes": [
        {"id": "a", "collar": [0, 0, 2], "toe": [0, 5, 2]},
        {"id": "b", "collar": [1, 5, 2], "toe": [1, 0, 2]},
    ]}  # fmt: skip
    [p] = _problems(parse_plan_json, json.dumps(doc))
    assert p.startswith("holes: the holes do not drill one way: their unit axes add up to 0.00"), p
    doc["holes"][1] = {"id": "b", "collar": [1, 0, 2], "toe": [1 + 5 * 0.85, 5 * 0.5, 2]}
    assert len(parse_plan_json(json.dumps(doc)).holes) == 2
