"""The fault matrix, as system tests with real processes (README, "Fault matrix"). Each test
asserts what the operator sees (the API the console shows), what the database holds and what
the controller's journal holds. Soft simulated rock (``--penetration 0.5``) and two of the
seven Trælen holes (one, where the round need not finish) keep each round to about a minute."""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from controller.link import ZenohConfig
from controller.localhost import free_port, wait_port
from controller.plans import dump_plan, load_plan
from jumbo.processes import RigProcesses
from server.link import RigClient
from tests.conftest import alive, children_of
from tests.server_fixtures import PASSWORD, ROOT, api_session, start_jumbo_up, stop

# a whole rig as real-time processes: one such test at a time (tests/conftest.py)
pytestmark = pytest.mark.realtime

EXCLUDED = ["3", "4", "5", "6", "7"]


def _wait(cond, timeout_s: float, what: str) -> None:  # type: ignore[no-untyped-def]
    end = time.monotonic() + timeout_s
    while not cond():
        assert time.monotonic() < end, f"timed out waiting for {what}"
        time.sleep(0.1)


def _round(c: Any, rid: int) -> dict[str, Any]:
    return c.get(f"/api/rounds/{rid}").json()  # type: ignore[no-any-return]


def _phase(c: Any, rid: int) -> str | None:
    st = c.get(f"/api/rounds/{rid}").json()["state"]
    return st["phase"] if st else None


def _ready_round(c: Any, h: dict[str, str], excluded: list[str] = EXCLUDED) -> int:
    r = c.post(
        "/api/plans",
        files={"file": ("t.json", (ROOT / "plans" / "traelen.json").read_bytes())},
        headers=h,
    )
    assert r.status_code == 201, r.text
    plan = r.json()
    rnd = c.post("/api/rounds", json={"plan_id": plan["id"]}, headers=h).json()
    rid = int(rnd["id"])
    c.put(f"/api/rounds/{rid}/excluded", json={"holes": excluded}, headers=h).raise_for_status()
    _wait(lambda: c.get("/api/rigs").json()[0]["online"], 60, "the rig online")
    r = c.post(f"/api/rounds/{rid}/check", headers=h)
    assert r.status_code == 200, r.text
    _wait(lambda: _round(c, rid)["ready"], 60, "the checklist")
    c.post(f"/api/rounds/{rid}/approve", headers=h).raise_for_status()
    return rid


def _drive(c: Any, h: dict[str, str], rid: int, cond, timeout_s: float, what: str) -> None:  # type: ignore[no-untyped-def]
    """Wait for ``cond`` while the round runs; a fault stop on the way fails the test with the
    controller's reason (the rig-side processes run at SCHED_FIFO: ``controller/rt_priority.py``)."""
    end = time.monotonic() + timeout_s
    while not cond():
        d = _round(c, rid)
        assert d["status"] != "fault", f"fault stop while waiting for {what}: {d['state']}"
        assert time.monotonic() < end, f"timed out waiting for {what}: {d['state']}"
        time.sleep(0.1)


def _finish(c: Any, h: dict[str, str], rid: int, timeout_s: float) -> None:
    _drive(c, h, rid, lambda: _round(c, rid)["status"] == "finished", timeout_s, "the end")


def _journal_drilled(path: Path) -> list[str]:
    recs = [json.loads(ln) for ln in path.read_text().splitlines() if ln.strip()]
    return [r["hole"] for r in recs if r["kind"] == "hole_drilled"]


def _child(parent: int, what: str) -> int:
    ps = subprocess.run(
        ["ps", "-eww", "-o", "pid=,ppid=,args="], capture_output=True, text=True
    ).stdout
    for ln in ps.splitlines():
        pid, ppid, args = ln.split(None, 2)
        if what in args and int(ppid) == parent:
            return int(pid)
    raise AssertionError(f"no {what} under {parent}")


def test_controller_killed_mid_drill_then_the_can_hub_killed(tmp_path: Path) -> None:
    """Rows: controller killed mid-drill; the operator's browser closed mid-round; CAN hub
    killed. ``jumbo up`` restarts a dead rig process as a rig's service manager would."""
    import asyncio

    import websockets

    proc, url, one_time = start_jumbo_up(tmp_path / "d", "--penetration", "0.5", "--no-viewer")
    try:
        c, h = api_session(url, one_time)
        rid = _ready_round(c, h)
        c.post(f"/api/rounds/{rid}/start", headers=h).raise_for_status()

        async def close_a_browser() -> str:
            ws_url = url.replace("http", "ws") + f"/api/rounds/{rid}/live"
            async with websockets.connect(
                ws_url, additional_headers={"Cookie": f"jumbo_session={c.cookies['jumbo_session']}"}
            ) as ws:
                return str(json.loads(await ws.recv())["type"])

        assert asyncio.run(close_a_browser()) == "snapshot"  # and gone: the round goes on

        _drive(c, h, rid, lambda: _phase(c, rid) == "DRILL", 90, "drilling hole 1")
        os.kill(_child(proc.pid, "-m controller controller"), signal.SIGKILL)
        t0 = time.monotonic()
        _wait(lambda: not c.get("/api/rigs").json()[0]["online"], 2.0, "the rig offline")
        _wait(lambda: _round(c, rid)["status"] == "paused", 2.0, "the round paused")
        assert time.monotonic() - t0 < 2.0
        # the watchdog restarts it; it comes back paused from its journal, hole 1 not done
        _wait(lambda: c.get("/api/rigs").json()[0]["online"], 60, "the controller back")
        _wait(lambda: _phase(c, rid) == "PAUSED", 30, "the controller's restored round")
        d = _round(c, rid)
        assert d["status"] == "paused" and d["state"]["drilled"] == []
        c.post(f"/api/rounds/{rid}/resume", headers=h).raise_for_status()
        _finish(c, h, rid, 240)
        d = _round(c, rid)
        assert [x["status"] for x in d["holes"][:2]] == ["drilled"] * 2
        events = c.get(f"/api/rounds/{rid}/events").json()
        db_drilled = [e["data"]["hole"] for e in events if e["kind"] == "hole_drilled"]
        journal = tmp_path / "d" / "rigs" / "r1" / "r1.journal"
        assert db_drilled == ["1", "2"] == _journal_drilled(journal)
        assert sum(e["kind"] == "round_restored" for e in events) == 1

        # CAN hub killed: a fault stop the operator sees, then the rig restarted around it
        rid2 = _ready_round(c, h)
        c.post(f"/api/rounds/{rid2}/start", headers=h).raise_for_status()
        _drive(c, h, rid2, lambda: _phase(c, rid2) == "MOVE", 30, "round 2 moving")
        os.kill(_child(proc.pid, "-m sim hub"), signal.SIGKILL)
        _wait(lambda: _round(c, rid2)["status"] in ("fault", "paused"), 3.0, "the fault")
        _wait(lambda: c.get("/api/rigs").json()[0]["online"], 60, "the rig back")
        _wait(lambda: _phase(c, rid2) == "PAUSED", 30, "round 2 restored")

        def kinds_now() -> list[str]:
            return [e["kind"] for e in c.get(f"/api/rounds/{rid2}/events").json()]

        # the restored state can come before its event is stored (CI once read it between)
        _wait(lambda: "round_restored" in kinds_now(), 10, "the round_restored event")
        assert "fault" in kinds_now()
        fault = next(e for e in c.get(f"/api/rounds/{rid2}/events").json() if e["kind"] == "fault")
        assert fault["data"]["reason"].startswith("lost CAN feedback")
    finally:
        assert stop(proc) == 0


def test_server_killed_mid_round_loses_no_event(tmp_path: Path) -> None:
    """Row: server killed mid-round. The controller holds after its supervision timeout; the
    server, started again on the same database, shows the round as the controller has it and
    fetches the events it missed."""
    plan = load_plan(ROOT / "plans" / "traelen.json")
    plan_file = tmp_path / "plan.json"
    plan_file.write_text(dump_plan(plan, "json"))
    rp = RigProcesses(plan_file, tmp_path / "rig", penetration_m_s=0.5, insecure=True)
    rp.start_all()
    data = tmp_path / "data"
    env = {
        **os.environ,
        "JUMBO_DATA_DIR": str(data),
        "JUMBO_SECRET_KEY": "k" * 40,
        "JUMBO_SECURE_COOKIES": "false",
        "JUMBO_VIEWER": "false",
        "JUMBO_ZENOH_CONNECT": json.dumps([rp.zenoh_endpoint]),
    }

    def serve() -> tuple[subprocess.Popen[str], str]:
        port = free_port()
        p = subprocess.Popen(
            [sys.executable, "-m", "jumbo", "serve"],
            cwd=ROOT,
            env=env | {"JUMBO_PORT": str(port)},
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        assert wait_port(port, 30)
        return p, f"http://127.0.0.1:{port}"

    watcher = RigClient("r1", ZenohConfig(connect=(rp.zenoh_endpoint,)))
    srv, url = serve()
    try:
        assert srv.stdout is not None
        one_time = srv.stdout.readline().split("password ")[1].strip()
        c, h = api_session(url, one_time)
        rid = _ready_round(c, h)
        c.post(f"/api/rounds/{rid}/start", headers=h).raise_for_status()
        _drive(c, h, rid, lambda: _phase(c, rid) == "DRILL", 90, "drilling")
        kids = children_of(srv.pid)
        assert "-m server.heartbeat" in " ".join(a for _, a in kids), kids
        assert "multiprocessing" in " ".join(a for _, a in kids), kids  # the plan's parser
        srv.kill()
        srv.wait(10)
        t0 = time.monotonic()
        _wait(lambda: watcher.state is not None and watcher.state.phase == "PAUSED", 3, "hold")
        assert time.monotonic() - t0 < 1.5  # 0.5 s supervision timeout + a state period
        assert watcher.state is not None
        assert watcher.state.faults[0].startswith("lost supervision")
        assert all(v == 0 for v in watcher.state.valves)
        # nothing of the killed server lives on: its heartbeat, its parser workers (server/
        # offload.py: they look for a new parent every second), multiprocessing's tracker
        end = time.monotonic() + 5
        while [pid for pid, _ in kids if alive(pid)] and time.monotonic() < end:
            time.sleep(0.1)
        assert [a for pid, a in kids if alive(pid)] == []
        time.sleep(1.0)
        srv, url = serve()
        import httpx

        from tests.server_fixtures import login

        c = httpx.Client(base_url=url, timeout=30)
        h = {"X-CSRF-Token": login(c, "admin", PASSWORD)}  # type: ignore[arg-type]
        _wait(lambda: _round(c, rid)["status"] == "paused", 10, "the round restored")
        _wait(
            lambda: (
                "supervision_lost" in [e["kind"] for e in c.get(f"/api/rounds/{rid}/events").json()]
            ),
            10,
            "the missed events",
        )
        # every event the controller published up to now is in the database, once
        published = {(e.boot, e.seq) for e in list(watcher.events)}
        with sqlite3.connect(data / "jumbo.db") as db:
            stored = db.execute("SELECT boot, seq FROM events WHERE rig_id = 'r1'").fetchall()
        assert len(stored) == len(set(stored))
        assert published <= set(stored), sorted(published - set(stored))[:5]
        c.post(f"/api/rounds/{rid}/resume", headers=h).raise_for_status()
        _finish(c, h, rid, 240)
        events = c.get(f"/api/rounds/{rid}/events").json()
        assert [e["data"]["hole"] for e in events if e["kind"] == "hole_drilled"] == ["1", "2"]
    finally:
        watcher.close()
        if srv.poll() is None:
            srv.send_signal(signal.SIGINT)
            srv.wait(30)
        rp.stop()


def test_zenoh_router_stopped_mid_round(tmp_path: Path) -> None:
    """Row: Zenoh link cut (the router between server and controller killed). The controller
    loses its supervisor and holds; the console shows the rig offline and the round paused;
    ``jumbo up`` restarts the router, both sides reconnect, and the round resumes and finishes."""
    proc, url, one_time = start_jumbo_up(
        tmp_path / "d", "--router", "--penetration", "0.5", "--no-viewer"
    )
    try:
        c, h = api_session(url, one_time)
        rid = _ready_round(c, h, ["2", *EXCLUDED])
        c.post(f"/api/rounds/{rid}/start", headers=h).raise_for_status()
        _drive(c, h, rid, lambda: _phase(c, rid) == "MOVE", 30, "the move")
        os.kill(_child(proc.pid, "-m server router"), signal.SIGKILL)
        _wait(lambda: not c.get("/api/rigs").json()[0]["online"], 5, "the rig offline")
        _wait(lambda: _round(c, rid)["status"] == "paused", 5, "the round paused")
        _wait(lambda: c.get("/api/rigs").json()[0]["online"], 60, "the link back")
        _wait(lambda: _phase(c, rid) == "PAUSED", 10, "the controller holding")
        st = _round(c, rid)["state"]
        assert st["faults"][0].startswith("lost supervision") and all(v == 0 for v in st["valves"])
        r = c.post(f"/api/rounds/{rid}/resume", headers=h)
        assert r.status_code == 200, r.text
        _finish(c, h, rid, 120)
        kinds = [e["kind"] for e in c.get(f"/api/rounds/{rid}/events").json()]
        assert "supervision_lost" in kinds and kinds.count("hole_drilled") == 1
    finally:
        assert stop(proc) == 0


def _machine(data: Path, **switches: object) -> None:
    """Set the simulated machine's fault switches (``jumbo sim --faults``), atomically."""
    f = data / "rigs" / "r1" / "sim-faults.json"
    tmp = f.with_suffix(".tmp")
    tmp.write_text(json.dumps(switches))
    os.replace(tmp, f)


def _at(c: Any, rid: int, phase: str, hole: str, timeout_s: float) -> dict[str, Any]:
    """Poll (at the state rate) until the rig is in ``phase`` on ``hole``; its state."""
    end = time.monotonic() + timeout_s
    while True:
        d = _round(c, rid)
        st = d["state"] or {}
        if st.get("phase") == phase and st.get("hole") == hole:
            return st  # type: ignore[no-any-return]
        assert d["status"] != "fault", f"fault stop while waiting for {phase}: {st}"
        assert time.monotonic() < end, f"timed out waiting for {phase} of hole {hole}: {st}"
        time.sleep(0.02)


HOLE_PHASES = ("MOVE", "APPROACH", "COLLAR", "DRILL", "RETRACT_DRILL")


def test_estop_in_every_phase_from_the_console_and_on_the_machine(tmp_path: Path) -> None:
    """Row: e-stop pressed during every phase. Hole 1: the console's e-stop in each of its
    phases; hole 2 (and the feeder retract before it): the e-stop button on the machine. Each
    time: the rig in ESTOP with every valve 0 and the console's round ``estop``; resume is
    refused while it is latched; after release, a reset (paused, nothing moves) and resume the
    round goes on from where it stopped. At the end each hole drilled once, in the
    database and in the journal, and every console e-stop in the audit log."""
    data = tmp_path / "d"
    proc, url, one_time = start_jumbo_up(data, "--penetration", "0.5", "--no-viewer")
    try:
        c, h = api_session(url, one_time)
        rid = _ready_round(c, h)
        c.post(f"/api/rounds/{rid}/start", headers=h).raise_for_status()
        plan = [("1", p, "console") for p in HOLE_PHASES]
        plan += [("2", p, "machine") for p in ("RETRACT", *HOLE_PHASES)]
        for hole, phase, how in plan:
            _at(c, rid, phase, hole, 120)
            if how == "console":
                c.post(f"/api/rounds/{rid}/estop", headers=h).raise_for_status()
            else:
                _machine(data, estop=True)
            _wait(
                lambda: _phase(c, rid) == "ESTOP" and _round(c, rid)["status"] == "estop",
                2.0,
                f"e-stop in {phase}",
            )
            d = _round(c, rid)
            assert all(v == 0 for v in d["state"]["valves"]), (phase, d["state"])
            assert d["state"]["faults"] == [
                "console e-stop by admin" if how == "console" else "machine e-stop"
            ]
            # latched: a resume is refused until a deliberate reset, and the reset moves nothing
            assert c.post(f"/api/rounds/{rid}/resume", headers=h).status_code == 409
            if how == "machine":
                r = c.post("/api/rigs/r1/reset", headers=h)
                assert r.status_code == 409 and "still pressed" in r.json()["detail"], r.text
                _machine(data)  # the button released
                _wait(lambda: _round(c, rid)["state"]["machine_ok"], 5.0, "the button released")
            c.post("/api/rigs/r1/reset", headers=h).raise_for_status()
            _wait(lambda: _phase(c, rid) == "PAUSED", 2.0, f"reset in {phase}")
            assert _round(c, rid)["status"] == "paused"
            assert all(v == 0 for v in _round(c, rid)["state"]["valves"])
            c.post(f"/api/rounds/{rid}/resume", headers=h).raise_for_status()
            _wait(lambda: _phase(c, rid) not in ("ESTOP", "PAUSED"), 2.0, f"resume in {phase}")
        _finish(c, h, rid, 240)
        events = c.get(f"/api/rounds/{rid}/events").json()
        estops = [e for e in events if e["kind"] == "estop"]
        assert len(estops) == len(plan)
        drilled = [e["data"]["hole"] for e in events if e["kind"] == "hole_drilled"]
        assert drilled == ["1", "2"] == _journal_drilled(data / "rigs" / "r1" / "r1.journal")
        with sqlite3.connect(data / "jumbo.db") as db:
            who = db.execute(
                "SELECT username FROM audit WHERE action = 'estop' AND round_id = ?", (rid,)
            ).fetchall()
        assert who == [("admin",)] * len(HOLE_PHASES)
        with sqlite3.connect(data / "jumbo.db") as db:
            resets = db.execute("SELECT count(*) FROM audit WHERE action = 'reset'").fetchone()
        assert resets == (len(plan),)
    finally:
        assert stop(proc) == 0


def test_simulator_sensors_frozen_mid_move(tmp_path: Path) -> None:
    """Row: simulator sensors frozen. The machine's encoders freeze while the boom moves (its
    alive counter still counts, so only the safety monitor's follow and stall checks can see it): a fault
    stop, every valve 0, the reason in the console; sensors back and resume → the move is
    planned again from where the boom really is and the hole is drilled."""
    data = tmp_path / "d"
    proc, url, one_time = start_jumbo_up(data, "--penetration", "0.5", "--no-viewer")
    try:
        c, h = api_session(url, one_time)
        rid = _ready_round(c, h, ["2", *EXCLUDED])
        c.post(f"/api/rounds/{rid}/start", headers=h).raise_for_status()
        _at(c, rid, "MOVE", "1", 60)
        time.sleep(1.0)  # the boom under way
        _machine(data, frozen_sensors=True)
        _wait(lambda: _round(c, rid)["status"] == "fault", 5.0, "the fault stop")
        st = _round(c, rid)["state"]
        assert st["phase"] == "FAULT" and all(v == 0 for v in st["valves"]), st
        assert "frozen sensor" in st["faults"][0], st["faults"]
        _machine(data)
        time.sleep(0.5)
        c.post(f"/api/rounds/{rid}/resume", headers=h).raise_for_status()
        _finish(c, h, rid, 120)
        events = c.get(f"/api/rounds/{rid}/events").json()
        faults = [e["data"]["reason"] for e in events if e["kind"] == "fault"]
        assert len(faults) == 1 and "frozen sensor" in faults[0], faults
        assert [e["data"]["hole"] for e in events if e["kind"] == "hole_drilled"] == ["1"]
    finally:
        assert stop(proc) == 0
