"""The deployment files, checked without a container engine (CI has none): the compose file's
structure and its promises; the Dockerfile is linted by hadolint in ``make lint``. The images
built and the stack run and attacked: ``make test-deploy`` (docker/deploy.py), outside CI."""

from __future__ import annotations

import re
from pathlib import Path

import yaml

DOCKER = Path(__file__).resolve().parents[2] / "docker"


def test_compose_services_use_targets_the_dockerfile_has() -> None:
    targets = set(re.findall(r"^FROM \S+ AS (\S+)$", (DOCKER / "Dockerfile").read_text(), re.M))
    compose = yaml.safe_load((DOCKER / "compose.yaml").read_text())
    services = compose["services"]
    assert set(services) == {"router", "server", "hub", "sim", "controller"}
    for name, svc in services.items():
        if "build" in svc:
            assert svc["build"]["target"] in targets, name


def test_only_the_server_is_published_and_only_on_loopback() -> None:
    services = yaml.safe_load((DOCKER / "compose.yaml").read_text())["services"]
    published = {n: s["ports"] for n, s in services.items() if "ports" in s}
    assert published == {"server": ["127.0.0.1:${JUMBO_HOST_PORT:-8000}:8000"]}


def test_secrets_are_required_never_defaulted() -> None:
    text = (DOCKER / "compose.yaml").read_text()
    uses = re.findall(r"\$\{JUMBO_SECRET_KEY([^}]*)\}", text)
    assert uses and all(u.startswith(":?") for u in uses)
    assert "PASSWORD" not in text  # identities come from `jumbo secrets` files, not variables


SECRETS = "${JUMBO_SECRETS:-./secrets}/"
"""Where the compose file finds the secrets: docker/secrets, or the folder JUMBO_SECRETS names."""


def _mounts(svc: dict) -> set[str]:  # type: ignore[type-arg]
    return {
        "./secrets/" + v.removeprefix(SECRETS).split(":")[0]
        for v in svc.get("volumes", [])
        if v.startswith(SECRETS)
    }


def test_the_rig_link_is_tls_with_an_identity_each_and_access_control() -> None:
    compose = yaml.safe_load((DOCKER / "compose.yaml").read_text())
    assert compose["networks"]["can"]["internal"] is True
    s = compose["services"]
    assert s["hub"]["networks"] == ["can"] and s["sim"]["networks"] == ["can"]
    assert set(s["controller"]["networks"]) == {"can", "rig"}
    router, ctl, env = (
        s["router"]["command"],
        s["controller"]["command"],
        s["server"]["environment"],
    )
    assert router[:2] == ["jumbo", "router"]
    assert router[router.index("--listen") + 1].startswith("tls/")
    assert router[router.index("--rig") + 1] == "r1" and "--dictionary" in router
    assert ctl[ctl.index("--connect") + 1] == "tls/router:7447"
    assert env["JUMBO_ZENOH_CONNECT"] == '["tls/router:7447"]'
    for flag in ("--tls-ca", "--zenoh-credentials", "--command-key"):
        assert flag in ctl, flag
    for var in ("JUMBO_ZENOH_CREDENTIALS_FILE", "JUMBO_ZENOH_TLS_CA", "JUMBO_COMMAND_KEY_FILE"):
        assert env[var].startswith("/secrets/"), var
    # each service mounts only what it needs: no one but the router holds every password or
    # the router's key; the router holds no command key
    assert _mounts(s["router"]) == {
        "./secrets/zenoh/users.txt",
        "./secrets/tls/router.pem",
        "./secrets/tls/router.key",
    }
    assert _mounts(s["server"]) == {
        "./secrets/zenoh/console.cred",
        "./secrets/tls/ca.pem",
        "./secrets/command.key",
    }
    assert _mounts(s["controller"]) == {  # its own rig's key, never the server's master
        "./secrets/zenoh/rig-r1.cred",
        "./secrets/tls/ca.pem",
        "./secrets/rig-r1.key",
    }
    assert ctl[ctl.index("--command-key") + 1] == "/secrets/rig-r1.key"
    assert not _mounts(s["hub"]) and not _mounts(s["sim"])


def test_jumbo_secrets_makes_every_file_compose_mounts(tmp_path: Path) -> None:
    import subprocess
    import sys

    out = tmp_path / "secrets"
    subprocess.run(
        [sys.executable, "-m", "jumbo", "secrets", str(out), "--rig", "r1"]
        + ["--router-host", "router"],
        cwd=DOCKER.parent,
        check=True,
        capture_output=True,
    )
    s = yaml.safe_load((DOCKER / "compose.yaml").read_text())["services"]
    wanted = set().union(*(_mounts(svc) for svc in s.values()))
    for rel in wanted:
        path = out / rel.removeprefix("./secrets/")
        assert path.is_file(), rel
        if not rel.endswith(".pem"):
            assert path.stat().st_mode & 0o777 == 0o600, rel


def test_only_the_rig_side_loops_may_ask_for_real_time_scheduling() -> None:
    s = yaml.safe_load((DOCKER / "compose.yaml").read_text())["services"]
    granted = {n for n, svc in s.items() if svc.get("cap_add")}
    assert granted == {"router", "hub", "sim", "controller"}
    assert all(s[n]["cap_add"] == ["SYS_NICE"] for n in granted)


def test_the_simulated_rigs_controller_has_the_simulated_links_allowances() -> None:
    """Its CAN goes through a websocket hub between containers, as under ``jumbo up``: the same
    feedback timeout, link jitter and follow persistence (jumbo/processes.py says why). Without
    them the first deployment run stopped a healthy round for a 60 mm/s follow miss."""
    from jumbo.processes import SIM_LINK_FEEDBACK_TIMEOUT_S, SIM_LINK_FOLLOW_PERSIST_S

    ctl = yaml.safe_load((DOCKER / "compose.yaml").read_text())["services"]["controller"]
    cmd = ctl["command"]
    assert cmd[cmd.index("--can-interface") + 1] == "remote"
    given = {flag: float(cmd[cmd.index(flag) + 1]) for flag in cmd if flag.startswith("--f")}
    given["--link-jitter"] = float(cmd[cmd.index("--link-jitter") + 1])
    assert given == {
        "--feedback-timeout": SIM_LINK_FEEDBACK_TIMEOUT_S,
        "--link-jitter": SIM_LINK_FEEDBACK_TIMEOUT_S,
        "--follow-persist": SIM_LINK_FOLLOW_PERSIST_S,
    }
