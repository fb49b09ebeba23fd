"""Live tolerance on the console's side: before a round, the holes the registration alone cannot
hold within their type's tolerance are flagged on its detail; the start gives the rig every
hole's tolerance and registration σ; the rig's verdict at contact shows on the hole."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from sqlalchemy import select

from controller import wire
from controller.plans import load_plan
from controller.sequencer import HoleTarget
from controller.sequencer.phases import collared
from controller.tolerance import DEFAULT_TOLERANCES_M, HOLD_SIGMAS
from server.db import AuditRow
from server.ingest import Ingest
from tests.server_fixtures import ReadyRig, Served, serve

ROOT = Path(__file__).resolve().parents[2]


def test_the_face_demo_survey_cannot_hold_its_outer_contour_and_the_start_says_so(
    tmp_path: Path,
) -> None:
    plan = load_plan(ROOT / "plans" / "face-demo.json")
    types = {h.id: h.type for h in plan.holes}
    srv: Served
    for srv in serve(tmp_path / "d"):
        rig = ReadyRig()
        srv.ctx.hub = rig  # type: ignore[assignment]
        c, h = srv.as_("operator")
        raw = (ROOT / "plans" / "face-demo.json").read_bytes()
        pid = c.post("/api/plans", files={"file": ("f.json", raw)}, headers=h).json()["id"]
        survey = (ROOT / "plans" / "face-demo-survey.json").read_bytes()
        r = c.post("/api/surveys", content=survey, headers=h | {"content-type": "application/json"})
        sid = r.json()["id"]
        sigma = {
            s["id"]: s["sigma_m"]
            for s in c.get(f"/api/surveys/{sid}/uncertainty?plan_id={pid}").json()
        }
        rid = c.post("/api/rounds", json={"plan_id": pid, "survey_id": sid}, headers=h).json()["id"]
        d = c.post(f"/api/rounds/{rid}/check", headers=h).json()
        flagged = {x["id"] for x in d["holes"] if x["cannot_hold"]}
        expected = {i for i, s in sigma.items() if HOLD_SIGMAS * s > DEFAULT_TOLERANCES_M[types[i]]}
        assert flagged == expected and len(flagged) == 21, sorted(flagged)
        assert {types[i].value for i in flagged} <= {"contour", "lifter"}
        one = next(x for x in d["holes"] if x["id"] in flagged)
        assert f"{sigma[one['id']] * 1e3:.1f} mm (1σ)" in one["cannot_hold"]
        assert all(x["verdict"] is None for x in d["holes"])

        # not approved with them unless the operator accepts them, by name in the audit
        (item,) = [i for i in d["checklist"] if i["key"] == "holdable"]
        assert not item["ok"] and item["text"].startswith("21 hole(s) the registration cannot")
        assert not d["ready"]
        assert sorted(item["holes"]) == sorted(flagged)
        for body in (None, {"accept_unheld": None}):
            r = c.post(f"/api/rounds/{rid}/approve", json=body, headers=h)
            assert r.status_code == 409 and "cannot hold within their tolerance" in r.text, r.text
        for bad in ("yes", True):
            r = c.post(f"/api/rounds/{rid}/approve", json={"accept_unheld": bad}, headers=h)
            assert r.status_code == 422, r.text
        some = sorted(flagged)[1:]  # one the operator did not see (another's change meanwhile)
        r = c.post(f"/api/rounds/{rid}/approve", json={"accept_unheld": some}, headers=h)
        assert r.status_code == 409 and "'holdable' item now names" in r.text, r.text
        assert c.get(f"/api/rounds/{rid}").json()["status"] == "checked"
        r = c.post(f"/api/rounds/{rid}/approve", json={"accept_unheld": item["holes"]}, headers=h)
        assert r.status_code == 200 and r.json()["status"] == "approved", r.text
        d = r.json()
        assert d["ready"] and sorted(d["drill_order"]["accepted_unheld"]) == sorted(flagged)
        (item,) = [i for i in d["checklist"] if i["key"] == "holdable"]
        assert item["ok"] and "accepted at the approval" in item["text"]
        with srv.ctx.db.session() as db:
            said = db.scalars(select(AuditRow.detail).where(AuditRow.action == "approve")).one()
        assert "accepted 21 hole(s) that cannot be held" in said, said
        r = c.post(f"/api/rounds/{rid}/start", headers=h)
        assert r.status_code == 200, r.text
        assert len(rig.start_holes) == len(plan.holes)
        for sent in rig.start_holes:
            assert sent["tolerance_m"] == DEFAULT_TOLERANCES_M[types[sent["id"]]]
            assert sent["registration_sigma_m"] == sigma[sent["id"]]

        # the rig's verdict at contact, made by the controller's own function, shows on the hole
        srv.ctx.hub = None  # the rig's events through the server's ingestion, as Zenoh hands them
        ingest = Ingest(srv.ctx)
        crid = r.json()["rig_round"]
        x = next(x for x in d["holes"] if x["id"] in flagged)
        sent = next(hl for hl in rig.start_holes if hl["id"] == x["id"])
        hole = HoleTarget.of(wire.HoleIn.model_validate(sent))
        front = np.array(hole.collar_m) + [0.0, 0.0, 0.005]  # 5 mm off: within 2σ's reach of 3 cm
        evs: list[wire.EventData] = [
            wire.RoundStarted(round=crid, holes=()),
            wire.HoleStarted(hole=hole.id, joints=(0.0,) * 6, move_s=5.0),
            collared(hole, front, 1.0),
        ]
        for seq, data in enumerate(evs, start=1):
            ingest.on_event(
                wire.Event(
                    rig_id="r1",
                    boot="b1",
                    seq=seq,
                    kind=data.kind,
                    t_s=float(seq),
                    data=data.model_dump(),
                )
            )
        after = c.get(f"/api/rounds/{rid}").json()
        got = next(y for y in after["holes"] if y["id"] == hole.id)
        assert got["verdict"] == "at risk" and got["e_m"] == pytest.approx(0.005)
