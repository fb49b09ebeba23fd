"""The round's checklist says what is true now: a rig latched in e-stop or fault is not "ready",
and approve and start are refused naming it until the reset."""

from __future__ import annotations

from pathlib import Path

from controller import wire
from tests.server_fixtures import ReadyRig, Served, serve

ROOT = Path(__file__).resolve().parents[2]


class LatchedRig(ReadyRig):
    """A ready machine whose controller holds a latched stop (its phase), until ``phase`` is
    set back to IDLE (the reset)."""

    def __init__(self) -> None:
        super().__init__()
        self.phase = "ESTOP"

    def state(self, rig_id: str, max_age_s: float = 2.0) -> wire.State:
        return super().state(rig_id, max_age_s).model_copy(update={"phase": self.phase})


def test_a_latched_rig_is_not_ready_until_its_reset(tmp_path: Path) -> None:
    srv: Served
    for srv in serve(tmp_path / "d"):
        rig = LatchedRig()
        srv.ctx.hub = rig  # type: ignore[assignment]
        c, h = srv.as_("operator")
        raw = (ROOT / "plans" / "traelen.json").read_bytes()
        pid = c.post("/api/plans", files={"file": ("t.json", raw)}, headers=h).json()["id"]
        rid = c.post("/api/rounds", json={"plan_id": pid}, headers=h).json()["id"]
        d = c.post(f"/api/rounds/{rid}/check", headers=h).json()
        machine = next(i for i in d["checklist"] if i["key"] == "machine")
        assert not machine["ok"] and machine["text"] == "rig r1 latched in ESTOP: reset it first"
        r = c.post(f"/api/rounds/{rid}/approve", headers=h)
        assert r.status_code == 409 and "latched in ESTOP: reset it first" in r.text
        rig.phase = "FAULT"
        d = c.get(f"/api/rounds/{rid}").json()
        assert "latched in FAULT" in next(
            i["text"] for i in d["checklist"] if i["key"] == "machine"
        )
        rig.phase = "IDLE"  # reset
        d = c.get(f"/api/rounds/{rid}").json()
        assert next(i for i in d["checklist"] if i["key"] == "machine")["ok"]
        assert c.post(f"/api/rounds/{rid}/approve", headers=h).json()["status"] == "approved"
