"""The order a console start sends the rig: the server's ``sequence`` setting (least boom move
time under the precedences, or the plan's own), with a rig that answers as a ready controller."""

from __future__ import annotations

import json
import threading
from pathlib import Path
from typing import Any

import pytest
from pydantic import ValidationError
from sqlalchemy import select

from controller import wire
from server.db import AuditRow
from server.settings import Settings
from tests.server_fixtures import Served, serve

ROOT = Path(__file__).resolve().parents[2]
SHUFFLED = ["4", "1", "7", "2", "6", "3", "5"]
"""Trælen's holes out of their order: its own order 1-7 is the proven least move time."""


class ReadyRig:
    """Online, machine ready, supervised; every hole reachable; the start's holes kept."""

    def __init__(self) -> None:
        self.started: list[str] = []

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
        return wire.Reply(ok=True)

    def defer(self, job: Any) -> None:
        threading.Thread(target=job).start()

    def close(self) -> None:
        pass


def _start(tmp_path: Path, **settings: object) -> tuple[list[str], str]:
    """Upload Trælen shuffled, check, approve, start; the order the rig got, the audit's note."""
    doc = json.loads((ROOT / "plans" / "traelen.json").read_text())
    by_id = {h["id"]: h for h in doc["holes"]}
    doc["holes"] = [by_id[i] for i in SHUFFLED]
    srv: Served
    for srv in serve(tmp_path / "d", **settings):
        rig = ReadyRig()
        srv.ctx.hub = rig  # type: ignore[assignment]
        c, h = srv.as_("operator")
        r = c.post("/api/plans", files={"file": ("t.json", json.dumps(doc))}, headers=h)
        assert r.status_code == 201, r.text
        rid = c.post("/api/rounds", json={"plan_id": r.json()["id"]}, headers=h).json()["id"]
        c.post(f"/api/rounds/{rid}/check", headers=h).raise_for_status()
        c.post(f"/api/rounds/{rid}/approve", headers=h).raise_for_status()
        r = c.post(f"/api/rounds/{rid}/start", headers=h)
        assert r.status_code == 200 and r.json()["status"] == "running", r.text
        with srv.ctx.db.session() as s:
            note = s.scalars(select(AuditRow.detail).where(AuditRow.action == "start")).one()
        return rig.started, note or ""
    raise AssertionError("no server")


def test_the_start_orders_the_holes_by_move_time_unless_told_to_keep_the_plans(
    tmp_path: Path,
) -> None:
    optimal, note = _start(tmp_path / "a")
    assert optimal == [
        "1",
        "2",
        "3",
        "4",
        "5",
        "6",
        "7",
    ]  # the proven least, whatever the file's order
    assert "least move time" in note and " ".join(optimal) in note
    kept, note = _start(tmp_path / "b", sequence="plan")
    assert kept == SHUFFLED and "the plan's order" in note


@pytest.mark.parametrize(
    ("setting", "says"),
    [
        ({"precedence": "cut,relief;stoping;contour,lifter,bogus"}, "unknown hole type 'bogus'"),
        ({"precedence": "cut;relief"}, "missing"),
        ({"sequence": "fastest"}, "sequence"),
    ],
)
def test_a_bad_order_setting_stops_the_server_naming_it(
    tmp_path: Path, setting: dict[str, str], says: str
) -> None:
    with pytest.raises(ValidationError) as err:
        Settings(data_dir=tmp_path, dev_mode=True, **setting)  # type: ignore[arg-type]
    assert says in str(err.value)
