"""The drill plan model and the checks every plan passes, whatever file it came from.

A plan is a list of holes, each a straight line from ``collar`` (where the bit enters the rock,
the paper's ``(x1, y1, z1)``) to ``toe`` (the bottom of the hole, ``(x2, y2, z2)``), in metres in
the plan's ``frame``: ``rig`` (the rig's space frame F_s, as in the paper's Tables 2–3) or ``plan``
(the tunnel designer's coordinates, mapped into the rig frame by a survey registration).

:func:`validate_plan_data` checks raw decoded data and returns every problem at once, each with
the hole id and field; a plan with any problem is refused whole (:class:`PlanError`).
"""

from __future__ import annotations

import math
import re
import unicodedata
from collections.abc import Callable
from enum import StrEnum
from typing import Annotated, Any, Literal, TypeVar

import numpy as np
from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
)

from controller.errors import PlanError, Problem
from controller.text import NO_CONTROLS, VISIBLE_ID_RULE, VisibleId, VisibleName, escaped

MAX_HOLES = 2000
"""A face round is 40–150 holes; a large-section round with relief holes stays far below this."""
MAX_FILE_BYTES = 8 * 1024 * 1024
"""8 MiB is ~40x a 2000-hole IREDES file; anything larger is not a drill plan."""
MIN_LENGTH_M = 0.05
MAX_LENGTH_M = 30.0
"""Face-drilling holes are 1–7 m; long-hole rigs reach ~30 m."""
MM_LENGTH_M = 100.0
"""A 'hole' 100 m or longer is almost surely a plan written in millimetres."""
RIG_FRAME_LIMIT_M = 500.0
"""No point a boom can reach lies this far from the rig origin; beyond it, suspect millimetres."""


def _format_version(v: object) -> object:
    if type(v) is not int:  # true and 1.0 are equal to 1, and no file means them as a version
        raise ValueError("the format's version is the integer 1")
    return v


Version = Annotated[Literal[1], BeforeValidator(_format_version)]
"""A file's ``"version"``: 1, written as the integer."""

Finite = Annotated[float, Field(strict=True, allow_inf_nan=False)]
Point3 = tuple[Finite, Finite, Finite]


class HoleType(StrEnum):
    """What the hole is for in the round (blast design), which also sets its accuracy class."""

    CUT = "cut"
    STOPING = "stoping"
    CONTOUR = "contour"
    LIFTER = "lifter"
    RELIEF = "relief"
    UNDEFINED = "undefined"


CUT_TYPES = frozenset({HoleType.CUT, HoleType.RELIEF})
"""The holes of the cut: charged cut holes and the empty relief holes they break towards. The
cut opens the void the rest of the round breaks into: a round fired without its whole cut may
not break out (a "frozen" round, its face to drill again)."""


class Hole(BaseModel):
    """One planned hole, ``collar`` and ``toe`` in metres in the plan's frame."""

    model_config = ConfigDict(frozen=True, extra="forbid", str_strip_whitespace=True)

    id: VisibleId = Field(
        min_length=1,
        max_length=64,
        description=VISIBLE_ID_RULE,
        json_schema_extra={"pattern": NO_CONTROLS},  # the validator names the character
    )
    name: VisibleName | None = Field(
        default=None, max_length=200, json_schema_extra={"pattern": NO_CONTROLS}
    )
    type: HoleType = HoleType.UNDEFINED
    collar: Point3
    toe: Point3
    diameter_mm: Annotated[float, Field(strict=True, allow_inf_nan=False, gt=0, lt=1000)] | None = (
        None
    )

    @field_validator("id", mode="before")
    @classmethod
    def _id_from_int(cls, v: Any) -> Any:
        # The paper numbers holes; integers are accepted and kept as their decimal text.
        if isinstance(v, int) and not isinstance(v, bool):
            return str(v)
        return v

    @field_validator("name", mode="before")
    @classmethod
    def _blank_name_is_none(cls, v: Any) -> Any:
        return None if isinstance(v, str) and not v.strip() else v

    @property
    def length_m(self) -> float:
        return math.dist(self.collar, self.toe)


class Plan(BaseModel):
    """A whole drill plan; construct it through the readers, which validate first."""

    model_config = ConfigDict(frozen=True, extra="forbid", str_strip_whitespace=True)

    version: Version = 1
    name: VisibleName = Field(
        default="", max_length=200, json_schema_extra={"pattern": NO_CONTROLS}
    )
    frame: Literal["rig", "plan"] = "rig"
    holes: tuple[Hole, ...] = Field(min_length=1, max_length=MAX_HOLES)

    def collars_m(self) -> np.ndarray:
        return np.array([h.collar for h in self.holes], dtype=np.float64).reshape(-1, 3)

    def toes_m(self) -> np.ndarray:
        return np.array([h.toe for h in self.holes], dtype=np.float64).reshape(-1, 3)


_AXIS_NAMES = ("x", "y", "z")


DECIMAL = re.compile(r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
"""A number as a text format (CSV, IREDES) writes one: ASCII digits, a point, an exponent.
Python's ``float`` also reads ``1_0``, other scripts' digits, ``nan`` and ``infinity``,
which JSON refuses and no plan means."""


def decimal_number(text: str) -> float | None:
    """``text`` (stripped) as a number if it is written as one (:data:`DECIMAL`), else ``None``."""
    s = text.strip()
    return float(s) if DECIMAL.fullmatch(s) else None


def _field_name(loc: tuple[Any, ...]) -> str:
    parts = [str(p) for p in loc]
    if len(loc) == 2 and loc[0] in ("collar", "toe") and isinstance(loc[1], int) and loc[1] < 3:
        return f"{loc[0]}.{_AXIS_NAMES[loc[1]]}"
    return ".".join(parts) if parts else "(hole)"


def _hole_label(raw: Any, index: int) -> str:
    if isinstance(raw, dict):
        v = raw.get("id")
        if isinstance(v, str) and v.strip():
            return escaped(v)
        if isinstance(v, int) and not isinstance(v, bool):
            return str(v)
    return f"#{index + 1} (no id)"


def shape_problems(data: Any, exc: ValidationError) -> list[Problem]:
    """pydantic's errors as problems naming the hole (by id where it has one) and the field."""
    holes = data.get("holes") if isinstance(data, dict) else None
    out = []
    for err in exc.errors():
        loc = tuple(err["loc"])
        msg = err["msg"]
        if err["type"] == "extra_forbidden":
            msg = "unknown field"
        if len(loc) >= 2 and loc[0] == "holes" and isinstance(loc[1], int):
            raw = holes[loc[1]] if isinstance(holes, list) and loc[1] < len(holes) else None
            out.append(Problem(_hole_label(raw, loc[1]), _field_name(loc[2:]), msg))
        else:
            if loc == ("holes",) and err["type"] == "too_short":
                if holes:  # pydantic's count after dropping the holes reported above
                    continue
                msg = "the plan has no holes; at least one expected"
            if loc == ("holes",) and err["type"] == "too_long":
                msg = f"too many holes ({len(holes) if isinstance(holes, list) else '?'}; at most {MAX_HOLES})"
            out.append(Problem(None, _field_name(loc), msg))
    return out


def duplicate_id_problems(ids: list[str]) -> list[Problem]:
    out = []
    seen: dict[str, int] = {}
    for i, hid in enumerate(ids):
        if hid in seen:
            why = f"duplicate id: hole #{i + 1} in the file repeats the id of hole #{seen[hid] + 1}"
            out.append(Problem(escaped(hid), "id", why))
        else:
            seen[hid] = i
    return out


def far_from_rig_problems(
    hole_id: str, points: dict[str, tuple[float, float, float] | None]
) -> list[Problem]:
    """Rig-frame points beyond any boom's reach: most likely millimetres."""
    out = []
    for fname, p in points.items():
        if p is not None and max(abs(c) for c in p) > RIG_FRAME_LIMIT_M:
            out.append(
                Problem(
                    hole_id,
                    fname,
                    f"{p} is more than {RIG_FRAME_LIMIT_M:.0f} m from the rig: the coordinates look like millimetres, or the file is not in the rig frame",
                )
            )
    return out


MIN_DIAMETER_MM = 10.0
"""The smallest drill bit taken (mm): blast holes are 33–64 mm, reamed relief holes up to
~150 mm; a value under 10 is most likely metres in the millimetre field."""

SHARED_DIRECTION = 0.5
"""In a site-frame plan, the holes' unit axes must add up to at least this much per hole
(a face's holes drill within ±60° of one way): else no drilling direction is shared, and
backward holes could not be told."""


def _geometry_problems(plan: Plan) -> list[Problem]:
    """Duplicate ids, zero-length, too long, millimetre-looking and backward holes."""
    out = duplicate_id_problems([h.id for h in plan.holes])
    collars = plan.collars_m()
    axes = plan.toes_m() - collars
    lengths = np.linalg.norm(axes, axis=1)
    if plan.frame == "rig":
        forward = np.array([1.0, 0.0, 0.0])
        frame_note = "the rig frame's +x (towards the face)"
    else:
        ok = lengths >= MIN_LENGTH_M
        mean = (axes[ok] / lengths[ok, None]).sum(axis=0) if ok.any() else np.zeros(3)
        n = float(np.linalg.norm(mean))
        forward = mean / n if n > 0 else np.zeros(3)
        frame_note = "the plan's mean drilling direction"
        if n < SHARED_DIRECTION * int(ok.sum()):  # no direction to call forward
            out.append(
                Problem(
                    None,
                    "holes",
                    f"the holes do not drill one way: their unit axes add up to {n:.2f} for "
                    f"{int(ok.sum())} holes (at least {SHARED_DIRECTION:g} of a face's holes "
                    "expected); some holes drill towards the others",
                )
            )
            forward = np.zeros(3)
    for h, a, length in zip(plan.holes, axes, lengths, strict=True):
        if length < MIN_LENGTH_M:
            out.append(
                Problem(
                    h.id,
                    "toe",
                    f"toe is {length:.3f} m from the collar: a zero-length hole (at least {MIN_LENGTH_M} m expected)",
                )
            )
            continue
        if length >= MM_LENGTH_M:
            out.append(
                Problem(
                    h.id,
                    "toe",
                    f"hole is {length:.0f} long: the coordinates look like millimetres; metres expected",
                )
            )
            continue
        if length > MAX_LENGTH_M:
            out.append(
                Problem(
                    h.id, "toe", f"hole is {length:.1f} m long; at most {MAX_LENGTH_M} m expected"
                )
            )
            continue
        if h.diameter_mm is not None and h.diameter_mm < MIN_DIAMETER_MM:
            out.append(
                Problem(
                    h.id,
                    "diameter_mm",
                    f"{h.diameter_mm:g} mm: a drill bit of {MIN_DIAMETER_MM:g} mm or more expected "
                    f"(in millimetres: a 45 mm bit is 45, not 0.045)",
                )
            )
        if float(a @ forward) <= 0.0 and np.any(forward):
            out.append(
                Problem(
                    h.id, "toe", f"toe is behind the collar: the hole drills away from {frame_note}"
                )
            )
    if plan.frame == "rig":
        for h in plan.holes:
            for fname in ("collar", "toe"):
                p = getattr(h, fname)
                if max(abs(c) for c in p) > RIG_FRAME_LIMIT_M:
                    out.append(
                        Problem(
                            h.id,
                            fname,
                            f"{p} is more than {RIG_FRAME_LIMIT_M:.0f} m from the rig: the coordinates look like millimetres, or the plan is not in the rig frame",
                        )
                    )
    return out


M = TypeVar("M", bound=BaseModel)


def validate_holes_document(
    model: type[M], data: Any, source: str, geometry: Callable[[M], list[Problem]]
) -> M:
    """Shape (pydantic) then ``geometry`` checks of a document with a ``holes`` list; every
    problem at once in one :class:`PlanError`, nothing half-accepted."""
    if not isinstance(data, dict):
        raise PlanError(
            source, [Problem(None, "(document)", "expected an object with a 'holes' list")]
        )
    if isinstance(data.get("holes"), list) and len(data["holes"]) > MAX_HOLES:
        # Refuse before validating a million holes one by one.
        raise PlanError(
            source,
            [Problem(None, "holes", f"too many holes ({len(data['holes'])}; at most {MAX_HOLES})")],
        )
    try:
        doc = model.model_validate(data)
    except ValidationError as exc:
        # Duplicate ids are told now too, not after the shape is fixed.
        holes = data.get("holes")
        raw: list[Any] = holes if isinstance(holes, list) else []
        ids = [  # as the model would read them: stripped, in canonical form
            unicodedata.normalize("NFC", str(h["id"]).strip())
            for h in raw
            if isinstance(h, dict) and isinstance(h.get("id"), str | int)
        ]
        raise PlanError(source, shape_problems(data, exc) + duplicate_id_problems(ids)) from None
    problems = geometry(doc)
    if problems:
        raise PlanError(source, problems)
    return doc


def validate_plan_data(data: Any, source: str) -> Plan:
    """Build a :class:`Plan` from decoded data, or raise :class:`PlanError` listing every problem."""
    return validate_holes_document(Plan, data, source, _geometry_problems)
