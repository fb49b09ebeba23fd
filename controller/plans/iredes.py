"""IREDES drill plans (``DRPPlan``) and the XML plumbing shared with the quality log (``DRPQual``).

Element names as in ``controller/plans/README.md``: root ``DRPPlan`` in the default namespace
``http://www.iredes.org/xml/DrillRig`` with ``IR:`` = ``http://www.iredes.org/xml``; ``IR:GenHead``,
``IR:PlanId``, ``IR:PlanName``, ``DrillPosPlan/PositionData/Coordsystem`` (``IR:TMatrix`` of four
``IR:Col`` of ``IR:x, IR:y, IR:z, IR:w``), ``DrillPlan`` with ``NumberOfHoles`` and ``Hole``
elements (``HoleId``, ``HoleName``, ``StartPoint``/``EndPoint`` with ``IR:PointX/Y/Z``,
``TypeOfHole``, ``DrillBitDia``), and ``IR:GenTrailer/IR:ChkSum``: the CRC-32 (IEEE) of the file's
bytes with the checksum text set to ``0``, written in decimal (hexadecimal is accepted on read).

Axes: IREDES points are (northing, easting, elevation): public readers take ``PointX`` as northing
and ``PointY`` as easting. Our frames are right-handed x, y, z (in a site frame: x east, y north),
so ``PointX ↔ y`` and ``PointY ↔ x``. ``Coordsystem/IR:CoordSysName`` carries our frame (``rig``
in any case; any other name is a site's, :func:`frame_of`); a non-identity ``TMatrix`` is applied to the points on read.

Parsing uses defusedxml: DTDs, entities and external references are refused.
"""

from __future__ import annotations

import re
import unicodedata
import xml.etree.ElementTree as ET
import zlib
from datetime import UTC, datetime
from typing import Any

import defusedxml.ElementTree as SafeET
import numpy as np
from defusedxml import DefusedXmlException

from controller.errors import PlanError, Problem
from controller.plans.model import (
    MAX_FILE_BYTES,
    MAX_HOLES,
    HoleType,
    Plan,
    decimal_number,
    validate_plan_data,
)

IR_NS = "http://www.iredes.org/xml"
DR_NS = "http://www.iredes.org/xml/DrillRig"
IR_VERSION = "V 1.0"

_CHKSUM = re.compile(
    rb"(<(?:[A-Za-z_][\w.-]*:)?ChkSum\s*>)([^<]*)(</(?:[A-Za-z_][\w.-]*:)?ChkSum\s*>)"
)

_TYPE_FROM_IREDES = {
    "cut": HoleType.CUT,
    "burn": HoleType.CUT,
    "opening": HoleType.CUT,
    "stoping": HoleType.STOPING,
    "stope": HoleType.STOPING,
    "production": HoleType.STOPING,
    "easer": HoleType.STOPING,
    "helper": HoleType.STOPING,
    "contour": HoleType.CONTOUR,
    "perimeter": HoleType.CONTOUR,
    "roof": HoleType.CONTOUR,
    "wall": HoleType.CONTOUR,
    "lifter": HoleType.LIFTER,
    "floor": HoleType.LIFTER,
    "relief": HoleType.RELIEF,
    "reamer": HoleType.RELIEF,
    "empty": HoleType.RELIEF,
    "undefined": HoleType.UNDEFINED,
}


def crc32_of(raw: bytes) -> int:
    """IREDES checksum: CRC-32 of ``raw`` with the ``ChkSum`` text replaced by ``0``."""
    return zlib.crc32(_CHKSUM.sub(rb"\g<1>0\g<3>", raw, count=1)) & 0xFFFFFFFF


def checksum_readings(text: str) -> set[int]:
    """The values ``ChkSum`` text can mean: writers put the CRC-32 in decimal or in hex (with
    or without ``0x``), and hex text of only the digits 0–9 (``01A2…`` without letters) is also
    a decimal number, so such text has two readings and either may match."""
    body = text[2:] if text[:2].lower() == "0x" else text
    out: set[int] = set()
    if text.isdigit() and text.isascii():
        out.add(int(text, 10))
    if body and len(body) <= 8 and all(c in "0123456789abcdefABCDEF" for c in body):
        out.add(int(body, 16))
    return {v for v in out if v <= 0xFFFFFFFF}


def verify_checksum(raw: bytes, source: str) -> None:
    m = _CHKSUM.search(raw)
    if m is None:
        raise PlanError(
            source,
            [
                Problem(
                    None, "IR:ChkSum", "missing: an IREDES file ends with IR:GenTrailer/IR:ChkSum"
                )
            ],
        )
    text = m.group(2).decode("ascii", "replace").strip()
    want = crc32_of(raw)
    readings = checksum_readings(text)
    if not readings:
        raise PlanError(
            source,
            [Problem(None, "IR:ChkSum", f"not a CRC-32 value (decimal or hex): {text!r}")],
        )
    if want not in readings:
        raise PlanError(
            source,
            [
                Problem(
                    None,
                    "IR:ChkSum",
                    f"checksum mismatch: the file says {text}, its content gives {want}: the file was changed or damaged",
                )
            ],
        )


def parse_xml(raw: bytes | str, source: str, root_name: str) -> ET.Element:
    """Parse with defusedxml and check size, checksum and root element."""
    data = raw.encode("utf-8") if isinstance(raw, str) else raw
    if len(data) > MAX_FILE_BYTES:
        raise PlanError(
            source,
            [
                Problem(
                    None, "(file)", f"file is {len(data)} bytes; at most {MAX_FILE_BYTES} expected"
                )
            ],
        )
    try:
        root = SafeET.fromstring(data, forbid_dtd=True)
    except DefusedXmlException as exc:
        raise PlanError(
            source,
            [
                Problem(
                    None,
                    "(file)",
                    f"refused XML: {type(exc).__name__} (DTDs, entities and external references are not allowed)",
                )
            ],
        ) from None
    except ET.ParseError as exc:
        raise PlanError(source, [Problem(None, "(file)", f"not well-formed XML: {exc}")]) from None
    except (LookupError, ValueError) as exc:  # e.g. <?xml encoding="xTF-8"?>: an unknown codec
        raise PlanError(
            source, [Problem(None, "(file)", f"unreadable XML declaration: {exc}")]
        ) from None
    if local(root.tag) != root_name:
        raise PlanError(
            source,
            [
                Problem(
                    None,
                    "(document)",
                    f"root element is {local(root.tag)!r}; {root_name!r} expected",
                )
            ],
        )
    verify_checksum(data, source)
    return root


def local(tag: str) -> str:
    return tag.rsplit("}", 1)[-1]


class ElementError(ValueError):
    """An element that cannot be read one way: one the format has once given twice, or one
    holding elements where its text is expected (``<PointX>1.5<b/>9</PointX>``: 1.5, or 1.59?): what was meant is not known."""

    def __init__(self, parent: str, name: str, mixed: bool = False) -> None:
        super().__init__(parent, name, mixed)  # (all in args: it pickles, from a parser's worker)
        self.parent, self.name, self.mixed = parent, name, mixed

    def __str__(self) -> str:
        return f"{self.parent}/{self.name} {'holds elements' if self.mixed else 'given twice'}"

    def problem(self, hole: str | None = None) -> Problem:
        said = (
            "holds elements where its text is expected (which reading was meant is not known)"
            if self.mixed
            else "given twice; once expected (which one was meant is not known)"
        )
        return Problem(hole, f"{self.parent}/{self.name}", said)


def child(el: ET.Element, name: str) -> ET.Element | None:
    """The child with local name ``name`` (vendors differ in namespaces), or ``None``;
    :class:`ElementError` when there are two."""
    found = [c for c in el if local(c.tag) == name]
    if len(found) > 1:
        raise ElementError(local(el.tag), name)
    return found[0] if found else None


def children(el: ET.Element, name: str) -> list[ET.Element]:
    return [c for c in el if local(c.tag) == name]


def text_of(el: ET.Element | None, name: str) -> str | None:
    """The text of ``el``'s one child ``name`` (stripped), or ``None``;
    :class:`ElementError` when that child holds elements of its own."""
    c = child(el, name) if el is not None else None
    if c is not None and len(c):
        raise ElementError(local(el.tag) if el is not None else "", name, mixed=True)
    return c.text.strip() if c is not None and c.text is not None else None


def number_or_text(s: str | None) -> float | str | None:
    """A float if ``s`` parses as one, else the text (the model then reports it)."""
    if s is None:
        return None
    number = decimal_number(s)
    return s if number is None else number


def read_point(el: ET.Element | None, T: np.ndarray | None = None) -> list[Any] | None:
    """``[x, y, z]`` from ``IR:PointX/Y/Z`` (northing, easting, elevation); ``None`` if absent."""
    if el is None:
        return None
    n, e, z = (number_or_text(text_of(el, f"Point{a}")) for a in "XYZ")
    if T is not None and all(isinstance(v, float) for v in (n, e, z)):
        n, e, z = (T @ np.array([n, e, z, 1.0]))[:3].tolist()
    return [e, n, z]


def write_point(parent: ET.Element, name: str, p: tuple[float, float, float]) -> None:
    el = ET.SubElement(parent, f"{{{DR_NS}}}{name}")
    for tag, v in (("PointX", p[1]), ("PointY", p[0]), ("PointZ", p[2])):
        ET.SubElement(el, f"{{{IR_NS}}}{tag}").text = repr(float(v))


def gen_head(root: ET.Element) -> None:
    head = ET.SubElement(root, f"{{{IR_NS}}}GenHead")
    ET.SubElement(head, f"{{{IR_NS}}}FileCreateDate").text = _now()
    ET.SubElement(head, f"{{{IR_NS}}}IRversion", DownwCompat=IR_VERSION).text = IR_VERSION


def finish(root: ET.Element) -> str:
    """Add ``IR:GenTrailer`` with the checksum and serialise."""
    trailer = ET.SubElement(root, f"{{{IR_NS}}}GenTrailer")
    ET.SubElement(trailer, f"{{{IR_NS}}}FileCloseDate").text = _now()
    ET.SubElement(trailer, f"{{{IR_NS}}}ChkSum").text = "0"
    ET.register_namespace("IR", IR_NS)
    ET.register_namespace("", DR_NS)
    ET.indent(root)
    body = '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"
    raw = body.encode("utf-8")
    return _CHKSUM.sub(rb"\g<1>" + str(crc32_of(raw)).encode() + rb"\g<3>", raw, count=1).decode(
        "utf-8"
    )


def _now() -> str:
    return datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%S")


_WORDS = re.compile(r"[A-Z]+(?![a-z])|[A-Z]?[a-z]+|[0-9]+")
"""A name's words: split at anything not a letter or digit, at digits, and at camel case."""
_RIG_WORDS = frozenset({"rig", "rigframe", "rigcs", "rigcoords", "rigcoordinates", "rigsystem"})


def _names_the_rig(name: str) -> bool:
    """Whether a coordinate system's name has the rig in it as a word (``rig_frame``,
    ``RigFrame``, ``RIG1``, ``drill rig``, ``rigframe``), not inside another (``Origin``)."""
    return any(w.lower() in _RIG_WORDS for w in _WORDS.findall(name))


def frame_of(cs: ET.Element | None) -> tuple[str, Problem | None]:
    """Our frame from ``Coordsystem/IR:CoordSysName`` (read as NFKC: full-width letters are
    letters): ``rig``, in any case, is the rig's frame; a site's own name (``SWEREF99 TM``), or
    none, a site frame (``plan``). A name that has the rig in it but is not it (``rig frame``,
    ``RIG2``, ``drill_rig``) is a problem: which was meant is not known, and a rig-frame plan
    read as a site's would be moved by the registration."""
    try:
        name = text_of(cs, "CoordSysName")
    except ElementError as exc:
        return "plan", exc.problem()
    if name is not None:
        name = unicodedata.normalize("NFKC", name).strip()
    if name is not None and name.lower() == "rig":
        return "rig", None
    if name is not None and _names_the_rig(name):
        why = f"{name!r}: 'rig' (the rig's frame) or a site frame's own name expected"
        return "plan", Problem(None, "Coordsystem/CoordSysName", why)
    return "plan", None


def _coordsystem(root: ET.Element) -> ET.Element | None:
    """``DrillPosPlan/PositionData/Coordsystem``, or ``None``."""
    el: ET.Element | None = root
    for name in ("DrillPosPlan", "PositionData", "Coordsystem"):
        el = child(el, name) if el is not None else None
    return el


RIGID_MOVE_M = 0.001
"""A TMatrix is taken as rigid when its 3×3 part, against the nearest rotation (det +1), moves
no hole's point of the file by more than 1 mm: a rotation written to 4 decimals (5e-5 off
orthonormal) moves a point 20 m out by 1 mm; the effect on the plan's own points, not the
matrix's digits, is what matters (site coordinates reach 10⁵–10⁶ m)."""


def _tmatrix(
    cs: ET.Element | None, points_ne_z: np.ndarray
) -> tuple[np.ndarray | None, Problem | None]:
    """The ``IR:TMatrix`` (column-major), ``None`` without one or for the identity; or the
    problem: not four ``IR:Col`` of finite ``IR:x, y, z, w``, or not a rigid transform of the
    file's points (``points_ne_z``, n×3, as written): a mirror, a scale or a shear would move
    every hole, and ignored, its translation would be lost."""
    tm = child(cs, "TMatrix") if cs is not None else None
    if tm is None:
        return None, None
    cols = children(tm, "Col")
    numbers = [[decimal_number(text_of(c, a) or "") for a in "xyzw"] for c in cols]
    T = np.array(numbers, dtype=np.float64).T  # a number not written as one: NaN
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        return None, Problem(
            None, "IR:TMatrix", "four IR:Col of finite IR:x, IR:y, IR:z and IR:w expected"
        )
    R = T[:3, :3]
    u, _, vt = np.linalg.svd(R)
    nearest = u @ vt  # the nearest orthonormal matrix (det ±1)
    moved_m = float(np.abs(points_ne_z @ (R - nearest).T).max(initial=0.0))
    last_row_ok = np.allclose(T[3], [0.0, 0.0, 0.0, 1.0], atol=1e-9)
    if np.linalg.det(nearest) < 0 or not last_row_ok or moved_m > RIGID_MOVE_M:
        why = (
            "a mirror (det −1)"
            if np.linalg.det(nearest) < 0
            else "its last row is not 0 0 0 1"
            if not last_row_ok
            else f"it moves a hole's point {moved_m * 1000:.1f} mm off the nearest rotation's "
            f"place (a scale or a shear; at most {RIGID_MOVE_M * 1000:.0f} mm taken)"
        )
        return None, Problem(
            None,
            "IR:TMatrix",
            f"not a rigid transform (a rotation, det +1, and a translation): {why}",
        )
    return (None if np.allclose(T, np.eye(4)) else T), None


def _points_as_written(hole_els: list[ET.Element]) -> np.ndarray:
    """Every start and end point of the holes that is three numbers, as (northing, easting,
    elevation): what a TMatrix is applied to."""
    out = []
    for h in hole_els:
        for name in ("StartPoint", "EndPoint"):
            try:
                p = read_point(child(h, name))
            except ElementError:
                continue  # the hole's own problem, said with it
            if p is not None and all(isinstance(v, float) for v in p):
                e, n, z = p
                out.append((n, e, z))
    return np.array(out, dtype=np.float64).reshape(-1, 3)


def parse_plan_iredes(raw: bytes | str, source: str = "<plan.xml>") -> Plan:
    """Read an IREDES ``DRPPlan``; checksum, shape and geometry errors as :class:`PlanError`."""
    root = parse_xml(raw, source, "DRPPlan")
    try:
        return _plan_from(root, source)
    except ElementError as exc:  # any element read once, anywhere but in a hole
        raise PlanError(source, [exc.problem()]) from None


def _plan_from(root: ET.Element, source: str) -> Plan:
    plan_el = child(root, "DrillPlan")
    if plan_el is None:
        raise PlanError(source, [Problem(None, "DrillPlan", "missing")])
    hole_els = children(plan_el, "Hole")
    if len(hole_els) > MAX_HOLES:
        raise PlanError(
            source,
            [Problem(None, "holes", f"too many holes ({len(hole_els)}; at most {MAX_HOLES})")],
        )
    problems = []
    declared = text_of(plan_el, "NumberOfHoles")
    if declared is not None and declared != str(len(hole_els)):
        problems.append(
            Problem(
                None,
                "NumberOfHoles",
                f"says {declared} but the file has {len(hole_els)} Hole elements",
            )
        )
    cs = _coordsystem(root)
    T, bad_T = _tmatrix(cs, _points_as_written(hole_els))
    if bad_T is not None:
        problems.append(bad_T)
    frame, bad_frame = frame_of(cs)
    if bad_frame is not None:
        problems.append(bad_frame)
    holes = []
    for n, h in enumerate(hole_els, start=1):
        try:
            d, kind = _hole(h, T), text_of(h, "TypeOfHole")
        except ElementError as exc:
            problems.append(exc.problem(hole_id(h, n)))
            continue
        if kind and kind.lower() not in _TYPE_FROM_IREDES:
            known = ", ".join(sorted(_TYPE_FROM_IREDES))
            problems.append(
                Problem(hole_id(h, n), "TypeOfHole", f"{kind!r} is no hole type; one of {known}")
            )
        elif kind:
            d["type"] = _TYPE_FROM_IREDES[kind.lower()].value
        holes.append({k: v for k, v in d.items() if v is not None})
    if problems:
        raise PlanError(source, problems)
    data = {"name": text_of(root, "PlanName") or "", "frame": frame, "holes": holes}
    return validate_plan_data(data, source)


def _hole(h: ET.Element, T: np.ndarray | None) -> dict[str, Any]:
    d: dict[str, Any] = {
        "id": text_of(h, "HoleId"),
        "collar": read_point(child(h, "StartPoint"), T),
        "toe": read_point(child(h, "EndPoint"), T),
    }
    name = text_of(h, "HoleName")
    if name:
        d["name"] = name
    dia = text_of(h, "DrillBitDia")
    if dia:
        d["diameter_mm"] = number_or_text(dia)
    return d


def hole_id(h: ET.Element, n: int) -> str:
    """The hole's id where it has one it gives once, else its place in the file."""
    ids = [c for c in h if local(c.tag) == "HoleId"]
    return (ids[0].text or "").strip() if len(ids) == 1 and ids[0].text else f"#{n}"


def dump_plan_iredes(plan: Plan, plan_id: str | None = None) -> str:
    """The plan as an IREDES ``DRPPlan`` with a valid checksum."""
    root = ET.Element(f"{{{DR_NS}}}DRPPlan", IRVersion=IR_VERSION, IRDownwCompat=IR_VERSION)
    gen_head(root)
    ET.SubElement(root, f"{{{IR_NS}}}PlanId").text = plan_id or (plan.name or "plan")[:64]
    ET.SubElement(root, f"{{{IR_NS}}}PlanName").text = plan.name
    pos = ET.SubElement(
        ET.SubElement(
            root, f"{{{DR_NS}}}DrillPosPlan", IRVersion=IR_VERSION, IRDownwCompat=IR_VERSION
        ),
        f"{{{DR_NS}}}PositionData",
    )
    cs = ET.SubElement(pos, f"{{{DR_NS}}}Coordsystem")
    ET.SubElement(cs, f"{{{IR_NS}}}CoordSysName").text = plan.frame
    tm = ET.SubElement(cs, f"{{{IR_NS}}}TMatrix")
    for c in range(4):
        col = ET.SubElement(tm, f"{{{IR_NS}}}Col")
        for r, a in enumerate("xyzw"):
            ET.SubElement(col, f"{{{IR_NS}}}{a}").text = "1" if r == c else "0"
    ET.SubElement(cs, f"{{{IR_NS}}}CsysType").text = "L"
    dp = ET.SubElement(root, f"{{{DR_NS}}}DrillPlan")
    ET.SubElement(dp, f"{{{DR_NS}}}NumberOfHoles").text = str(len(plan.holes))
    for h in plan.holes:
        el = ET.SubElement(dp, f"{{{DR_NS}}}Hole")
        ET.SubElement(el, f"{{{DR_NS}}}HoleId").text = h.id
        if h.name is not None:
            ET.SubElement(el, f"{{{DR_NS}}}HoleName").text = h.name
        write_point(el, "StartPoint", h.collar)
        write_point(el, "EndPoint", h.toe)
        ET.SubElement(el, f"{{{DR_NS}}}TypeOfHole").text = h.type.value.capitalize()
        if h.diameter_mm is not None:
            ET.SubElement(el, f"{{{DR_NS}}}DrillBitDia").text = repr(h.diameter_mm)
    return finish(root)
