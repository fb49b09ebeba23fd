"""A real rig's face scan through the console: uploaded for a round (rig frame, or the survey
scanner's own), read in a worker, kept as it came, and what it says on each hole's axis sent
with the holes at the start; bad files refused naming the file, with nothing changed."""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import pytest
from sqlalchemy import func, select

from controller import wire
from controller.approval import holes_digest
from controller.facescan import load_scan, scan_fields
from controller.plans import load_plan
from controller.rig_model import load_rig
from controller.survey import load_survey, plan_to_rig, register
from server.db import FaceScanRow
from sim.face import build_face
from sim.params import load_params
from sim.scan import face_scan, write_scan
from tests.server_fixtures import ReadyRig, Served, serve

ROOT = Path(__file__).resolve().parents[2]
PLANS = ROOT / "plans"


def _scan_of(plan_path: Path, tmp: Path, survey: Path | None = None) -> tuple[Path, np.ndarray]:
    """The simulated scanner's PLY of the plan's rough face (rig frame), and its points."""
    plan = load_plan(plan_path)
    if survey is not None:
        plan = plan_to_rig(plan, register(load_survey(survey), load_rig(), "s"))
    rock = build_face(plan.collars_m(), plan.toes_m(), "rough", load_params().face, 3)
    path = write_scan(tmp / "face.ply", face_scan(rock, 0.025, 0.005, 3))
    return path, load_scan(path)


def _ply(points: np.ndarray) -> bytes:
    out = io.BytesIO()
    out.write(f"ply\nformat ascii 1.0\nelement vertex {len(points)}\n".encode())
    out.write(b"property double x\nproperty double y\nproperty double z\nend_header\n")
    for p in points:
        out.write(f"{p[0]:.6f} {p[1]:.6f} {p[2]:.6f}\n".encode())
    return out.getvalue()


def _wall(x_m: float) -> np.ndarray:
    """A flat rock face at ``x = x_m`` (rig frame), a point every 2 cm."""
    ys, zs = np.meshgrid(np.arange(-3.0, 3.0, 0.02), np.arange(0.0, 5.0, 0.02))
    return np.column_stack([np.full(ys.size, x_m), ys.ravel(), zs.ravel()])


def _traelen_round(srv: Served) -> int:
    """A round of the Trælen plan (rig frame), uploaded as the operator: its id."""
    c, h = srv.as_("operator")
    raw = (PLANS / "traelen.json").read_bytes()
    pid = c.post("/api/plans", files={"file": ("t.json", raw)}, headers=h).json()["id"]
    return int(c.post("/api/rounds", json={"plan_id": pid}, headers=h).json()["id"])


def _scans(srv: Served) -> int:
    with srv.ctx.db.session() as s:
        return int(s.scalar(select(func.count(FaceScanRow.id))) or 0)


def test_a_rig_frame_scan_reaches_the_rig_with_the_holes_and_voids_the_approval(
    tmp_path: Path,
) -> None:
    scan, points = _scan_of(PLANS / "traelen.json", tmp_path)
    plan = load_plan(PLANS / "traelen.json")
    expected = scan_fields(points, [(h.id, h.collar, h.toe) for h in plan.holes])
    srv: Served
    for srv in serve(tmp_path / "d"):
        rig = ReadyRig()
        srv.ctx.hub = rig  # type: ignore[assignment]
        c, h = srv.as_("operator")
        rid = _traelen_round(srv)
        c.post(f"/api/rounds/{rid}/check", headers=h).raise_for_status()
        assert c.post(f"/api/rounds/{rid}/approve", headers=h).json()["status"] == "approved"
        files = {"file": ("face.ply", scan.read_bytes())}
        v, vh = srv.as_("viewer")
        assert v.post(f"/api/rounds/{rid}/face-scan", files=files, headers=vh).status_code == 403
        r = c.post(f"/api/rounds/{rid}/face-scan", files=files, headers=h)
        assert r.status_code == 200, r.text
        d = r.json()
        assert d["status"] == "checked" and d["approved_by"] is None  # approve it again
        assert d["drill_order"] is None  # and the order with it
        fs = d["face_scan"]
        assert fs["holes_on_scan"] == 7 and fs["n_points"] == len(points) and fs["frame"] == "rig"
        c.post(f"/api/rounds/{rid}/approve", headers=h).raise_for_status()
        r = c.post(f"/api/rounds/{rid}/start", headers=h)
        assert r.status_code == 200, r.text
        for sent in rig.start_holes:
            assert sent["rock_along_m"] == expected[sent["id"]]["rock_along_m"]
            assert sent["slope_deg"] == expected[sent["id"]]["slope_deg"]
            assert sent.get("downslope") == expected[sent["id"]].get("downslope")
        assert any(sent.get("downslope") for sent in rig.start_holes)
        # the rig digests the holes as its messages, the server digested them as it stored them
        as_read = [wire.HoleIn.model_validate(sent) for sent in rig.start_holes]
        assert holes_digest(as_read) == holes_digest(rig.start_holes)
        # once the round has started, its scan is what it was
        r = c.post(f"/api/rounds/{rid}/face-scan", files=files, headers=h)
        assert r.status_code == 409 and _scans(srv) == 1


def test_a_scan_in_the_scanners_frame_is_placed_by_the_rounds_survey(tmp_path: Path) -> None:
    """The face demo (a site plan): the scan as the survey's scanner took it, in its own frame,
    gives each hole what the same points in the rig frame give."""
    survey_path = PLANS / "face-demo-survey.json"
    _, rig_points = _scan_of(PLANS / "face-demo.json", tmp_path, survey_path)
    reg = register(load_survey(survey_path), load_rig(), "s")
    T = np.linalg.inv(reg.rig_fit.T)  # rig → scanner
    in_scanner = rig_points @ T[:3, :3].T + T[:3, 3]
    plan = plan_to_rig(load_plan(PLANS / "face-demo.json"), reg)
    expected = scan_fields(rig_points, [(h.id, h.collar, h.toe) for h in plan.holes])
    srv: Served
    for srv in serve(tmp_path / "d"):
        c, h = srv.as_("operator")
        raw = (PLANS / "face-demo.json").read_bytes()
        pid = c.post("/api/plans", files={"file": ("f.json", raw)}, headers=h).json()["id"]
        survey = survey_path.read_bytes()
        sid = c.post(
            "/api/surveys", content=survey, headers=h | {"content-type": "application/json"}
        ).json()["id"]
        rid = c.post("/api/rounds", json={"plan_id": pid, "survey_id": sid}, headers=h).json()["id"]
        files = {"file": ("scanner.ply", _ply(in_scanner))}
        # read as if in the rig frame, the scanner's points miss every hole: refused, named
        r = c.post(f"/api/rounds/{rid}/face-scan?frame=rig", files=files, headers=h)
        assert r.status_code == 422 and r.json()["source"] == "scanner.ply", r.text
        assert "none of the round's 74 holes" in r.json()["problems"][0]["message"]
        assert _scans(srv) == 0
        r = c.post(f"/api/rounds/{rid}/face-scan?frame=scanner", files=files, headers=h)
        assert r.status_code == 200, r.text
        assert r.json()["face_scan"]["holes_on_scan"] == sum(
            f["rock_along_m"] is not None for f in expected.values()
        )
        with srv.ctx.db.session() as s:
            row = s.scalars(select(FaceScanRow)).one()
            assert row.source == files["file"][1]  # kept as it came
            for hid, f in expected.items():
                got = row.holes[hid]["rock_along_m"]
                if f["rock_along_m"] is None:
                    assert got is None
                else:
                    assert got == pytest.approx(f["rock_along_m"], abs=2e-4), hid


@pytest.mark.parametrize(
    ("name", "raw", "says"),
    [
        ("notes.txt", b"this is not a scan", "not a PLY file"),
        ("empty.ply", b"", "not a PLY file"),
        ("cut.ply", b"ply\nformat binary_little_endian 1.0\nelement vertex 9\n", "trimesh"),
        (
            "nan.ply",
            b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n"
            b"property float z\nend_header\nnan 0 0\n",
            "1 of its 1 are not",
        ),
        ("far.ply", _ply(np.array([[50.0, 50.0, 50.0]] * 10)), "none of the round's 7 holes"),
        # a flat rock 0.2-0.5 m beyond Trælen's collars: the rig would refuse to start on it
        ("hollow.ply", _ply(_wall(11.5)), "the scanned rock is 0."),
    ],
)
def test_a_bad_scan_is_refused_naming_the_file_and_nothing_changes(
    tmp_path: Path, name: str, raw: bytes, says: str
) -> None:
    srv: Served
    for srv in serve(tmp_path / "d"):
        c, h = srv.as_("operator")
        plan = (PLANS / "traelen.json").read_bytes()
        pid = c.post("/api/plans", files={"file": ("t.json", plan)}, headers=h).json()["id"]
        rid = c.post("/api/rounds", json={"plan_id": pid}, headers=h).json()["id"]
        before = c.get(f"/api/rounds/{rid}").json()
        r = c.post(f"/api/rounds/{rid}/face-scan", files={"file": (name, raw)}, headers=h)
        assert r.status_code == 422, r.text
        body = r.json()
        assert body["source"] == name and says in json.dumps(body, ensure_ascii=False), body
        assert c.get(f"/api/rounds/{rid}").json() == before and _scans(srv) == 0
        if name == "hollow.ply":  # every refused hole named, with the rig's bounds
            holes = {p["hole"] for p in body["problems"]}
            assert holes and holes <= {"1", "2", "3", "4", "5", "6", "7"}
            assert all("+0.15 m (the creep zone" in p["message"] for p in body["problems"])
        r = c.post(
            f"/api/rounds/{rid}/face-scan?frame=scanner", files={"file": (name, raw)}, headers=h
        )
        assert r.status_code == 409 and "needs the round's survey" in r.text


def test_the_check_names_the_holes_the_simulated_rock_would_refuse_at_the_start(
    tmp_path: Path,
) -> None:
    """Under ``jumbo up`` the rig's rock is the simulator's, scanned by its scanner. Where it
    stands beyond the creep zone from a plan's collars (a plan for another face, or this one
    above 1.2 m 0.4 m farther back), the rig refuses the start: the check says so first, hole
    by hole, so the round is not approved to be refused; with those holes left out it is
    approved and started, and the rest start with their scanned rock."""
    _, points = _scan_of(PLANS / "traelen.json", tmp_path)
    moved = points.copy()
    moved[moved[:, 2] > 1.2, 0] += 0.4
    scan = write_scan(tmp_path / "moved.ply", moved)
    srv: Served
    for srv in serve(tmp_path / "d", sim_face_scan={"r1": scan}):
        rig = ReadyRig()
        srv.ctx.hub = rig  # type: ignore[assignment]
        c, h = srv.as_("operator")
        rid = _traelen_round(srv)
        d = c.post(f"/api/rounds/{rid}/check", headers=h).json()
        refused = {x["id"]: x["reason"] for x in d["holes"] if not x["reachable"]}
        assert sorted(refused) == ["1", "2", "3"], refused
        assert all(r.startswith("face scan: the scanned rock is 0.") for r in refused.values())
        (item,) = [i for i in d["checklist"] if i["key"] == "reachable"]
        assert not item["ok"] and "3 hole(s) unreachable" in item["text"]
        assert c.post(f"/api/rounds/{rid}/approve", headers=h).status_code == 409
        assert rig.started == []
        r = c.put(f"/api/rounds/{rid}/excluded", json={"holes": ["1", "2", "3"]}, headers=h)
        assert r.status_code == 200, r.text
        c.post(f"/api/rounds/{rid}/check", headers=h).raise_for_status()
        assert c.post(f"/api/rounds/{rid}/approve", headers=h).json()["status"] == "approved"
        r = c.post(f"/api/rounds/{rid}/start", headers=h)
        assert r.status_code == 200, r.text
        assert sorted(rig.started) == ["4", "5", "6", "7"]
        assert all(abs(x["rock_along_m"]) < 0.15 for x in rig.start_holes)
