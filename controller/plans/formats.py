"""Plan files in any of the three formats: pick the reader by extension or content, and write."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Literal

from controller.errors import PlanError, Problem
from controller.plans.csvfmt import dump_plan_csv, parse_plan_csv
from controller.plans.iredes import dump_plan_iredes, parse_plan_iredes
from controller.plans.jsonfmt import dump_plan_json, parse_plan_json
from controller.plans.model import MAX_FILE_BYTES, Plan

Format = Literal["json", "csv", "iredes"]
FORMATS: tuple[Format, ...] = ("json", "csv", "iredes")
_READERS: dict[Format, Callable[[bytes, str], Plan]] = {
    "json": parse_plan_json,
    "csv": parse_plan_csv,
    "iredes": parse_plan_iredes,
}
_WRITERS: dict[Format, Callable[[Plan], str]] = {
    "json": dump_plan_json,
    "csv": dump_plan_csv,
    "iredes": dump_plan_iredes,
}
_EXTENSIONS: dict[str, Format] = {".json": "json", ".csv": "csv", ".txt": "csv", ".xml": "iredes"}


def guess_format(name: str, raw: bytes) -> Format:
    """By extension, else by the first non-blank byte: ``{`` JSON, ``<`` XML, else CSV."""
    ext = Path(name).suffix.lower()
    if ext in _EXTENSIONS:
        return _EXTENSIONS[ext]
    head = raw.lstrip()[:1]
    return "json" if head in (b"{", b"[") else "iredes" if head == b"<" else "csv"


def parse_plan(raw: bytes, source: str, fmt: Format | None = None) -> Plan:
    """Read a plan from bytes in ``fmt`` (guessed from ``source`` and content when ``None``)."""
    return _READERS[fmt or guess_format(source, raw)](raw, source)


def load_plan(path: str | Path, fmt: Format | None = None) -> Plan:
    """Read a plan file of any format; every error names the file."""
    p = Path(path)
    try:
        size = p.stat().st_size
        if size > MAX_FILE_BYTES:
            raise PlanError(
                str(p),
                [
                    Problem(
                        None, "(file)", f"file is {size} bytes; at most {MAX_FILE_BYTES} expected"
                    )
                ],
            )
        raw = p.read_bytes()
    except OSError as exc:
        raise PlanError(str(p), [Problem(None, "(file)", f"cannot read: {exc.strerror}")]) from None
    return parse_plan(raw, str(p), fmt)


def dump_plan(plan: Plan, fmt: Format) -> str:
    return _WRITERS[fmt](plan)


def plan_json_schema() -> str:
    """The published JSON Schema of a plan file (``jumbo plan schema``)."""
    schema = Plan.model_json_schema()
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    schema["title"] = "Jumbo Console drill plan"
    return json.dumps(schema, indent=2, ensure_ascii=False) + "\n"
