"""The server against a real rig: hub, simulated rig and controller as processes, the server's
Zenoh link to them, a real SQLite file. A short two-hole plan at real time (about a minute)."""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from sqlalchemy import select

from controller.plans import dump_plan
from jumbo.processes import RigProcesses
from server.db import AuditRow, EventRow
from tests.conftest import short_plan
from tests.server_fixtures import Served, serve

# a whole rig as real-time processes: one such test at a time (tests/conftest.py)
pytestmark = pytest.mark.realtime

PLAN = short_plan(2, 0.5)


@pytest.fixture
def live(tmp_path: Path) -> Iterator[tuple[Served, RigProcesses, Path]]:
    plan_file = tmp_path / "plan.json"
    plan_file.write_text(dump_plan(PLAN, "json"))
    # The server runs inside this pytest worker, whose other threads (the test client, the
    # other worker's load on two cores) can hold its heartbeat thread past the rig file's 0.5 s:
    # a CI run once paused the round on "no heartbeat for 0.5 s". Supervision is not what this
    # file tests (tests/system/test_fault_matrix.py does, with the server as its own process), so it
    # gets 2 s here.
    rp = RigProcesses(
        plan_file, tmp_path / "rig", supervision_timeout_s=2.0, insecure=True, face_scan=True
    )
    rp.start_all()
    try:
        yield from (
            (srv, rp, plan_file)
            for srv in serve(
                tmp_path / "data",
                connect_rigs=True,
                zenoh_connect=(rp.zenoh_endpoint,),
                sim_as_drilled={"r1": rp.as_drilled},
                sim_face_scan={"r1": rp.face_scan_file},
                face_plan=plan_file,
            )
        )
    finally:
        rp.stop()


def _wait(cond, timeout_s: float, what: str) -> None:  # type: ignore[no-untyped-def]
    end = time.monotonic() + timeout_s
    while not cond():
        assert time.monotonic() < end, f"timed out waiting for {what}"
        time.sleep(0.2)


def test_a_round_from_upload_to_report_through_the_real_rig(
    live: tuple[Served, RigProcesses, Path],
) -> None:
    srv, _rp, plan_file = live
    c, h = srv.as_("operator")
    _wait(lambda: c.get("/api/rigs").json()[0]["online"], 30, "the rig online")
    desc = c.get("/api/rigs/r1").json()
    assert "<robot" in desc["urdf"]
    plan = c.post(
        "/api/plans", files={"file": ("p.json", plan_file.read_bytes())}, headers=h
    ).json()
    rnd = c.post("/api/rounds", json={"plan_id": plan["id"]}, headers=h).json()
    rid = rnd["id"]
    d = c.post(f"/api/rounds/{rid}/check", headers=h).json()
    assert d["status"] == "checked" and all(x["reachable"] for x in d["holes"])
    assert d["move_total_s"] > 0
    _wait(lambda: c.get(f"/api/rounds/{rid}").json()["ready"], 30, "the checklist (machine ready)")
    d = c.post(f"/api/rounds/{rid}/approve", headers=h).json()
    assert d["status"] == "approved" and d["approved_by"] == "olga"
    approved_s = d["drill_order"]["predicted_s"]  # the round's time, before the start
    assert d["drill_order"]["model"].startswith("the rig's own model")  # as it described itself
    r = c.post(f"/api/rounds/{rid}/start", headers=h)
    assert r.status_code == 200 and r.json()["status"] == "running", r.text
    assert c.post(f"/api/rounds/{rid}/start", headers=h).status_code == 409  # not twice
    # a browser connecting now gets the round as it is, then live state
    with c.websocket_connect(f"/api/rounds/{rid}/live") as ws:
        snap = ws.receive_json()
        assert snap["type"] == "snapshot" and snap["round"]["status"] == "running"
        kinds = set()
        for _ in range(40):
            kinds.add(ws.receive_json()["type"])
            if "state" in kinds:
                break
        assert "state" in kinds
    _wait(
        lambda: any(x["status"] == "drilling" for x in c.get(f"/api/rounds/{rid}").json()["holes"]),
        60,
        "the first hole",
    )
    assert c.post(f"/api/rounds/{rid}/pause", headers=h).json()["status"] == "paused"
    _wait(lambda: c.get(f"/api/rounds/{rid}").json()["state"]["phase"] == "PAUSED", 5, "pause")
    assert c.post(f"/api/rounds/{rid}/resume", headers=h).json()["status"] == "running"
    # supervision lost and back (a link restored): the rig holds; a resume sent the moment the
    # heartbeat goes out again, before the rig has heard it, waits for the rig instead of being
    # refused (without the wait: "no supervision: the server's heartbeat is 2.x s old")
    srv.ctx.hub.supervise(False)
    _wait(lambda: c.get(f"/api/rounds/{rid}").json()["status"] == "paused", 10, "the hold")
    assert c.get(f"/api/rounds/{rid}").json()["state"]["faults"][0].startswith("lost supervision")
    srv.ctx.hub.supervise(True)
    r = c.post(f"/api/rounds/{rid}/resume", headers=h)
    assert r.status_code == 200 and r.json()["status"] == "running", r.text
    _wait(lambda: c.get(f"/api/rounds/{rid}").json()["status"] == "finished", 150, "the end")
    d = c.get(f"/api/rounds/{rid}").json()
    assert [x["status"] for x in d["holes"]] == ["drilled", "drilled"]
    assert all(x["e_m"] is not None and x["e_m"] < 0.05 for x in d["holes"])  # the rig's own FK
    assert d["as_drilled_source"] == "simulated scanner (the simulator's truth)"
    rep = c.get(f"/api/rounds/{rid}/report?format=json").json()
    assert [x["id"] for x in rep["holes"]] == ["1", "2"] and rep["summary"][
        "mean_e"
    ] < 0.08  # uncalibrated machine
    with srv.ctx.db.session() as s:
        kinds = s.scalars(select(EventRow.kind).where(EventRow.round_id == rid)).all()
        audit = s.scalars(select(AuditRow.action).order_by(AuditRow.at, AuditRow.id)).all()
        started = s.scalars(
            select(EventRow.data).where(EventRow.round_id == rid, EventRow.kind == "round_started")
        ).one()
        note = s.scalars(select(AuditRow.detail).where(AuditRow.action == "start")).one()
    assert kinds.count("hole_drilled") == 2 and "round_finished" in kinds
    assert audit == ["create", "approve", "start", "pause", "resume", "resume"]
    # the simulated scanner's scan reached the rig with the holes, signed, within its clearance
    assert all(abs(x["rock_along_m"]) < 0.3 for x in started["holes"]), started["holes"]
    # the start chose the order (least boom travel) and says so; the rig drilled it in that order
    assert note.startswith(
        "2 holes, face scanned (2 on the scan); drilling order (least move time, proven (Held-Karp)): "
    ), note
    order = note.split("): ")[1].split(";")[0].split()
    assert sorted(order) == ["1", "2"] and [h["id"] for h in started["holes"]] == order
    assert started["predicted_s"] > 0
    # the approval's prediction (the server's, from the drawing, with the scan it will send) is
    # the rig's own at the start (its model, its scan values, from where the boom stood)
    assert approved_s == pytest.approx(started["predicted_s"], rel=0.02), (approved_s, started)
    r = c.post("/api/rigs/r1/estop", headers=h)
    assert r.status_code == 200
    _wait(lambda: c.get("/api/rigs").json()[0]["state"]["phase"] == "ESTOP", 5, "the e-stop")


def test_estop_then_abort_then_reset_and_a_new_round_starts(
    live: tuple[Served, RigProcesses, Path],
) -> None:
    """The way out of an e-stop mid-round: abort is accepted under the latched e-stop and ends
    the round (the journal says so: no restart brings it back), the reset leaves the rig idle,
    and a new round starts."""
    srv, rp, plan_file = live
    c, h = srv.as_("operator")
    _wait(lambda: c.get("/api/rigs").json()[0]["online"], 30, "the rig online")
    plan = c.post(
        "/api/plans", files={"file": ("p.json", plan_file.read_bytes())}, headers=h
    ).json()

    def ready_round() -> int:
        rid = int(c.post("/api/rounds", json={"plan_id": plan["id"]}, headers=h).json()["id"])
        c.post(f"/api/rounds/{rid}/check", headers=h).raise_for_status()
        _wait(lambda: c.get(f"/api/rounds/{rid}").json()["ready"], 30, "the checklist")
        c.post(f"/api/rounds/{rid}/approve", headers=h).raise_for_status()
        return rid

    first = ready_round()
    assert c.post(f"/api/rounds/{first}/start", headers=h).json()["status"] == "running"
    _wait(lambda: c.get("/api/rigs").json()[0]["state"]["phase"] == "MOVE", 30, "the move")
    assert c.post("/api/rigs/r1/estop", headers=h).status_code == 200
    _wait(lambda: c.get("/api/rigs").json()[0]["state"]["phase"] == "ESTOP", 5, "the e-stop")
    # a pause lifts no stop: the round still says estop, as the rig does
    assert c.post(f"/api/rounds/{first}/pause", headers=h).json()["status"] == "estop"
    assert c.post(f"/api/rounds/{first}/abort", headers=h).json()["status"] == "aborted"
    st = c.get("/api/rigs").json()[0]["state"]
    assert st["phase"] == "ESTOP"  # still latched: the abort moved nothing and reset nothing
    second = ready_round()
    r = c.post(f"/api/rounds/{second}/start", headers=h)
    assert r.status_code == 409 and "reset it first" in r.json()["detail"], r.text
    r = c.post("/api/rigs/r1/reset", headers=h)
    assert r.status_code == 200 and r.json()["phase"] == "ABORTED", r.text
    assert "round_aborted" in rp.journal.read_text()
    r = c.post(f"/api/rounds/{second}/start", headers=h)
    assert r.status_code == 200 and r.json()["status"] == "running", r.text
    _wait(
        lambda: c.get("/api/rigs").json()[0]["state"]["round_id"] == r.json()["rig_round"], 5, "it"
    )
    assert c.post(f"/api/rounds/{second}/abort", headers=h).json()["status"] == "aborted"
    with srv.ctx.db.session() as s:
        audit = s.scalars(select(AuditRow.action).order_by(AuditRow.at, AuditRow.id)).all()
    assert [a for a in audit if a in ("estop", "abort", "reset", "start")] == [
        "start",
        "estop",
        "abort",
        "reset",
        "start",
        "abort",
    ]
