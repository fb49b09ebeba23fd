"""A real server on a real SQLite file (in-process ASGI client), with users of every role."""

from __future__ import annotations

import re
import signal
import subprocess
import threading
import uuid
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fastapi import FastAPI
from fastapi.testclient import TestClient

from controller import wire
from jumbo.launch import launch_up
from server.app import bootstrap, create_app
from server.auth import add_user
from server.deps import AppContext
from server.settings import Settings

PASSWORD = "correct horse battery"
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_FLAGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--disable-quic",
]
ROOT = Path(__file__).resolve().parent.parent


@dataclass
class Served:
    ctx: AppContext
    app: FastAPI
    anon: TestClient
    users: dict[str, tuple[TestClient, str]]
    """role → (client logged in with that role, its CSRF token)."""

    def as_(self, role: str) -> tuple[TestClient, dict[str, str]]:
        client, csrf = self.users[role]
        return client, {"X-CSRF-Token": csrf}


def stored(srv: Served, tables: tuple[type[Any], ...]) -> tuple[tuple[tuple[str, ...], ...], ...]:
    """Every row of ``tables``, every column's value (as text), in id order: what "a refusal
    changes nothing" compares, not only the rows' counts (a refused request that rewrote a
    stored round would keep every count)."""
    from sqlalchemy import select

    with srv.ctx.db.session() as s:
        return tuple(
            tuple(
                tuple(repr(getattr(row, c.key)) for c in t.__table__.columns)
                for row in s.scalars(select(t).order_by(t.id)).all()
            )
            for t in tables
        )


def login(client: TestClient, username: str, password: str) -> str:
    r = client.post("/api/auth/login", json={"username": username, "password": password})
    assert r.status_code == 200, r.text
    return str(r.json()["csrf_token"])


def serve(data_dir: Path, connect_rigs: bool = False, **settings: object) -> Iterator[Served]:
    ctx, first = bootstrap(Settings(data_dir=data_dir, dev_mode=True, viewer=False, **settings))  # type: ignore[arg-type]
    assert first is not None
    with ctx.db.session() as s:
        add_user(s, "olga", PASSWORD, "operator")
        add_user(s, "vera", PASSWORD, "viewer")
        add_user(s, "adam", PASSWORD, "admin")
    app = create_app(ctx, connect_rigs=connect_rigs)
    clients = []
    try:
        with TestClient(app) as anon:
            users = {}
            for role, name in (("operator", "olga"), ("viewer", "vera"), ("admin", "adam")):
                c = TestClient(app)
                c.__enter__()
                clients.append(c)
                users[role] = (c, login(c, name, PASSWORD))
            yield Served(ctx, app, anon, users)
    finally:
        for c in clients:
            c.__exit__(None, None, None)


def start_jumbo_up(
    data: Path, *extra: str, banner: list[str] | None = None
) -> tuple[subprocess.Popen[bytes], str, str]:
    """``jumbo up`` as a real process, by the one launcher (:func:`jumbo.launch.launch_up`);
    returns it, its URL (no trailing slash) and the one-time password once the server listens.
    ``banner`` gets the lines up to "Ctrl-C stops"."""
    up = launch_up(data, *extra)
    if banner is not None:
        banner.extend(up.banner)
    return up.proc, up.url, up.password


def api_session(
    url: str, one_time: str, new_password: str = PASSWORD, username: str = "admin"
) -> tuple[Any, dict[str, str]]:
    """An httpx client logged in as ``username`` (the first admin), its one-time password
    changed."""
    import httpx

    c = httpx.Client(base_url=url, timeout=30)
    r = c.post("/api/auth/login", json={"username": username, "password": one_time})
    assert r.status_code == 200, r.text
    h = {"X-CSRF-Token": r.json()["csrf_token"]}
    r = c.post(
        "/api/auth/password",
        json={"old_password": one_time, "new_password": new_password},
        headers=h,
    )
    assert r.status_code == 200, r.text
    return c, {"X-CSRF-Token": r.json()["csrf_token"]}  # a new session: the one-time one ended


def stop(proc: subprocess.Popen[str]) -> int:
    proc.send_signal(signal.SIGINT)
    try:
        return proc.wait(30)
    except subprocess.TimeoutExpired:
        proc.kill()
        return -9


def listeners_of(pid: int, descendants: bool = True) -> list[str]:
    """``address:port`` of every TCP socket listening in ``pid`` (and its descendants)."""
    ps = subprocess.run(["ps", "-e", "-o", "pid=,ppid="], capture_output=True, text=True).stdout
    children: dict[int, list[int]] = {}
    for line in ps.splitlines():
        p, pp = (int(x) for x in line.split())
        children.setdefault(pp, []).append(p)
    tree, todo = set(), [pid]
    while todo:
        p = todo.pop()
        tree.add(p)
        todo += children.get(p, []) if descendants else []
    ss = subprocess.run(["ss", "-ltnpH"], capture_output=True, text=True).stdout
    out = []
    for line in ss.splitlines():
        pids = {int(m) for m in re.findall(r"pid=(\d+)", line)}
        if pids & tree:
            out.append(line.split()[3])
    return out


class ReadyRig:
    """Online, machine ready, supervised; every hole reachable; the start's holes kept."""

    def __init__(self) -> None:
        self.started: list[str] = []
        self.start_holes: list[dict[str, Any]] = []
        self.states: dict[str, wire.State] = {}
        """The rigs' last states, as the server's hub keeps them: none heard from yet."""

    def online(self, rig_id: str) -> bool:
        return True

    def state(self, rig_id: str, max_age_s: float = 2.0) -> wire.State:
        return wire.State(
            rig_id=rig_id, t_s=0.0, phase="IDLE", round_id=None, hole=None, joints=(0.0,) * 6,
            q7_m=0.0, rock_drill_m=0.0, valves=(0,) * 8, faults=(), drilled=(), skipped=(),
            supervised=True, machine_ok=True,
        )  # fmt: skip

    def wait_supervised(self, rig_id: str, timeout_s: float = 2.0) -> bool:
        return True

    def command(self, rig_id: str, verb: str, payload: Any = None, timeout_s: float = 5.0) -> Any:
        if verb == "check":
            holes = [
                wire.HoleCheck(
                    id=h["id"],
                    reachable=True,
                    reason="",
                    joints=(0.0,) * 7,
                    feeder_telescope_m=0.3,
                    move_s=1.0,
                )
                for h in payload["holes"]
            ]
            data = wire.CheckReply(holes=tuple(holes), move_total_s=float(len(holes)))
            return wire.Reply(ok=True, data=data.model_dump(mode="json"))
        if verb == "start":
            self.started = [h["id"] for h in payload["holes"]]
            self.start_holes = payload["holes"]
        return wire.Reply(ok=True)

    def defer(self, job: Any) -> None:
        threading.Thread(target=job).start()

    def close(self) -> None:
        pass


def drilled(srv: Served, round_id: int, hole_ids: list[str]) -> None:
    """The round as its rig drilled ``hole_ids`` (on their planned collars and toes): marked
    running, then the rig's events through the server's ingestion, as Zenoh hands them over."""
    from server.db import RoundRow

    c, _ = srv.as_("viewer")
    holes = {x["id"]: x for x in c.get(f"/api/rounds/{round_id}").json()["holes"]}
    with srv.ctx.db.session() as s:
        row = s.get(RoundRow, round_id)
        assert row is not None
        row.status = "running"
        name = row.rig_round
    evs: list[wire.EventData] = [wire.RoundStarted(round=name, holes=())]
    for hid in hole_ids:
        collar, toe = tuple(holes[hid]["collar_rig_m"]), tuple(holes[hid]["toe_rig_m"])
        evs += [
            wire.HoleStarted(hole=hid, joints=(0.0,) * 6, move_s=5.0),
            wire.HoleCollared(
                hole=hid, collar_rig_m=collar, deviation_m=(0.0, 0.0, 0.0), e_m=0.0,
                feeder_telescope_m=1.0,
            ),
            wire.HoleDrilled(hole=hid, depth_m=5.0, collar_rig_m=collar, toe_rig_m=toe),
        ]  # fmt: skip
    rig_events(srv, evs)


def rig_events(srv: Served, evs: list[wire.EventData]) -> None:
    """The rig r1's events ``evs`` through the server's ingestion, as Zenoh hands them over
    (each call a boot of its own: its events are new ones)."""
    from server.ingest import Ingest

    ingest = Ingest(srv.ctx)
    boot = uuid.uuid4().hex[:12]
    for seq, data in enumerate(evs, start=1):
        ingest.on_event(
            wire.Event(
                rig_id="r1",
                boot=boot,
                seq=seq,
                kind=data.kind,
                t_s=float(seq),
                data=data.model_dump(),
            )
        )
