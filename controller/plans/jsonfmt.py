"""Drill plans as JSON: ``{"name", "frame", "holes": [{"id", "collar": [x, y, z], "toe": [...]}]}``."""

from __future__ import annotations

import json
from typing import Any

from controller.errors import InputError, PlanError, Problem
from controller.plans.model import MAX_FILE_BYTES, Plan, validate_plan_data


class RepeatedKeyError(ValueError):
    """A JSON object with a key given twice (its ``args[0]``)."""


def one_of_each(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    """A JSON object whose keys are each given once (``json``'s own keeps the last of two)."""
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise RepeatedKeyError(key)
        out[key] = value
    return out


def decode_json(
    raw: bytes | str,
    source: str,
    max_bytes: int = MAX_FILE_BYTES,
    error: type[InputError] = PlanError,
) -> Any:
    """Size-checked, UTF-8, JSON-decoded document; ``error`` names ``source`` and what was wrong:
    also a key given twice in one object (two ``"holes"``, two ``"collar"``: which was meant?)."""
    size = len(raw.encode("utf-8") if isinstance(raw, str) else raw)
    if size > max_bytes:
        raise error(
            source, [Problem(None, "(file)", f"file is {size} bytes; at most {max_bytes} expected")]
        )
    try:
        text = raw.decode("utf-8") if isinstance(raw, bytes) else raw
    except UnicodeDecodeError as exc:
        raise error(
            source, [Problem(None, "(file)", f"not UTF-8 text (byte {exc.start})")]
        ) from None
    try:
        return json.loads(text, object_pairs_hook=one_of_each)
    except RepeatedKeyError as exc:
        msg = (
            f"the key {json.dumps(exc.args[0])} is given twice in one object; once expected "
            "(JSON readers keep one of the two, and which one was meant is not known)"
        )
        raise error(source, [Problem(None, "(file)", msg)]) from None
    except json.JSONDecodeError as exc:
        msg = f"not valid JSON: {exc.msg} at line {exc.lineno} column {exc.colno}"
        raise error(source, [Problem(None, "(file)", msg)]) from None
    except RecursionError:
        raise error(source, [Problem(None, "(file)", "JSON nested too deeply")]) from None
    except ValueError as exc:  # an integer literal past Python's 4300 digits
        msg = f"not a usable JSON number ({str(exc).split(':')[0]})"
        raise error(source, [Problem(None, "(file)", msg)]) from None


def parse_plan_json(raw: bytes | str, source: str = "<plan>") -> Plan:
    """Decode and validate a JSON plan; :class:`PlanError` names ``source`` and each problem."""
    return validate_plan_data(decode_json(raw, source), source)


def dump_plan_json(plan: Plan) -> str:
    """The plan as JSON text (2-space indent); :func:`parse_plan_json` reads it back unchanged."""
    return json.dumps(plan.model_dump(mode="json", exclude_none=True), indent=2) + "\n"
