"""Drill plans as JSON: ``{"name", "frame", "holes": [{"id", "collar": [x, y, z], "toe": [...]}]}``."""

from __future__ import annotations

import json
from typing import Any

from controller.errors import InputError, PlanError, Problem
from controller.plans.model import MAX_FILE_BYTES, Plan, validate_plan_data
from controller.text import escaped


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


class _Noted(dict[str, Any]):
    """A decoded JSON object that remembers the keys it was given more than once."""

    repeated: list[str]


def _noting_repeats(pairs: list[tuple[str, Any]]) -> _Noted:
    out, out.repeated = _Noted(), []
    for key, value in pairs:
        if key in out and key not in out.repeated:
            out.repeated.append(key)
        out[key] = value
    return out


def _repeated_key_problems(text: str) -> list[Problem]:
    """Every key given twice in ``text`` (valid JSON that :func:`one_of_each` refused), each
    where it is: in hole ``N`` (by its id) for a plan's holes, else by its path."""
    problems: list[Problem] = []

    def walk(node: Any, path: list[str | int], hole: str | None) -> None:
        if isinstance(node, list):
            for i, item in enumerate(node):
                walk(item, [*path, i], hole)
            return
        if not isinstance(node, _Noted):
            return
        if len(path) == 2 and path[0] == "holes" and isinstance(path[1], int):
            hid = node.get("id")
            ok = isinstance(hid, str | int) and not isinstance(hid, bool) and str(hid).strip()
            hole = escaped(str(hid).strip()) if ok else f"#{path[1] + 1}"
        inner = [str(p) for p in (path[2:] if hole is not None else path)]
        for key in node.repeated:
            problems.append(
                Problem(
                    hole,
                    ".".join([*inner, key]),
                    f"the key {json.dumps(key)} is given twice in one object; once expected "
                    "(JSON readers keep one of the two, and which one was meant is not known)",
                )
            )
        for key, value in node.items():
            walk(value, [*path, key], hole)

    walk(json.loads(text, object_pairs_hook=_noting_repeats), [], None)
    return problems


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
    except RepeatedKeyError:
        raise error(source, _repeated_key_problems(text)) from None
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
