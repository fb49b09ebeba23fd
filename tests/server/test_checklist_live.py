"""The round's checklist says what is true now: a rig latched in e-stop or fault is named so (not
"e-stop released"), until the reset. (Approving meanwhile is allowed; the rig refuses the
start until the reset: tests/system/test_server_rig.py.)"""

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
        assert machine["text"] == (
            "machine ready, but rig r1 holds a latched ESTOP: reset it before the start"
        )
        rig.phase = "FAULT"
        d = c.get(f"/api/rounds/{rid}").json()
        text = next(i["text"] for i in d["checklist"] if i["key"] == "machine")
        assert "holds a latched FAULT" in text and "e-stop released" not in text
        rig.phase = "IDLE"  # reset
        d = c.get(f"/api/rounds/{rid}").json()
        text = next(i["text"] for i in d["checklist"] if i["key"] == "machine")
        assert text == "machine ready: e-stop released, auto mode, CAN feedback fresh"
