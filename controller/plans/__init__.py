"""Drill plans: one model (:mod:`.model`) and its file formats (JSON, CSV, IREDES)."""

from controller.plans.formats import (
    FORMATS,
    Format,
    dump_plan,
    load_plan,
    parse_plan,
    plan_json_schema,
)
from controller.plans.model import MAX_FILE_BYTES, MAX_HOLES, Hole, HoleType, Plan

__all__ = [
    "FORMATS",
    "MAX_FILE_BYTES",
    "MAX_HOLES",
    "Format",
    "Hole",
    "HoleType",
    "Plan",
    "dump_plan",
    "load_plan",
    "parse_plan",
    "plan_json_schema",
]
