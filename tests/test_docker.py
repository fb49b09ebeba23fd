"""The deployment files, checked without a Docker engine (this machine has none): the compose
file's structure and its promises; the Dockerfile is linted by hadolint in ``make lint``."""

from __future__ import annotations

import re
from pathlib import Path

import yaml

DOCKER = Path(__file__).resolve().parent.parent / "docker"


def test_compose_services_use_targets_the_dockerfile_has() -> None:
    targets = set(re.findall(r"^FROM \S+ AS (\S+)$", (DOCKER / "Dockerfile").read_text(), re.M))
    compose = yaml.safe_load((DOCKER / "compose.yaml").read_text())
    services = compose["services"]
    assert set(services) == {"zenohd", "server", "hub", "sim", "controller"}
    for name, svc in services.items():
        if "build" in svc:
            assert svc["build"]["target"] in targets, name


def test_only_the_server_is_published_and_only_on_loopback() -> None:
    services = yaml.safe_load((DOCKER / "compose.yaml").read_text())["services"]
    published = {n: s["ports"] for n, s in services.items() if "ports" in s}
    assert published == {"server": ["127.0.0.1:8000:8000"]}


def test_secrets_are_required_never_defaulted() -> None:
    text = (DOCKER / "compose.yaml").read_text()
    for var in ("JUMBO_SECRET_KEY", "JUMBO_ZENOH_PASSWORD"):
        uses = re.findall(r"\$\{" + var + r"([^}]*)\}", text)
        assert uses and all(u.startswith(":?") for u in uses), var


def test_the_can_network_is_private_and_zenoh_needs_credentials() -> None:
    compose = yaml.safe_load((DOCKER / "compose.yaml").read_text())
    assert compose["networks"]["can"]["internal"] is True
    s = compose["services"]
    assert s["hub"]["networks"] == ["can"] and s["sim"]["networks"] == ["can"]
    assert set(s["controller"]["networks"]) == {"can", "rig"}
    assert any("dictionary_file" in part for part in s["zenohd"]["command"])
    assert s["server"]["environment"]["JUMBO_ZENOH_USER"] == "console"


def test_only_the_rig_side_loops_may_ask_for_real_time_scheduling() -> None:
    s = yaml.safe_load((DOCKER / "compose.yaml").read_text())["services"]
    granted = {n for n, svc in s.items() if svc.get("cap_add")}
    assert granted == {"hub", "sim", "controller"}
    assert all(s[n]["cap_add"] == ["SYS_NICE"] for n in granted)
