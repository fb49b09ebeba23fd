"""The order a console start sends the rig: the server's ``sequence`` setting (least boom move
time under the precedences, or the plan's own), with a rig that answers as a ready controller."""

from __future__ import annotations

import json
import logging
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pydantic import ValidationError
from sqlalchemy import select

from controller import wire
from controller.predict import predict_holes, predicted_s
from controller.rig_model import RigModel
from controller.sequencer import HoleTarget
from controller.sequencer.state import face_of
from server.api.rounds import DESCRIBE_TIMEOUT_S
from server.db import AuditRow, RoundRow
from server.link import no_reply
from server.settings import Settings
from tests.server_fixtures import ReadyRig, Served, serve

ROOT = Path(__file__).resolve().parents[2]
SHUFFLED = ["4", "1", "7", "2", "6", "3", "5"]
LEAST = ["1", "3", "2", "4", "5", "6", "7"]
"""Trælen's proven least move time between the joints the round drills from (the feed
reserve's standoff; `jumbo plan check plans/traelen.json` gives the same)."""
"""Trælen's holes out of their order: its own order 1-7 is the proven least move time."""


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
        approved = c.post(f"/api/rounds/{rid}/approve", headers=h).json()["drill_order"]
        r = c.post(f"/api/rounds/{rid}/start", headers=h)
        assert r.status_code == 200 and r.json()["status"] == "running", r.text
        with srv.ctx.db.session() as s:
            note = s.scalars(select(AuditRow.detail).where(AuditRow.action == "start")).one()
        assert rig.started == approved["ids"]  # the order approved is the order sent
        assert approved["text"] in (note or "")
        return rig.started, note or ""
    raise AssertionError("no server")


def test_the_start_orders_the_holes_by_move_time_unless_told_to_keep_the_plans(
    tmp_path: Path,
) -> None:
    optimal, note = _start(tmp_path / "a")
    assert optimal == LEAST  # the proven least, whatever the file's order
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


def test_the_start_sends_the_order_the_round_was_approved_with(tmp_path: Path) -> None:
    """Approved in the least-move-time order, then the server's setting changed to the plan's:
    the start still sends the approved order (what the operator approved is what is drilled)."""
    doc = json.loads((ROOT / "plans" / "traelen.json").read_text())
    by_id = {h["id"]: h for h in doc["holes"]}
    doc["holes"] = [by_id[i] for i in SHUFFLED]
    srv: Served
    for srv in serve(tmp_path / "d"):
        rig = ReadyRig()
        srv.ctx.hub = rig  # type: ignore[assignment]
        c, h = srv.as_("operator")
        pid = c.post("/api/plans", files={"file": ("t.json", json.dumps(doc))}, headers=h).json()
        rid = c.post("/api/rounds", json={"plan_id": pid["id"]}, headers=h).json()["id"]
        c.post(f"/api/rounds/{rid}/check", headers=h).raise_for_status()
        d = c.get(f"/api/rounds/{rid}").json()
        assert d["drill_order"] is None  # nothing approved yet
        approved = c.post(f"/api/rounds/{rid}/approve", headers=h).json()["drill_order"]
        assert approved["ids"] == LEAST
        srv.ctx.settings = srv.ctx.settings.model_copy(update={"sequence": "plan"})
        c.post(f"/api/rounds/{rid}/start", headers=h).raise_for_status()
        assert rig.started == approved["ids"]
        # excluding a hole voids the approval and its order; a new approval orders what is left
        rid2 = c.post("/api/rounds", json={"plan_id": pid["id"]}, headers=h).json()["id"]
        c.post(f"/api/rounds/{rid2}/check", headers=h).raise_for_status()
        c.post(f"/api/rounds/{rid2}/approve", headers=h).raise_for_status()
        d = c.put(f"/api/rounds/{rid2}/excluded", json={"holes": ["4"]}, headers=h).json()
        assert d["status"] == "checked" and d["drill_order"] is None
        again = c.post(f"/api/rounds/{rid2}/approve", headers=h).json()["drill_order"]
        assert again["ids"] == [i for i in SHUFFLED if i != "4"]  # the setting is now the plan's
        c.post(f"/api/rounds/{rid2}/check", headers=h).raise_for_status()  # a new check voids it
        assert c.get(f"/api/rounds/{rid2}").json()["drill_order"] is None
        # a round approved before approvals kept their order (an older server): approve again
        c.post(f"/api/rounds/{rid2}/approve", headers=h).raise_for_status()
        with srv.ctx.db.session() as s:
            row = s.get(RoundRow, rid2)
            assert row is not None and row.drill_order is not None
            row.drill_order = None
        r = c.post(f"/api/rounds/{rid2}/start", headers=h)
        assert r.status_code == 409 and "approve it again" in r.text, r.text


class DescribingRig(ReadyRig):
    """A ready rig that describes itself with ``rig``, as a controller running its own rig
    file (a calibrated one, say) does, and in the paper's mode or not."""

    def __init__(self, rig: RigModel, paper_faithful: bool = False) -> None:
        super().__init__()
        self.rig, self.paper_faithful = rig, paper_faithful

    def command(self, rig_id: str, verb: str, payload: Any = None, timeout_s: float = 5.0) -> Any:
        if verb == "describe":
            said = wire.DescribeReply(
                rig_id=rig_id,
                rig=self.rig.model_dump(mode="json"),
                urdf="",
                paper_faithful=self.paper_faithful,
            )
            return wire.Reply(ok=True, data=said.model_dump(mode="json"))
        return super().command(rig_id, verb, payload, timeout_s)


class DescribeAnswered(ReadyRig):
    """A ready rig whose describe is answered ``answer(rig_id, timeout_s)``: no answer (as the
    server's hub says of a command the rig did not answer in time), or a refusal (as a
    controller older than describe gives)."""

    def __init__(self, answer: Callable[[str, float], wire.Reply]) -> None:
        super().__init__()
        self.answer = answer

    def command(self, rig_id: str, verb: str, payload: Any = None, timeout_s: float = 5.0) -> Any:
        if verb == "describe":
            return self.answer(rig_id, timeout_s)
        return super().command(rig_id, verb, payload, timeout_s)


def _refused(rig_id: str, timeout_s: float) -> wire.Reply:
    return wire.Reply(ok=False, reason="unknown command 'describe'")


def test_an_approval_the_rig_cannot_describe_itself_for_says_why_and_logs_it(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    """No answer to describe within DESCRIBE_TIMEOUT_S: the approval goes on with the console's
    model, and the round's drill order, the round page's text and the server's log say so and
    why; a rig that refuses says its reason."""
    plan = (ROOT / "plans" / "traelen.json").read_text()
    srv: Served
    for srv in serve(tmp_path / "d"):
        c, h = srv.as_("operator")
        for rig, why in (
            (DescribeAnswered(no_reply), f"no reply from rig {{}} within {DESCRIBE_TIMEOUT_S} s"),
            (
                DescribeAnswered(_refused),
                "rig {} did not describe itself: unknown command 'describe'",
            ),
            (ReadyRig(), "rig {}'s description is not a rig's (ValidationError)"),
        ):
            srv.ctx.hub = rig  # type: ignore[assignment]
            r = c.post("/api/plans", files={"file": ("t.json", plan)}, headers=h)
            rnd = c.post("/api/rounds", json={"plan_id": r.json()["id"]}, headers=h).json()
            rid, why = rnd["id"], why.format(rnd["rig_id"])
            c.post(f"/api/rounds/{rid}/check", headers=h).raise_for_status()
            caplog.clear()
            with caplog.at_level(logging.WARNING, logger="jumbo.server"):
                r = c.post(f"/api/rounds/{rid}/approve", headers=h)
            assert r.status_code == 200, r.text
            order = r.json()["drill_order"]
            assert order["model"] == f"the console's model (the rig file's drawing: {why})"
            assert order["ids"] == LEAST
            assert order["predicted_s"] > 0
            logged = [m.getMessage() for m in caplog.records]
            assert f"the approval with the console's model: {why}" in logged, logged
        return
    raise AssertionError("no server")


def _approved_order(srv: Served, plan: str) -> dict[str, Any]:
    """``plan`` uploaded, a round of it checked and approved on the server's hub as it is:
    the drilling order the approval fixed."""
    c, h = srv.as_("operator")
    r = c.post("/api/plans", files={"file": ("t.json", plan)}, headers=h)
    rid = c.post("/api/rounds", json={"plan_id": r.json()["id"]}, headers=h).json()["id"]
    c.post(f"/api/rounds/{rid}/check", headers=h).raise_for_status()
    r = c.post(f"/api/rounds/{rid}/approve", headers=h)
    assert r.status_code == 200, r.text
    return dict(r.json()["drill_order"])


def test_the_approval_orders_and_predicts_with_the_rigs_own_model(tmp_path: Path) -> None:
    """The approval's order and predicted round time use the model the rig describes itself
    with, and say so; a rig that cannot describe itself gets the console's model. Here the
    rig's own expects the rock to drill at half the console's speed: the prediction grows by
    the drilling's time at the console's speed (about 700 s of Trælen's 800-odd)."""
    plan = (ROOT / "plans" / "traelen.json").read_text()
    srv: Served
    for srv in serve(tmp_path / "d"):
        drawing = srv.ctx.rig
        slow = drawing.model_copy(
            update={
                "control": drawing.control.model_copy(
                    update={
                        "expected_penetration_m_s": drawing.control.expected_penetration_m_s / 2
                    }
                )
            }
        )
        orders = {}
        for name, rig in (("console", ReadyRig()), ("own", DescribingRig(slow))):
            srv.ctx.hub = rig  # type: ignore[assignment]
            orders[name] = _approved_order(srv, plan)
        assert orders["console"]["model"].startswith("the console's model")
        assert orders["own"]["model"] == "the rig's own model"
        depth_m = sum(
            float(np.linalg.norm(np.subtract(x["toe"], x["collar"])))
            for x in json.loads(plan)["holes"]
        )
        drilling_s = depth_m / drawing.control.expected_penetration_m_s
        grown = orders["own"]["predicted_s"] - orders["console"]["predicted_s"]
        assert grown == pytest.approx(drilling_s, rel=0.05), (grown, drilling_s)
        return
    raise AssertionError("no server")


def test_a_rig_in_the_papers_mode_is_ordered_and_predicted_as_it_drills(tmp_path: Path) -> None:
    """A controller run ``--paper-faithful`` says so when it describes itself: the approval
    orders its holes from the standoff it drills from (no feed reserve) and predicts its round
    with the paper's sequential phases (``controller/predict.py``), as the rig itself will at
    the start; the round page says which. (Before, the console priced such a rig as an
    overlapped one: some 6 s a hole short on Trælen.)"""
    plan = (ROOT / "plans" / "traelen.json").read_text()
    srv: Served
    for srv in serve(tmp_path / "d"):
        rig = srv.ctx.rig
        orders = {}
        for paper in (False, True):
            srv.ctx.hub = DescribingRig(rig, paper_faithful=paper)  # type: ignore[assignment]
            orders[paper] = _approved_order(srv, plan)
        assert orders[False]["model"] == "the rig's own model"
        assert orders[True]["model"] == "the rig's own model, the paper's Algorithm 1"
        holes = {x["id"]: x for x in json.loads(plan)["holes"]}
        for paper, order in orders.items():
            targets = [
                HoleTarget(str(i), holes[i]["collar"], holes[i]["toe"]) for i in order["ids"]
            ]
            each = predict_holes(rig, targets, np.zeros(6), paper, face=face_of(targets))
            want = predicted_s(rig, each, rig.control.expected_penetration_m_s)
            assert order["predicted_s"] == pytest.approx(want, abs=0.1), (paper, order)
        longer = orders[True]["predicted_s"] - orders[False]["predicted_s"]
        assert longer > 5.0 * len(holes), orders  # the paper's phases, one after another
        return
    raise AssertionError("no server")


def _broken(*args: Any, **kwargs: Any) -> Any:
    raise RuntimeError("the solver fell over")


def test_the_check_shows_the_order_and_the_approval_fixes_that_order(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The operator sees the drilling order and its boom move time at the check, before
    approving; the approval fixes what was shown (not a second solve, which for a big face
    need not find the same order), unless the holes left out have changed since."""
    import server.api.rounds as rounds_api

    solves: list[list[str]] = []
    solve = rounds_api.sequence_holes

    def counted(rig: RigModel, ids: list[str], *a: Any, **k: Any) -> Any:
        solves.append(list(ids))
        return solve(rig, ids, *a, **k)

    monkeypatch.setattr(rounds_api, "sequence_holes", counted)
    doc = json.loads((ROOT / "plans" / "traelen.json").read_text())
    by_id = {h["id"]: h for h in doc["holes"]}
    doc["holes"] = [by_id[i] for i in SHUFFLED]
    srv: Served
    for srv in serve(tmp_path / "d"):
        srv.ctx.hub = ReadyRig()  # type: ignore[assignment]
        c, h = srv.as_("operator")
        pid = c.post("/api/plans", files={"file": ("t.json", json.dumps(doc))}, headers=h).json()
        rid = c.post("/api/rounds", json={"plan_id": pid["id"]}, headers=h).json()["id"]
        assert c.get(f"/api/rounds/{rid}").json()["check_order"] is None  # not checked yet
        d = c.post(f"/api/rounds/{rid}/check", headers=h).json()
        shown = d["check_order"]
        assert shown["ids"] == LEAST and len(solves) == 1
        assert "drilling order (least move time" in shown["text"]
        assert shown["move_s"] <= shown["plan_order_move_s"]
        approved = c.post(f"/api/rounds/{rid}/approve", headers=h).json()["drill_order"]
        assert len(solves) == 1  # the order shown is the order approved
        assert {k: approved[k] for k in shown} == shown
        assert approved["predicted_s"] > 0
        # a hole left out after the check: the approval orders what is left
        c.put(f"/api/rounds/{rid}/excluded", json={"holes": ["4"]}, headers=h).raise_for_status()
        again = c.post(f"/api/rounds/{rid}/approve", headers=h).json()["drill_order"]
        assert len(solves) == 2 and "4" not in again["ids"] and len(again["ids"]) == 6
        # the order settings changed since the check (a restarted server): solved again
        c.put(f"/api/rounds/{rid}/excluded", json={"holes": []}, headers=h).raise_for_status()
        srv.ctx.settings = srv.ctx.settings.model_copy(update={"sequence": "plan"})
        kept = c.post(f"/api/rounds/{rid}/approve", headers=h).json()["drill_order"]
        assert len(solves) == 3 and kept["ids"] == SHUFFLED
        # the precedence changed since the check: solved again
        srv.ctx.settings = srv.ctx.settings.model_copy(
            update={
                "sequence": "optimal",
                "precedence": "cut,relief,stoping;contour,lifter,undefined",
            }
        )
        c.post(f"/api/rounds/{rid}/check", headers=h).raise_for_status()
        assert len(solves) == 4
        srv.ctx.settings = srv.ctx.settings.model_copy(update={"precedence": ""})
        c.post(f"/api/rounds/{rid}/approve", headers=h).raise_for_status()
        assert len(solves) == 5
        # the default's ranks written out are the default: the check's order is kept
        c.post(f"/api/rounds/{rid}/check", headers=h).raise_for_status()
        assert len(solves) == 6
        srv.ctx.settings = srv.ctx.settings.model_copy(
            update={"precedence": "cut,relief;stoping,undefined;contour,lifter"}
        )
        c.post(f"/api/rounds/{rid}/approve", headers=h).raise_for_status()
        assert len(solves) == 6
        # the rig restarted with another model (calibrated again) since the check: solved again
        c.post(f"/api/rounds/{rid}/check", headers=h).raise_for_status()
        assert len(solves) == 7
        other = srv.ctx.rig.model_copy(
            update={"control": srv.ctx.rig.control.model_copy(update={"approach_fast_m_s": 0.14})}
        )
        srv.ctx.hub = DescribingRig(other)  # type: ignore[assignment]
        c.post(f"/api/rounds/{rid}/approve", headers=h).raise_for_status()
        assert len(solves) == 8
        # a solver that fails at the check: the check stands, the approval solves
        monkeypatch.setattr(rounds_api, "sequence_holes", _broken)
        d = c.post(f"/api/rounds/{rid}/check", headers=h).json()
        assert d["status"] == "checked" and d["check_order"] is None and d["holes"][0]["reachable"]
        monkeypatch.setattr(rounds_api, "sequence_holes", counted)
        c.post(f"/api/rounds/{rid}/approve", headers=h).raise_for_status()
        assert len(solves) == 9
        srv.ctx.settings = srv.ctx.settings.model_copy(update={"sequence": "plan"})
        # a check with holes left out orders only the others
        d = c.post(f"/api/rounds/{rid}/check", headers=h).json()
        assert d["drill_order"] is None and d["check_order"]["ids"] == SHUFFLED
        c.put(f"/api/rounds/{rid}/excluded", json={"holes": ["2", "5"]}, headers=h)
        d = c.post(f"/api/rounds/{rid}/check", headers=h).json()
        assert d["check_order"]["ids"] == [i for i in SHUFFLED if i not in ("2", "5")]
