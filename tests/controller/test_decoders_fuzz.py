"""Every decoder of outside input (plans in each format, surveys, as-drilled surveys, the rig
link's messages), fed raw bytes and documents shaped like real ones with numeric literals at the
edges of what Python parses: only the project's input error may escape, and what is accepted
holds finite numbers."""

from __future__ import annotations

import contextlib
import math
import struct
from collections.abc import Callable
from typing import Any

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from controller import wire
from controller.errors import InputError, JumboError
from controller.facescan import MAX_COORDINATE_M, parse_scan
from controller.plans import parse_plan
from controller.plans.asdrilled import (
    parse_as_drilled_csv,
    parse_as_drilled_iredes,
    parse_as_drilled_json,
)
from controller.plans.iredes import crc32_of
from controller.survey import parse_survey
from server.offload import face_scan_upload

EDGE_NUMBERS = [
    "1" * 4301,  # past int()'s digit limit
    "-" + "9" * 5000,
    "1" * 400 + ".5",
    "1e400",
    "-1e400",
    "1e-400",
    "1E+999999999999999999",
    "1.7976931348623157e308",
    "4.9e-324",
    "-0",
    "-0.0",
    "0e0",
    "NaN",
    "Infinity",
    "-Infinity",
    "nan",
    "inf",
    "0x10",
    "1_000",
    "١٢",  # Arabic-Indic digits: float() takes them
    "",
    "12",
]
number = st.sampled_from(EDGE_NUMBERS) | st.floats().map(repr) | st.integers().map(str)


def _fill(template: str, values: list[str]) -> bytes:
    """Each ``@`` of ``template`` replaced by the next value."""
    parts = template.split("@")
    assert len(parts) == len(values) + 1
    return "".join(p + v for p, v in zip(parts, [*values, ""], strict=True)).encode()


def _plan_json(n: list[str]) -> bytes:
    return _fill('{"frame":"rig","holes":[{"id":@,"collar":[@,@,@],"toe":[@,@,@]}]}', n)


def _plan_csv(n: list[str]) -> bytes:
    return ("id,collar_x,collar_y,collar_z,toe_x,toe_y,toe_z\n" + ",".join(n) + "\n").encode()


def _plan_xml(n: list[str]) -> bytes:
    raw = _fill(
        '<?xml version="1.0"?><DRPPlan xmlns="http://www.iredes.org/xml/DrillRig" '
        'xmlns:IR="http://www.iredes.org/xml"><DrillPlan><Hole><HoleId>@</HoleId>'
        "<StartPoint><IR:PointX>@</IR:PointX><IR:PointY>@</IR:PointY>"
        "<IR:PointZ>@</IR:PointZ></StartPoint><EndPoint><IR:PointX>@</IR:PointX>"
        "<IR:PointY>@</IR:PointY><IR:PointZ>@</IR:PointZ></EndPoint></Hole></DrillPlan>"
        "<IR:GenTrailer><IR:ChkSum>0</IR:ChkSum></IR:GenTrailer></DRPPlan>",
        n,
    )
    return raw.replace(b"<IR:ChkSum>0<", b"<IR:ChkSum>%d<" % crc32_of(raw))  # a valid file


def _survey_json(n: list[str]) -> bytes:
    rig = '{"name":"R#","scan":[@,@,1]}'
    face = '{"name":"F#","plan":[@,1,1],"scan":[@,2,2]}'
    template = (
        '{"version":1,"sigma_m":@,"rig_targets":['
        + ",".join(rig.replace("#", str(i)) for i in range(3))
        + '],"face_targets":['
        + ",".join(face.replace("#", str(i)) for i in range(3))
        + "]}"
    )
    return _fill(template, [n[0], *n[1:7], *n[1:7]][:13])


SHAPED: list[Callable[[list[str]], bytes]] = [_plan_json, _plan_csv, _plan_xml, _survey_json]
documents = st.binary(max_size=600) | st.builds(
    lambda shape, n: shape(n), st.sampled_from(SHAPED), st.lists(number, min_size=7, max_size=7)
)


def _finite(x: Any) -> bool:
    """Every float in a decoded document is finite."""
    if isinstance(x, float):
        return math.isfinite(x)
    if isinstance(x, dict):
        return all(_finite(v) for v in x.values())
    if isinstance(x, list | tuple):
        return all(_finite(v) for v in x)
    return True


DECODERS: dict[str, Callable[[bytes], Any]] = {
    "plan (guessed)": lambda raw: parse_plan(raw, "f"),
    "plan json": lambda raw: parse_plan(raw, "f.json", "json"),
    "plan csv": lambda raw: parse_plan(raw, "f.csv", "csv"),
    "plan iredes": lambda raw: parse_plan(raw, "f.xml", "iredes"),
    "survey": lambda raw: parse_survey(raw, "s.json"),
    "as-drilled json": lambda raw: parse_as_drilled_json(raw, "a.json"),
    "as-drilled csv": lambda raw: parse_as_drilled_csv(raw, "a.csv"),
    "as-drilled iredes": lambda raw: parse_as_drilled_iredes(raw, "a.xml"),
}


@given(documents)
def test_only_the_input_error_escapes_a_decoder(raw: bytes) -> None:
    for name, decode in DECODERS.items():
        try:
            doc = decode(raw)
        except InputError as exc:
            assert str(exc), name  # it says something
            continue
        assert _finite(doc.model_dump()), (name, raw[:200])


@given(documents, st.sampled_from(sorted(wire.COMMANDS)))
def test_only_the_schema_error_escapes_a_rig_message(raw: bytes, verb: str) -> None:
    for model in (wire.COMMANDS[verb], wire.State, wire.Event, wire.Heartbeat):
        with contextlib.suppress(wire.SchemaError):
            wire.parse(model, raw)


PLY_TYPES = ["float", "double", "uchar", "int", "float32", "list uchar int", "bogus", ""]
ply_documents = st.builds(
    lambda fmt, count, props, body: (
        (
            f"ply\nformat {fmt} 1.0\nelement vertex {count}\n"
            + "".join(f"property {t} {n}\n" for t, n in props)
            + "end_header\n"
        ).encode()
        + body
    ),
    st.sampled_from(["ascii", "binary_little_endian", "binary_big_endian", "bogus"]),
    st.sampled_from(EDGE_NUMBERS) | st.integers(-5, 10**12).map(str),
    st.lists(
        st.tuples(st.sampled_from(PLY_TYPES), st.sampled_from(["x", "y", "z", "w"])), max_size=5
    ),
    st.binary(max_size=300) | st.lists(number, max_size=12).map(lambda n: " ".join(n).encode()),
)


HOLE_AXES = [
    ("1", (0.0, 0.0, 0.0), (4.0, 0.0, 0.0)),
    ("2", (1e7, -1e7, 1.0), (1e7, -1e7, 5.0)),
    ("3", (1e300, 0.0, 0.0), (1e300, 0.0, 4.0)),
]
"""Holes for the upload's estimate: at the scan's origin, at the edge of reach, beyond it (a
plan in a site's frame may hold any finite number; no scan answers there)."""
SCANNER_TO_RIG = [[0.0, -1.0, 0.0, 11.0], [1.0, 0.0, 0.0, 0.5], [0.0, 0.0, 1.0, 2.0], [0, 0, 0, 1]]


def _a_binary_ply(values: list[float]) -> bytes:
    head = f"ply\nformat binary_little_endian 1.0\nelement vertex {len(values) // 3}\n"
    head += "property double x\nproperty double y\nproperty double z\nend_header\n"
    return head.encode() + struct.pack(f"<{len(values) // 3 * 3}d", *values[: len(values) // 3 * 3])


binary_plys = st.lists(
    st.floats(allow_nan=False, allow_infinity=False)
    | st.sampled_from([1e308, -1e308, 1.7976931348623157e308, 1e154, 1e7, 9999999.9, 1e-300]),
    min_size=3,
    max_size=60,
).map(_a_binary_ply)


@given(ply_documents | binary_plys | st.binary(max_size=400).map(lambda b: b"ply\n" + b))
def test_only_the_input_error_escapes_the_face_scan_decoder(raw: bytes) -> None:
    """A face scan's upload, shaped like PLY or not, its doubles anywhere (1e308 included): a
    refusal naming the file, or finite points within reach, and the whole upload (the estimate
    at each hole, in the rig's frame or the scanner's; a hole beyond reach has none) refuses or
    answers, never fails."""
    try:
        points = parse_scan(raw, "scan.ply")
    except JumboError as exc:
        assert str(exc).startswith("scan.ply: ")
        return
    assert points.ndim == 2 and points.shape[1] == 3 and math.isfinite(float(points.sum()))
    assert float(np.abs(points).max()) <= MAX_COORDINATE_M
    for frame in (None, SCANNER_TO_RIG):
        try:
            n, fields = face_scan_upload(raw, "scan.ply", frame, HOLE_AXES)
        except InputError as exc:
            assert "scan.ply" in str(exc)
            continue
        assert n == len(points) and set(fields) == {"1", "2", "3"}
        assert fields["3"]["rock_along_m"] is None
        for f in fields.values():
            assert f["rock_along_m"] is None or math.isfinite(f["rock_along_m"])


def test_a_5000_digit_integer_is_a_clear_error_in_every_json_decoder() -> None:
    raw = _plan_json(["1" * 5000, "0", "0", "0", "1", "0", "0"])
    for name in ("plan (guessed)", "plan json", "survey", "as-drilled json"):
        try:
            DECODERS[name](raw)
        except InputError as exc:
            assert "number" in str(exc), (name, str(exc))
        else:
            raise AssertionError(f"{name} accepted a 5000-digit integer")


def _scan_bytes(points: np.ndarray) -> bytes:
    return _a_binary_ply([float(v) for v in points.ravel()])


def test_a_scan_in_a_map_frame_is_taken_and_one_the_transform_carries_off_is_refused() -> None:
    """A scanner that exports in a map's frame (UTM: 500 km east, 6600 km north) is within reach
    and brought to the rig's frame; a transform that puts the points beyond reach is refused
    naming the file and the frame, not failed."""
    g = np.arange(-0.6, 0.6, 0.025)
    yy, zz = np.meshgrid(g, g)
    face_rig = np.column_stack([np.full(yy.size, 11.0), 0.5 + yy.ravel(), 2.0 + zz.ravel()])
    utm = np.array([500_000.0, 6_600_000.0, 100.0])
    raw = _scan_bytes(face_rig + utm)  # the scanner's frame: the rig's, shifted onto the map
    to_rig = [[1.0, 0, 0, -utm[0]], [0, 1.0, 0, -utm[1]], [0, 0, 1.0, -utm[2]], [0, 0, 0, 1]]
    n, fields = face_scan_upload(
        raw, "scan.ply", to_rig, [("1", (10.9, 0.5, 2.0), (15.0, 0.5, 2.0))]
    )
    assert n == len(face_rig)
    assert fields["1"]["rock_along_m"] is not None and abs(fields["1"]["rock_along_m"] - 0.1) < 0.01
    off = [[1.0, 0, 0, 2e7], [0, 1.0, 0, 0], [0, 0, 1.0, 0], [0, 0, 0, 1]]
    try:
        face_scan_upload(raw, "scan.ply", off, [("1", (10.9, 0.5, 2.0), (15.0, 0.5, 2.0))])
    except InputError as exc:
        assert "scan.ply in the rig's frame" in str(exc), str(exc)
    else:
        raise AssertionError("a scan carried beyond reach by its transform was taken")
