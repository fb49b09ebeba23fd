"""The deployment, built and run as a site runs it, then checked as an attacker would
(``make test-deploy``; outside CI: it needs podman and builds images for minutes).

    .venv/bin/python docker/deploy.py [--keep] [--port 18000] [--n 30]

1. A base image: ``python:3.11-slim-bookworm`` if podman has it, else Debian 12 made with
   mmdebstrap from the Debian mirror (no image registry is reachable here) and imported.
2. The three images of docker/Dockerfile (server, controller, sim) built with podman.
3. ``jumbo secrets`` into a fresh folder; the compose stack of docker/compose.yaml (router,
   server, CAN hub, simulator, controller: TLS to the router, one Zenoh identity per service,
   access control, signed commands) started with podman-compose.
4. Checks, each printed with its figure, and a non-zero exit if one fails:
   - only the console's port is published, and only on 127.0.0.1;
   - the admin logs in with the one-time password from the server's log and changes it;
   - the Trælen plan uploaded, checked by the rig, approved and started; a hole is drilled;
   - an attacker container on the rig network (docker/probe.py) with no credentials, a wrong
     password, the rig's identity, or the console's identity and a forged signature can
     neither start nor resume the rig, nor end the round with a forged event;
   - ``--n`` e-stops through the API while the round runs, each confirmed by the rig (the API
     answers only once the controller latched ESTOP), then reset and resume: p50 and p99.
5. The stack stopped and its volumes removed (``--keep`` leaves it running).

On a host that is itself a sandbox (no CAP_SYS_RESOURCE, hybrid cgroups) podman is run with
docker/podman-sandbox.conf (runc, cgroupfs, lower ulimits); elsewhere set CONTAINERS_CONF to
nothing to use the host's own configuration.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import httpx

ROOT = Path(__file__).resolve().parents[1]
COMPOSE = ROOT / "docker" / "compose.yaml"
PROJECT = "jumbo"
BASE_OFFICIAL = "docker.io/library/python:3.11-slim-bookworm"
BASE_LOCAL = "localhost/jumbo-debian:bookworm"
PASSWORD = "deploy check password 1"
MOVING = ("RETRACT", "MOVE", "APPROACH", "COLLAR", "DRILL", "RETRACT_DRILL")
"""The rig's phases of a round in progress (an e-stop is timed only in one of them)."""
IMAGE_UID = 10001  # the Dockerfile's user; the secret files stay 0600, owned by it


class CheckFailedError(Exception):
    pass


def run(cmd: list[str], env: dict[str, str], timeout_s: float = 1800, **kw: Any) -> str:
    p = subprocess.run(
        cmd, env=env, capture_output=True, text=True, timeout=timeout_s, check=False, **kw
    )
    if p.returncode != 0:
        raise CheckFailedError(
            f"{' '.join(cmd[:4])} … exited {p.returncode}:\n{p.stdout[-2000:]}{p.stderr[-3000:]}"
        )
    return p.stdout


def has_image(name: str, env: dict[str, str]) -> bool:
    return subprocess.run(["podman", "image", "exists", name], env=env, check=False).returncode == 0


def base_image(env: dict[str, str], work: Path) -> str:
    if has_image(BASE_OFFICIAL, env):
        return BASE_OFFICIAL
    if not has_image(BASE_LOCAL, env):
        tar = work / "base.tar"
        print(
            "base: Debian 12 with python3, python3-venv, ca-certificates by mmdebstrap", flush=True
        )
        run(
            ["mmdebstrap", "--variant=minbase", "--include=python3,python3-venv,ca-certificates"]
            + ["bookworm", str(tar), "http://deb.debian.org/debian"],
            env,
        )
        run(["podman", "import", str(tar), BASE_LOCAL], env)
        tar.unlink()
    return BASE_LOCAL


def build(env: dict[str, str], base: str) -> dict[str, float]:
    """The three targets. The build reaches PyPI as this host does: its pip configuration and
    certificate authorities, if any, are lent to the build read-only."""
    lend = [
        f"-v={p}:{p}:ro"
        for p in ("/etc/pip.conf", "/etc/ssl/certs/ca-certificates.crt")
        if Path(p).exists()
    ]
    took = {}
    for target in ("server", "controller", "sim"):
        t0 = time.monotonic()
        run(
            ["podman", "build", "--network=host", *lend, f"--build-arg=BASE={base}"]
            + ["-f", str(ROOT / "docker/Dockerfile"), "--target", target]
            + ["-t", f"localhost/jumbo-console:{target}", str(ROOT)],
            env,
        )
        took[target] = time.monotonic() - t0
    return took


def compose(env: dict[str, str], *args: str, timeout_s: float = 600) -> str:
    exe = shutil.which("podman-compose") or str(Path(sys.executable).parent / "podman-compose")
    return run([exe, "-p", PROJECT, "-f", str(COMPOSE), *args], env, timeout_s)


def logs(env: dict[str, str], service: str) -> str:
    p = subprocess.run(
        ["podman", "logs", f"{PROJECT}_{service}_1"],
        env=env,
        capture_output=True,
        text=True,
        check=False,
    )
    return p.stdout + p.stderr


def wait(what: str, until: Any, timeout_s: float) -> Any:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        got = until()
        if got:
            return got
        time.sleep(0.2)
    raise CheckFailedError(f"{what}: not within {timeout_s:.0f} s")


def published(env: dict[str, str]) -> list[str]:
    out = run(
        [
            "podman",
            "ps",
            "--filter",
            f"label=io.podman.compose.project={PROJECT}",
            "--format",
            "{{.Names}} {{.Ports}}",
        ],
        env,
    )
    return [ln for ln in out.splitlines() if ln.split(" ", 1)[1:] != [""]]


def closed(host: str, port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(1.0)
        return s.connect_ex((host, port)) != 0


def answers(url: str) -> bool:
    try:
        return httpx.get(url + "/", timeout=2).status_code == 200
    except httpx.HTTPError:
        return False


def adopt_session(c: httpx.Client, r: httpx.Response) -> None:
    """The console's session cookie is ``Secure`` (a site serves it behind TLS). A browser sends
    it to http://127.0.0.1 too (a secure context); httpx does not, so it is sent by hand."""
    r.raise_for_status()
    c.headers["Cookie"] = "; ".join(f"{k.name}={k.value}" for k in r.cookies.jar)


def login(url: str, one_time: str) -> tuple[httpx.Client, dict[str, str]]:
    c = httpx.Client(base_url=url, timeout=60)
    r = c.post("/api/auth/login", json={"username": "admin", "password": one_time})
    adopt_session(c, r)
    r = c.post(
        "/api/auth/password",
        json={"old_password": one_time, "new_password": PASSWORD},
        headers={"X-CSRF-Token": r.json()["csrf_token"]},
    )
    adopt_session(c, r)
    return c, {"X-CSRF-Token": r.json()["csrf_token"]}


def rig_state(c: httpx.Client) -> dict[str, Any]:
    rigs = c.get("/api/rigs").json()
    return rigs[0].get("state") or {}


def start_round(c: httpx.Client, h: dict[str, str]) -> dict[str, Any]:
    plan = c.post(
        "/api/plans",
        files={"file": ("traelen.json", (ROOT / "plans/traelen.json").read_bytes())},
        headers=h,
    )
    plan.raise_for_status()
    rnd = c.post("/api/rounds", json={"plan_id": plan.json()["id"]}, headers=h).json()
    c.post(f"/api/rounds/{rnd['id']}/check", headers=h).raise_for_status()
    wait("the rig's check", lambda: c.get(f"/api/rounds/{rnd['id']}").json()["ready"], 120)
    c.post(f"/api/rounds/{rnd['id']}/approve", headers=h).raise_for_status()
    r = c.post(f"/api/rounds/{rnd['id']}/start", headers=h)
    if r.status_code != 200:
        raise CheckFailedError(f"start refused: {r.text}")
    return r.json()


def estops(c: httpx.Client, h: dict[str, str], rnd: dict[str, Any], n: int) -> list[float]:
    """``n`` e-stops of the running round, each answered only once the rig confirmed ESTOP;
    then a reset (the round paused) and a resume."""
    took = []
    for _ in range(n):
        wait("the round moving again", lambda: rig_state(c).get("phase") in MOVING, 60)
        t0 = time.perf_counter()
        r = c.post("/api/rigs/r1/estop", headers=h)
        took.append(time.perf_counter() - t0)
        if r.status_code != 200:
            raise CheckFailedError(f"e-stop: {r.status_code} {r.text}")
        if rig_state(c).get("phase") != "ESTOP":
            wait("the rig in ESTOP", lambda: rig_state(c).get("phase") == "ESTOP", 5)
        c.post("/api/rigs/r1/reset", headers=h).raise_for_status()
        wait(
            "the round paused",
            lambda: c.get(f"/api/rounds/{rnd['id']}").json()["status"] == "paused",
            10,
        )
        c.post(f"/api/rounds/{rnd['id']}/resume", headers=h).raise_for_status()
        time.sleep(0.3)
    return took


def what_happened(got: dict[str, Any]) -> str:
    """One identity's attempts, in words: refused at the door, unanswered (the router never
    passed the query on), or the controller's own refusal."""
    if not got["opened"]:
        return "no session (refused at the door)"
    said = [json.loads(r).get("reason", r) for verb in ("start", "resume") for r in got[verb]]
    return (
        f"start and resume refused by the controller ({said[0]})"
        if said
        else ("start and resume never reached the rig (access control)")
    )


class Figures(list[str]):
    """The checks passed, each printed as it passes."""

    def append(self, line: str) -> None:
        print(f"ok  {line}", flush=True)
        super().append(line)


def check(args: argparse.Namespace, env: dict[str, str], work: Path) -> list[str]:
    figures = Figures()
    t0 = time.monotonic()
    base = base_image(env, work)
    took = build(env, base)
    figures.append(
        f"images built on {base}: "
        + ", ".join(f"{k} {v:.0f} s" for k, v in took.items())
        + f" ({time.monotonic() - t0:.0f} s with the base)"
    )
    secrets = work / "secrets"
    run(
        [
            sys.executable,
            "-m",
            "jumbo",
            "secrets",
            str(secrets),
            "--rig",
            "r1",
            "--router-host",
            "router",
        ],
        env,
        cwd=ROOT,
    )
    for p in [secrets, *secrets.rglob("*")]:
        os.chown(p, IMAGE_UID, -1)
    env.update(
        JUMBO_SECRETS=str(secrets),
        JUMBO_HOST_PORT=str(args.port),
        JUMBO_SECRET_KEY=(secrets / "secret.key").read_text().strip(),
        JUMBO_BASE_IMAGE=base,
    )
    t0 = time.monotonic()
    compose(env, "up", "-d")
    url = f"http://127.0.0.1:{args.port}"
    one_time = wait(
        "the server's one-time password",
        lambda: (m := re.search(r"one-time password (\S+)", logs(env, "server"))) and m.group(1),
        120,
    )
    wait("the console answering", lambda: answers(url), 120)
    c, h = login(url, one_time)
    wait("the rig online", lambda: c.get("/api/rigs").json()[0]["online"], 120)
    figures.append(f"stack up, admin logged in, rig online: {time.monotonic() - t0:.1f} s")
    ports = published(env)
    if len(ports) != 1 or f"127.0.0.1:{args.port}->8000/tcp" not in ports[0]:
        raise CheckFailedError(
            f"published ports: {ports} (only the console's, on 127.0.0.1, expected)"
        )
    if not closed("127.0.0.1", 7447):
        raise CheckFailedError("the router's port 7447 answers on the host")
    figures.append(f"published: {ports[0]} only; the router's 7447 closed on the host")

    rnd = start_round(c, h)

    def drilling() -> bool:
        st = rig_state(c)
        if st.get("phase") in ("FAULT", "ESTOP"):
            raise CheckFailedError(f"the rig stopped the round: {st.get('faults')}")
        return st.get("phase") in ("COLLAR", "DRILL")

    wait("a hole drilling", drilling, 300)
    figures.append(
        f"round {rnd['id']} ({rnd['rig_round']}) started; the rig reached {rig_state(c)['phase']}"
    )

    probe = run(
        ["podman", "run", "--rm", f"--network={PROJECT}_rig", f"-v={secrets}:/secrets:ro"]
        + [f"-v={ROOT / 'docker/probe.py'}:/probe.py:ro", "localhost/jumbo-console:server"]
        + ["python3", "/probe.py", rnd["rig_round"]],
        env,
        timeout_s=120,
    )
    found = json.loads(probe.strip().splitlines()[-1])
    breaches = [
        f"{who}: {verb} answered {r}"
        for who, got in found.items()
        for verb in ("start", "resume")
        for r in got.get(verb, [])
        if '"ok":false' not in r.replace(" ", "")
    ]
    time.sleep(1.0)
    status = c.get(f"/api/rounds/{rnd['id']}").json()["status"]
    if status != "running":
        breaches.append(f"the round is {status} after the forged round_finished")
    if breaches:
        raise CheckFailedError("attacker: " + "; ".join(breaches))
    figures.append(
        "attacker on the rig network: "
        + "; ".join(f"{who}: {what_happened(got)}" for who, got in found.items())
        + "; the forged round_finished ended nothing"
    )

    took_s = estops(c, h, rnd, args.n)
    ms = sorted(1000 * t for t in took_s)
    p99 = ms[min(len(ms) - 1, round(0.99 * (len(ms) - 1)))]
    figures.append(
        f"{len(ms)} e-stops of the running round through the API, each confirmed by the rig: "
        f"p50 {statistics.median(ms):.1f} ms, p99 {p99:.1f} ms, max {ms[-1]:.1f} ms"
    )
    c.post(f"/api/rounds/{rnd['id']}/abort", headers=h)
    return figures


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--keep", action="store_true", help="leave the stack running")
    ap.add_argument("--port", type=int, default=18000, help="the console's port on 127.0.0.1")
    ap.add_argument("--n", type=int, default=30, help="e-stops to time")
    args = ap.parse_args()
    env = dict(os.environ)
    env.setdefault("CONTAINERS_CONF", str(ROOT / "docker/podman-sandbox.conf"))
    if not env["CONTAINERS_CONF"]:
        del env["CONTAINERS_CONF"]
    for tool in ("podman",):
        if shutil.which(tool) is None:
            print(f"deploy: {tool} is not installed (Debian: apt-get install podman mmdebstrap)")
            return 2
    with tempfile.TemporaryDirectory(prefix="jumbo-deploy-") as tmp:
        work = Path(tmp)
        ok = True
        try:
            check(args, env, work)
        except (CheckFailedError, httpx.HTTPError, subprocess.TimeoutExpired) as exc:
            ok = False
            print(f"FAIL {exc}", flush=True)
            for service in ("server", "controller", "router"):
                print(f"--- {service} log (last lines)\n{logs(env, service)[-1500:]}")
        finally:
            if not args.keep:
                compose(env, "down", "-v", timeout_s=300)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
