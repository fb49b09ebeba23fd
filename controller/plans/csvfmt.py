"""Drill plans as CSV: one header row, then one hole per row, as in the paper's Tables 2–3.

    # name: Trælen mine
    # frame: rig
    id,x1,y1,z1,x2,y2,z2,type,diameter_mm
    1,10.695,1.963,3.158,15.776,2.251,3.423,cut,45

``x1..z1`` is the collar, ``x2..z2`` the toe, metres. Optional columns: ``name``, ``type``,
``diameter_mm``. Leading ``# key: value`` lines carry the plan's ``name`` and ``frame`` (default
``rig``; a ``# units:`` line other than metres is refused). Headers are matched case- and punctuation-insensitively with common aliases
(``hole``/``hole_id`` for ``id``, ``collar_x``/``start_x``/``xs`` for ``x1``, ``toe_x``/
``end_x``/``xe`` for ``x2``, ``dia``/``bit_diameter`` for ``diameter_mm``, …). Delimiter ``,``,
``;`` or tab; with ``;`` or tab a decimal comma is accepted.
"""

from __future__ import annotations

import csv
import io
import re
from typing import Any

from controller.errors import PlanError, Problem
from controller.plans.model import (
    MAX_FILE_BYTES,
    MAX_HOLES,
    Plan,
    decimal_number,
    validate_plan_data,
)

COLUMNS = ("id", "name", "type", "x1", "y1", "z1", "x2", "y2", "z2", "diameter_mm")
_NUMERIC = ("x1", "y1", "z1", "x2", "y2", "z2", "diameter_mm")
_REQUIRED = ("id", "x1", "y1", "z1", "x2", "y2", "z2")

ALIASES: dict[str, tuple[str, ...]] = {
    "id": ("id", "hole", "holeid", "holeno", "holenr", "holenumber", "no", "nr", "i", "#"),
    "name": ("name", "holename", "label"),
    "type": ("type", "holetype", "typeofhole", "kind"),
    "diameter_mm": (
        "diametermm",
        "diameter",
        "dia",
        "bitdiameter",
        "bitdiametermm",
        "drillbitdia",
        "bitdia",
    ),
}
for _axis in "xyz":
    ALIASES[f"{_axis}1"] = (
        f"{_axis}1",
        f"collar{_axis}",
        f"start{_axis}",
        f"{_axis}s",
        f"{_axis}start",
        f"{_axis}collar",
        f"entry{_axis}",
        f"{_axis}entry",
    )
    ALIASES[f"{_axis}2"] = (
        f"{_axis}2",
        f"toe{_axis}",
        f"end{_axis}",
        f"{_axis}e",
        f"{_axis}end",
        f"{_axis}toe",
        f"{_axis}bottom",
    )
_HEADER_TO_COLUMN = {alias: col for col, aliases in ALIASES.items() for alias in aliases}

# Columns that other tools write and we can recompute; accepted and ignored, but a hole's
# length or depth is checked against its collar and toe (:func:`length_problem`).
IGNORED_COLUMNS = frozenset({"dx", "dy", "dz", "e", "length", "lengthm", "depth"})
LENGTH_COLUMNS = frozenset({"length", "lengthm", "depth"})
LENGTH_TOLERANCE_M, LENGTH_TOLERANCE_REL = 0.05, 0.02
"""A length or depth column may differ from ``‖toe − collar‖`` by 5 cm + 2 %: rounding, and a
depth given as the advance along the tunnel where a look-out hole is angled out (10°: 1.5 %)."""


def length_problem(
    label: str,
    header: str,
    cell: str,
    decimal_comma: bool,
    collar: list[float],
    toe: list[float],
    row: int,
) -> Problem | None:
    """Why a hole's ``length``/``depth`` cell contradicts its collar and toe, or ``None``
    (an empty cell says nothing). The toe's coordinates are what is drilled, so a length that
    is not theirs means one of them is wrong: refused, not dropped."""
    if not cell.strip():
        return None
    said = parse_number(cell, decimal_comma)
    if said is None:
        return Problem(label, header.strip(), f"not a number: {cell.strip()!r} (row {row})")
    length = sum((t - c) ** 2 for c, t in zip(collar, toe, strict=True)) ** 0.5
    if abs(said - length) <= LENGTH_TOLERANCE_M + LENGTH_TOLERANCE_REL * length:
        return None
    return Problem(
        label,
        header.strip(),
        f"{said:g} m, but the collar and toe are {length:.3f} m apart (row {row}): "
        "the toe's coordinates are drilled; one of them is wrong",
    )


_UNIT_SUFFIX = re.compile(r"[\[(]\s*(m{1,2})\s*[\])]")
"""A header's unit in brackets: ``[m]``, ``(mm)``."""


def header_key(header: str) -> str:
    """``"Collar X [m]"`` → ``"collarx"``: lower case, no spaces, ``_-.``, or unit suffix."""
    key = _UNIT_SUFFIX.sub("", header.strip().lower())
    return re.sub(r"[\s_\-.]", "", key)


COLUMN_UNITS = {c: "m" for c in ("x1", "y1", "z1", "x2", "y2", "z2")} | {"diameter_mm": "mm"}
"""The unit each numeric column is read in (coordinates in metres, the bit in millimetres)."""


def unit_problem(header: str, column: str, unit: str | None) -> str | None:
    """Why a header's unit in brackets is not the one its ``column`` is read in (``unit``;
    ``None``: a column of no unit, an id or a type), or ``None``. A ``Diameter [m]`` column
    read as millimetres would make a 45 mm bit 0.045 mm: refused, not guessed."""
    given_units = _UNIT_SUFFIX.findall(header.lower())
    if len(given_units) > 1:
        return f"header {header.strip()!r} gives {len(given_units)} units; one expected"
    found = _UNIT_SUFFIX.search(header.lower())
    if found is None or found.group(1) == unit:
        return None
    names = {"m": "metres", "mm": "millimetres"}
    given = f"header {header.strip()!r} gives its unit as {found.group(1)}"
    if unit is None:
        return f"{given}; {column} has no unit"
    return f"{given}; {column} is read in {names[unit]} ({unit})"


def decode_text(raw: bytes | str, source: str) -> str:
    size = len(raw.encode("utf-8") if isinstance(raw, str) else raw)
    if size > MAX_FILE_BYTES:
        raise PlanError(
            source,
            [Problem(None, "(file)", f"file is {size} bytes; at most {MAX_FILE_BYTES} expected")],
        )
    if isinstance(raw, str):
        return raw
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise PlanError(
            source, [Problem(None, "(file)", f"not UTF-8 text (byte {exc.start})")]
        ) from None


META_KEYS = ("name", "frame", "units", "unit")
"""The ``# key: value`` lines a plan or an as-drilled survey is read with."""

_UNITS_KEY = re.compile(r"\bunit|\buom\b")
"""A ``# key:`` that gives a unit (``units``, ``length unit``, ``unit(s)``, ``coordinate
units``, ``uom``): its value must be metres."""

METRES = frozenset({"m", "metre", "metres", "meter", "meters"})
"""The ``# units:`` the readers take: coordinates are read in metres, whatever a line says."""


def split_meta(text: str, source: str = "<csv>") -> tuple[dict[str, str], list[str]]:
    """``# key: value`` lines before the header, and the remaining lines; a key the readers
    use (:data:`META_KEYS`) given twice (two ``# frame:`` lines: which was meant?) is a
    :class:`PlanError`; other keys (``# note:``, ``# exported:``) may repeat."""
    meta: dict[str, str] = {}
    # CSV's line breaks only (str.splitlines also breaks at form feeds, U+001C-1E, NEL and
    # U+2028: a name line with one in it set the frame, where a CSV reader sees one line)
    lines = re.split(r"\r\n|\r|\n", text)
    i = 0
    while i < len(lines) and (
        (lines[i].startswith("#") and ":" in lines[i]) or not lines[i].strip()
    ):
        if lines[i].strip():
            key, _, value = lines[i][1:].partition(":")
            key = key.strip().lower()
            if key in meta and key in META_KEYS:
                raise PlanError(
                    source,
                    [Problem(None, f"# {key}", f"given twice (line {i + 1}); once expected")],
                )
            meta[key] = value.strip()
        i += 1
    for key, value in meta.items():
        if _UNITS_KEY.search(key) and value.lower() not in METRES:
            why = f"{value!r}: coordinates are read in metres (m); convert the file to metres"
            raise PlanError(source, [Problem(None, f"# {key}", why)])
    return meta, lines[i:]


def sniff_delimiter(header: str) -> str:
    counts = {d: header.count(d) for d in (",", ";", "\t")}
    return max(counts, key=lambda d: counts[d]) if any(counts.values()) else ","


def parse_number(cell: str, decimal_comma: bool) -> float | None:
    s = cell.strip()
    if decimal_comma:
        s = s.replace(",", ".")
    return decimal_number(s)


_MARK_NAME = {",": "comma", ".": "point"}


class DecimalMarks:
    """A ``;``- or tab-separated file writes its decimals with a comma or with a point, not both:
    in a file that writes ``10,7`` a ``1.234`` may be a thousands separator (1234), and which was
    meant is not known. Each numeric cell is shown to :meth:`problem` in file order."""

    def __init__(self, decimal_comma: bool) -> None:
        self.decimal_comma = decimal_comma
        self.mark: tuple[str, str] | None = None
        """The file's mark, the first one written, and where."""

    def problem(self, label: str, column: str, cell: str, row: int) -> Problem | None:
        """A cell written with the other mark than the file's, or ``None``."""
        s = cell.strip()
        mark = "," if "," in s else "." if "." in s else None
        if not self.decimal_comma or mark is None:
            return None
        if self.mark is None:
            self.mark = (mark, f"row {row} ({column})")
        if mark == self.mark[0]:
            return None
        return Problem(
            label,
            column,
            f"{s!r} (row {row}) writes its decimals with a {_MARK_NAME[mark]}, "
            f"{self.mark[1]} with a {_MARK_NAME[self.mark[0]]}: one decimal mark per file "
            "expected (a point may be a thousands separator)",
        )


def read_table(
    text: str, source: str, example: str = "id,x1,y1,z1,x2,y2,z2"
) -> tuple[dict[str, str], list[str], list[list[str]], str]:
    """Metadata, header cells, data rows and delimiter of a CSV text."""
    meta, lines = split_meta(text, source)
    if not lines or not lines[0].strip():
        raise PlanError(
            source, [Problem(None, "(file)", f"no header row; expected a line such as {example}")]
        )
    delim = sniff_delimiter(lines[0])
    try:
        rows = list(csv.reader(io.StringIO("\n".join(lines)), delimiter=delim, strict=True))
    except csv.Error as exc:
        raise PlanError(source, [Problem(None, "(file)", f"not valid CSV: {exc}")]) from None
    rows = [r for r in rows if any(c.strip() for c in r)]
    if not rows:
        raise PlanError(
            source, [Problem(None, "(file)", f"no header row; expected a line such as {example}")]
        )
    return meta, rows[0], rows[1:], delim


def parse_plan_csv(raw: bytes | str, source: str = "<plan.csv>") -> Plan:
    """Read a CSV plan; :class:`PlanError` lists every problem with its row, hole and column."""
    text = decode_text(raw, source)
    meta, header, rows, delim = read_table(text, source)
    if len(rows) > MAX_HOLES:
        raise PlanError(
            source, [Problem(None, "holes", f"too many holes ({len(rows)}; at most {MAX_HOLES})")]
        )
    problems: list[Problem] = []
    where: dict[str, int] = {}
    length_at: list[int] = []
    for i, h in enumerate(header):
        col = _HEADER_TO_COLUMN.get(header_key(h))
        if col is None:
            if header_key(h) in LENGTH_COLUMNS:
                length_at.append(i)
            if header_key(h) in IGNORED_COLUMNS:
                continue
            problems.append(
                Problem(
                    None,
                    f"column {i + 1}",
                    f"unknown header {h.strip()!r}; expected {', '.join(COLUMNS)}",
                )
            )
        elif col in where:
            problems.append(
                Problem(None, f"column {i + 1}", f"header {h.strip()!r} repeats column {col}")
            )
        else:
            where[col] = i
            why = unit_problem(h, col, COLUMN_UNITS.get(col))
            if why:
                problems.append(Problem(None, f"column {i + 1}", why))
    missing = [c for c in _REQUIRED if c not in where]
    if missing:
        problems.append(
            Problem(
                None,
                "(header)",
                f"missing column(s) {', '.join(missing)}; found {', '.join(h.strip() for h in header)}",
            )
        )
    if problems:
        raise PlanError(source, problems)

    decimal_comma = delim != ","
    marks = DecimalMarks(decimal_comma)
    holes: list[dict[str, Any]] = []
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
        hole: dict[str, Any] = {"id": row[where["id"]].strip()}
        ok = True
        for col in _NUMERIC:
            if col not in where:
                continue
            cell = row[where[col]]
            if not cell.strip():
                if col in _REQUIRED:
                    problems.append(
                        Problem(label, col, f"empty (row {r}); a number in metres expected")
                    )
                    ok = False
                continue
            v = parse_number(cell, decimal_comma)
            mixed = marks.problem(label, col, cell, r)
            if v is None or mixed is not None:
                problems.append(
                    mixed or Problem(label, col, f"not a number: {cell.strip()!r} (row {r})")
                )
                ok = False
            hole[col] = v
        for col in ("name", "type"):
            if col in where and row[where[col]].strip():
                hole[col] = (
                    row[where[col]].strip().lower() if col == "type" else row[where[col]].strip()
                )
        for i in length_at if ok else ():
            collar = [hole["x1"], hole["y1"], hole["z1"]]
            toe = [hole["x2"], hole["y2"], hole["z2"]]
            bad = length_problem(label, header[i], row[i], decimal_comma, collar, toe, r)
            if bad is not None:
                problems.append(bad)
        if ok:
            holes.append(
                {
                    k: v
                    for k, v in {
                        "id": hole["id"],
                        "name": hole.get("name"),
                        "type": hole.get("type"),
                        "collar": [hole["x1"], hole["y1"], hole["z1"]],
                        "toe": [hole["x2"], hole["y2"], hole["z2"]],
                        "diameter_mm": hole.get("diameter_mm"),
                    }.items()
                    if v is not None
                }
            )
    if problems:
        raise PlanError(source, problems)
    data: dict[str, Any] = {"holes": holes}
    if "name" in meta:
        data["name"] = meta["name"]
    if "frame" in meta:
        data["frame"] = meta["frame"]
    return validate_plan_data(data, source)


def dump_plan_csv(plan: Plan) -> str:
    """The plan as CSV (``,`` and ``.``); :func:`parse_plan_csv` reads it back unchanged."""
    out = io.StringIO()
    out.write(f"# name: {plan.name}\n# frame: {plan.frame}\n")
    w = csv.writer(out, lineterminator="\n")
    w.writerow(COLUMNS)
    for h in plan.holes:
        w.writerow(
            [
                h.id,
                h.name or "",
                h.type.value,
                *(repr(c) for c in h.collar),
                *(repr(c) for c in h.toe),
                "" if h.diameter_mm is None else repr(h.diameter_mm),
            ]
        )
    return out.getvalue()
