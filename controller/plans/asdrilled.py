"""As-drilled surveys: where each hole was really collared (and, when known, where it ends).

Read from JSON (``"kind": "as-drilled"``, holes with ``id``, ``collar`` and optional ``toe`` and
``toe_source``), CSV (``id,x,y,z`` as in the paper's Table 4, optional ``x2,y2,z2`` and
``toe_source``; derived ``dx,dy,dz,e`` columns are ignored) or an IREDES quality log (``DRPQual``
with ``HoleQualityData/Hole``: ``HoleId``, ``StartPoint``, ``EndPoint``). A toe is ``measured`` (a
scan of the hole, or the rig's own log) or ``nominal`` (computed from a collar, a length and
angles): the report says which.
"""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from controller.errors import PlanError, Problem
from controller.plans import csvfmt, iredes
from controller.plans.jsonfmt import decode_json
from controller.plans.model import (
    MAX_HOLES,
    Point3,
    Version,
    duplicate_id_problems,
    far_from_rig_problems,
    validate_holes_document,
)
from controller.text import VisibleId

ToeSource = Literal["measured", "nominal"]


class DrilledHole(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    id: VisibleId = Field(min_length=1, max_length=64)
    collar: Point3
    toe: Point3 | None = None
    toe_source: ToeSource | None = None

    @field_validator("id", mode="before")
    @classmethod
    def _id_from_int(cls, v: Any) -> Any:
        return str(v) if isinstance(v, int) and not isinstance(v, bool) else v

    @model_validator(mode="before")
    @classmethod
    def _toe_is_measured_unless_said(cls, data: Any) -> Any:
        if (
            isinstance(data, dict)
            and data.get("toe") is not None
            and data.get("toe_source") is None
        ):
            return data | {"toe_source": "measured"}
        return data

    @model_validator(mode="after")
    def _toe_source_needs_a_toe(self) -> DrilledHole:
        if self.toe is None and self.toe_source is not None:
            raise ValueError("toe_source given without a toe")
        return self


class AsDrilled(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    version: Version = 1
    kind: Literal["as-drilled"] = "as-drilled"
    name: str = Field(default="", max_length=200)
    frame: Literal["rig", "plan"] = "rig"
    holes: tuple[DrilledHole, ...] = Field(min_length=1, max_length=MAX_HOLES)

    def by_id(self) -> dict[str, DrilledHole]:
        return {h.id: h for h in self.holes}


def _problems(doc: AsDrilled) -> list[Problem]:
    out = duplicate_id_problems([h.id for h in doc.holes])
    if doc.frame == "rig":
        for h in doc.holes:
            out += far_from_rig_problems(h.id, {"collar": h.collar, "toe": h.toe})
    return out


def validate_as_drilled(data: Any, source: str) -> AsDrilled:
    return validate_holes_document(AsDrilled, data, source, _problems)


def parse_as_drilled_json(raw: bytes, source: str) -> AsDrilled:
    return validate_as_drilled(decode_json(raw, source), source)


_CSV_COLUMNS = {
    "id": csvfmt.ALIASES["id"],
    "x": ("x", "x1", "collarx", "startx", "xs"),
    "y": ("y", "y1", "collary", "starty", "ys"),
    "z": ("z", "z1", "collarz", "startz", "zs"),
    "x2": csvfmt.ALIASES["x2"],
    "y2": csvfmt.ALIASES["y2"],
    "z2": csvfmt.ALIASES["z2"],
    "toe_source": ("toesource", "toe"),
}
_CSV_LOOKUP = {alias: col for col, aliases in _CSV_COLUMNS.items() for alias in aliases}
_CSV_UNITS = {c: "m" for c in ("x", "y", "z", "x2", "y2", "z2")}


def parse_as_drilled_csv(raw: bytes, source: str) -> AsDrilled:
    text = csvfmt.decode_text(raw, source)
    meta, header, rows, delim = csvfmt.read_table(text, source, "id,x,y,z")
    if len(rows) > MAX_HOLES:
        raise PlanError(
            source, [Problem(None, "holes", f"too many holes ({len(rows)}; at most {MAX_HOLES})")]
        )
    where: dict[str, int] = {}
    problems = []
    for i, h in enumerate(header):
        key = csvfmt.header_key(h)
        col = _CSV_LOOKUP.get(key)
        if col is None:
            if key in csvfmt.IGNORED_COLUMNS or key in ("name", "type"):
                continue
            problems.append(
                Problem(
                    None,
                    f"column {i + 1}",
                    f"unknown header {h.strip()!r}; expected id,x,y,z[,x2,y2,z2,toe_source]",
                )
            )
        elif col in where:
            problems.append(
                Problem(None, f"column {i + 1}", f"header {h.strip()!r} repeats column {col}")
            )
        else:
            where[col] = i
            why = csvfmt.unit_problem(h, col, _CSV_UNITS.get(col))
            if why:
                problems.append(Problem(None, f"column {i + 1}", why))
    missing = [c for c in ("id", "x", "y", "z") if c not in where]
    if missing:
        problems.append(Problem(None, "(header)", f"missing column(s) {', '.join(missing)}"))
    if problems:
        raise PlanError(source, problems)
    holes = []
    marks = csvfmt.DecimalMarks(delim != ",")
    for r, row in enumerate(rows, start=2):
        label = (
            row[where["id"]].strip()
            if where["id"] < len(row) and row[where["id"]].strip()
            else f"row {r}"
        )
        if len(row) != len(header):
            problems.append(
                Problem(label, f"row {r}", f"has {len(row)} cells; the header has {len(header)}")
            )
            continue
        pts: dict[str, list[float] | None] = {}
        for name, cols in (("collar", ("x", "y", "z")), ("toe", ("x2", "y2", "z2"))):
            if name == "toe" and not any(c in where and row[where[c]].strip() for c in cols):
                pts[name] = None
                continue
            vals = []
            for c in cols:
                cell = row[where[c]] if c in where else ""
                v = csvfmt.parse_number(cell, delim != ",")
                mixed = marks.problem(label, c, cell, r)
                if v is None or mixed is not None:
                    problems.append(
                        mixed or Problem(label, c, f"not a number: {cell.strip()!r} (row {r})")
                    )
                vals.append(v)
            pts[name] = vals  # type: ignore[assignment]
        hole: dict[str, Any] = {"id": row[where["id"]].strip(), "collar": pts["collar"]}
        if pts["toe"] is not None:
            hole["toe"] = pts["toe"]
        if "toe_source" in where and row[where["toe_source"]].strip():
            hole["toe_source"] = row[where["toe_source"]].strip().lower()
        holes.append(hole)
    if problems:
        raise PlanError(source, problems)
    data: dict[str, Any] = {"holes": holes}
    data.update({k: meta[k] for k in ("name", "frame") if k in meta})
    return validate_as_drilled(data, source)


def parse_as_drilled_iredes(raw: bytes, source: str) -> AsDrilled:
    root = iredes.parse_xml(raw, source, "DRPQual")
    try:
        return _as_drilled_from(root, source)
    except iredes.ElementError as exc:
        raise PlanError(source, [exc.problem()]) from None


def _as_drilled_from(root: Any, source: str) -> AsDrilled:
    qd = iredes.child(root, "HoleQualityData")
    if qd is None:
        raise PlanError(source, [Problem(None, "HoleQualityData", "missing")])
    holes, problems = [], []
    for n, h in enumerate(iredes.children(qd, "Hole"), start=1):
        try:
            d: dict[str, Any] = {
                "id": iredes.text_of(h, "HoleId"),
                "collar": iredes.read_point(iredes.child(h, "StartPoint")),
            }
            toe = iredes.read_point(iredes.child(h, "EndPoint"))
        except iredes.ElementError as exc:
            problems.append(exc.problem(iredes.hole_id(h, n)))
            continue
        if toe is not None:
            d["toe"] = toe
        holes.append({k: v for k, v in d.items() if v is not None})
    frame, bad_frame = iredes.frame_of(iredes.child(root, "Coordsystem"))
    if bad_frame is not None:
        problems.append(bad_frame)
    if problems:
        raise PlanError(source, problems)
    return validate_as_drilled(
        {"name": iredes.text_of(root, "PlanName") or "", "frame": frame, "holes": holes}, source
    )


def load_as_drilled(path: str | Path) -> AsDrilled:
    """Read an as-drilled survey by extension (``.json``, ``.csv``, ``.xml``) or content."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise PlanError(str(p), [Problem(None, "(file)", f"cannot read: {exc.strerror}")]) from None
    ext = p.suffix.lower()
    head = raw.lstrip()[:1]
    if ext == ".xml" or (ext not in (".json", ".csv") and head == b"<"):
        return parse_as_drilled_iredes(raw, str(p))
    if ext == ".json" or (ext != ".csv" and head == b"{"):
        return parse_as_drilled_json(raw, str(p))
    return parse_as_drilled_csv(raw, str(p))


def dump_as_drilled_json(doc: AsDrilled) -> str:
    return (
        json.dumps(doc.model_dump(mode="json", exclude_none=True), indent=2, ensure_ascii=False)
        + "\n"
    )


def quality_log_iredes(
    plan_id: str,
    plan_name: str,
    frame: str,
    holes: list[tuple[str, tuple[float, float, float], tuple[float, float, float] | None]],
) -> str:
    """An IREDES ``DRPQual`` quality log: per drilled hole its id, collar, end point and sequence."""
    NS, IR = iredes.DR_NS, iredes.IR_NS
    root = ET.Element(
        f"{{{NS}}}DRPQual", IRVersion=iredes.IR_VERSION, IRDownwCompat=iredes.IR_VERSION
    )
    iredes.gen_head(root)
    ET.SubElement(root, f"{{{IR}}}PlanId").text = plan_id
    ET.SubElement(root, f"{{{IR}}}PlanName").text = plan_name
    # Our frame, as in DRPPlan's Coordsystem; readers that do not know it skip it.
    ET.SubElement(ET.SubElement(root, f"{{{NS}}}Coordsystem"), f"{{{IR}}}CoordSysName").text = frame
    qd = ET.SubElement(root, f"{{{NS}}}HoleQualityData")
    for seq, (hid, collar, toe) in enumerate(holes, start=1):
        el = ET.SubElement(qd, f"{{{NS}}}Hole")
        ET.SubElement(el, f"{{{NS}}}HoleId").text = hid
        iredes.write_point(el, "StartPoint", collar)
        if toe is not None:
            iredes.write_point(el, "EndPoint", toe)
        ET.SubElement(el, f"{{{NS}}}DrillSeq").text = str(seq)
        ET.SubElement(el, f"{{{NS}}}Hstatus").text = "Drilled"
    return iredes.finish(root)


def collars(doc: AsDrilled) -> np.ndarray:
    return np.array([h.collar for h in doc.holes], dtype=np.float64).reshape(-1, 3)


def dump_as_drilled_csv(doc: AsDrilled) -> str:
    """``id,x,y,z,x2,y2,z2,toe_source`` (Table 4's columns plus the toe); :func:`parse_as_drilled_csv` reads it."""
    lines = [f"# name: {doc.name}", f"# frame: {doc.frame}", "id,x,y,z,x2,y2,z2,toe_source"]
    for h in doc.holes:
        toe = [repr(c) for c in h.toe] if h.toe is not None else ["", "", ""]
        lines.append(",".join([h.id, *(repr(c) for c in h.collar), *toe, h.toe_source or ""]))
    return "\n".join(lines) + "\n"


def dump_as_drilled(doc: AsDrilled, fmt: str) -> str:
    """As-drilled survey as ``json``, ``csv`` or ``iredes`` (a ``DRPQual`` quality log)."""
    if fmt == "csv":
        return dump_as_drilled_csv(doc)
    if fmt == "iredes":
        holes = [(h.id, h.collar, h.toe) for h in doc.holes]
        return quality_log_iredes((doc.name or "as-drilled")[:64], doc.name, doc.frame, holes)
    return dump_as_drilled_json(doc)
