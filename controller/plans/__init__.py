"""Drill plans: one model (:mod:`.model`) and its file formats."""

from controller.plans.jsonfmt import dump_plan_json, load_plan, parse_plan_json
from controller.plans.model import MAX_FILE_BYTES, MAX_HOLES, Hole, HoleType, Plan

__all__ = [
    "MAX_FILE_BYTES",
    "MAX_HOLES",
    "Hole",
    "HoleType",
    "Plan",
    "dump_plan_json",
    "load_plan",
    "parse_plan_json",
]
