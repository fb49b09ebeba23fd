"""Shared fixtures: the packaged rig, the paper's plans, and Hypothesis profiles."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

from controller.model import RigModel, load_rig

ROOT = Path(__file__).resolve().parent.parent
PLANS = ROOT / "plans"

settings.register_profile(
    "ci", max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
settings.register_profile("dev", max_examples=100, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci" if os.environ.get("CI") else "dev"))


@pytest.fixture(scope="session")
def rig() -> RigModel:
    return load_rig()
