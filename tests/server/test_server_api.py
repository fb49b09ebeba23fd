"""The server's HTTP API on a real SQLite file, without a rig: users and sessions, CSRF, plans,
surveys, rounds and their checklist, events into reports, the role matrix over every route."""

from __future__ import annotations

import json
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from sqlalchemy import func, select

from controller import wire
from controller.plans import load_plan
from server.auth import COOKIE
from server.db import AuditRow, EventRow, PlanRow
from server.ingest import Ingest
from tests.server_fixtures import PASSWORD, Served, drilled, login, serve, stored

ROOT = Path(__file__).resolve().parents[2]
PLANS = ROOT / "plans"


@pytest.fixture
def srv(tmp_path: Path, database_url: str) -> Iterator[Served]:
    """The server on SQLite and on PostgreSQL (every test that takes it runs on both)."""
    yield from serve(tmp_path / "data", database_url=database_url)


def _upload(srv: Served, path: Path, role: str = "operator") -> dict:  # type: ignore[type-arg]
    c, h = srv.as_(role)
    r = c.post("/api/plans", files={"file": (path.name, path.read_bytes())}, headers=h)
    assert r.status_code == 201, r.text
    return r.json()  # type: ignore[no-any-return]


# ----- users and sessions ----------------------------------------------------------------------
def test_first_admin_must_change_the_one_time_password(tmp_path: Path) -> None:
    from fastapi.testclient import TestClient

    from server.app import bootstrap, create_app
    from server.settings import Settings

    ctx, first = bootstrap(Settings(data_dir=tmp_path, dev_mode=True, viewer=False))
    assert first and len(first) >= 12
    assert bootstrap(Settings(data_dir=tmp_path, dev_mode=True, viewer=False))[1] is None
    with TestClient(create_app(ctx, connect_rigs=False)) as c:
        csrf = login(c, "admin", first)
        assert c.get("/api/plans").json()["detail"] == "change the one-time password first"
        r = c.post(
            "/api/auth/password",
            json={"old_password": first, "new_password": "short"},
            headers={"X-CSRF-Token": csrf},
        )
        assert r.status_code == 422
        r = c.post(
            "/api/auth/password",
            json={"old_password": first, "new_password": PASSWORD},
            headers={"X-CSRF-Token": csrf},
        )
        assert r.status_code == 200 and r.json()["must_change_password"] is False
        assert c.get("/api/plans").status_code == 200  # the answer's new session
        csrf = r.json()["csrf_token"]
        c.post("/api/auth/logout", headers={"X-CSRF-Token": csrf})
        assert (
            c.post("/api/auth/login", json={"username": "admin", "password": first}).status_code
            == 401
        )
        login(c, "admin", PASSWORD)


def test_login_sets_an_httponly_samesite_cookie_and_wrong_passwords_are_refused(
    srv: Served,
) -> None:
    r = srv.anon.post("/api/auth/login", json={"username": "olga", "password": PASSWORD})
    cookie = r.headers["set-cookie"]
    assert COOKIE in cookie and "HttpOnly" in cookie and "SameSite=strict" in cookie
    for user, pw in (("olga", "wrong password"), ("nobody", PASSWORD)):
        r = srv.anon.post("/api/auth/login", json={"username": user, "password": pw})
        assert r.status_code == 401 and r.json()["detail"] == "wrong user name or password"
    with srv.ctx.db.session() as s:
        from server.db import User

        hashes = s.scalars(select(User.password_hash)).all()
    assert all(h.startswith("$argon2id$") for h in hashes)


def test_state_changes_need_the_csrf_header(srv: Served) -> None:
    c, h = srv.as_("operator")
    f = {"file": ("t.json", (PLANS / "traelen.json").read_bytes())}
    r = c.post("/api/plans", files=f)
    assert r.status_code == 403 and "X-CSRF-Token" in r.json()["detail"]
    r = c.post("/api/plans", files=f, headers={"X-CSRF-Token": "forged"})
    assert r.status_code == 403
    with srv.ctx.db.session() as s:
        assert s.scalar(select(func.count(PlanRow.id))) == 0
    assert c.post("/api/plans", files=f, headers=h).status_code == 201


def test_logout_ends_the_session_everywhere_it_is_used(srv: Served) -> None:
    c, h = srv.as_("viewer")
    assert c.get("/api/plans").status_code == 200
    assert c.post("/api/auth/logout", headers=h).status_code == 204
    assert c.get("/api/plans").status_code == 401


def test_an_idle_session_expires(tmp_path: Path) -> None:
    from datetime import timedelta

    from server.db import LoginSession

    for s in serve(tmp_path / "d", session_ttl_s=120):
        c, _ = s.as_("viewer")
        with s.ctx.db.session() as db:
            for row in db.scalars(select(LoginSession)).all():
                row.last_seen = row.last_seen - timedelta(seconds=121)
        assert c.get("/api/plans").status_code == 401


def test_a_used_session_restarts_its_idle_clock_at_most_once_a_minute(srv: Served) -> None:
    """Each request would otherwise write (SQLite's one write lock, taken at every request);
    the clock is restarted once it is a minute old, and then the session lives on."""
    from datetime import timedelta

    from server.db import LoginSession, User, utcnow

    c, _ = srv.as_("viewer")
    with srv.ctx.db.session() as db:  # vera's, the viewer's
        mine = db.scalars(select(LoginSession.id).join(User).where(User.username == "vera")).one()

    def seen_ago_s(set_s: float | None = None) -> float:
        with srv.ctx.db.session() as db:
            row = db.get_one(LoginSession, mine)
            if set_s is not None:
                row.last_seen = utcnow() - timedelta(seconds=set_s)
            return (utcnow() - row.last_seen).total_seconds()

    seen_ago_s(30)
    assert c.get("/api/plans").status_code == 200
    assert seen_ago_s() >= 30  # not written: younger than a minute
    seen_ago_s(61)
    assert c.get("/api/plans").status_code == 200
    assert seen_ago_s() < 5  # written: restarted
    seen_ago_s(srv.ctx.settings.session_ttl_s - 1.0)
    assert c.get("/api/plans").status_code == 200  # used just in time: it lives on
    assert seen_ago_s() < 5


def test_admin_adds_users_and_only_an_admin_may(srv: Served) -> None:
    body = {"username": "nina", "password": PASSWORD, "role": "operator"}
    c, h = srv.as_("operator")
    assert c.post("/api/auth/users", json=body, headers=h).status_code == 403
    c, h = srv.as_("admin")
    assert c.post("/api/auth/users", json=body, headers=h).status_code == 201
    assert c.post("/api/auth/users", json=body, headers=h).status_code == 409
    from fastapi.testclient import TestClient

    with TestClient(srv.app) as n:
        csrf = login(n, "nina", PASSWORD)
        me = n.get("/api/auth/me").json()
        assert me["role"] == "operator" and me["must_change_password"] is True
        # the admin knows that password: nothing but choosing her own until she does
        assert n.get("/api/plans").json()["detail"] == "change the one-time password first"
        r = n.post(
            "/api/auth/password",
            json={"old_password": PASSWORD, "new_password": "nina's own words"},
            headers={"X-CSRF-Token": csrf},
        )
        assert r.status_code == 200, r.text
        assert n.get("/api/plans").status_code == 200


def test_a_password_change_ends_every_other_session_and_never_promotes_one(
    tmp_path: Path,
) -> None:
    """Two sessions opened with the first admin's one-time password (the admin's, and an
    intruder's who saw it): the admin's password change ends both. The intruder's session is
    not promoted; the admin carries on in the new session of the answer."""
    from fastapi.testclient import TestClient

    from server.app import bootstrap, create_app
    from server.settings import Settings

    ctx, first = bootstrap(Settings(data_dir=tmp_path, dev_mode=True, viewer=False))
    assert first
    app = create_app(ctx, connect_rigs=False)
    with TestClient(app) as admin, TestClient(app) as intruder:
        csrf = login(admin, "admin", first)
        i_csrf = login(intruder, "admin", first)
        r = admin.post(
            "/api/auth/password",
            json={"old_password": first, "new_password": PASSWORD},
            headers={"X-CSRF-Token": csrf},
        )
        assert r.status_code == 200
        assert intruder.get("/api/auth/me").status_code == 401
        body = {"username": "mole", "password": PASSWORD, "role": "admin"}
        r = intruder.post("/api/auth/users", json=body, headers={"X-CSRF-Token": i_csrf})
        assert r.status_code == 401
        assert admin.get("/api/auth/me").json()["username"] == "admin"
        # the old session's CSRF token went with it
        r = admin.post("/api/auth/users", json=body, headers={"X-CSRF-Token": csrf})
        assert r.status_code == 403
        new_csrf = admin.get("/api/auth/me").json()["csrf_token"]
        r = admin.post("/api/auth/users", json=body, headers={"X-CSRF-Token": new_csrf})
        assert r.status_code == 201


# ----- plans and surveys ---------------------------------------------------------------------
def test_plan_upload_in_every_format_keeps_the_file_and_the_holes(srv: Served) -> None:
    for name in ("face-demo.json", "face-demo.csv", "face-demo.xml", "traelen.json"):
        p = _upload(srv, PLANS / name)
        c, _ = srv.as_("viewer")
        d = c.get(f"/api/plans/{p['id']}").json()
        assert d["n_holes"] == len(d["plan"]["holes"]) > 0
        assert c.get(f"/api/plans/{p['id']}/source").content == (PLANS / name).read_bytes()
    formats = [p["format"] for p in srv.as_("viewer")[0].get("/api/plans").json()]
    assert formats == ["json", "iredes", "csv", "json"]


def test_a_bad_plan_gets_every_problem_and_nothing_is_stored(srv: Served) -> None:
    c, h = srv.as_("operator")
    bad = b'{"name": "x", "frame": "rig", "holes": [{"id": "1", "collar": [1, 2, "a"], "toe": [5, 2, 3]}, {"id": "1", "collar": [1, 2, 3], "toe": [1, 2, 3]}]}'
    r = c.post("/api/plans", files={"file": ("bad.json", bad)}, headers=h)
    assert r.status_code == 422
    body = r.json()
    assert body["source"] == "bad.json" and len(body["problems"]) >= 2
    assert all({"hole", "field", "message"} <= set(p) for p in body["problems"])
    assert any(p["hole"] == "1" and "collar" in p["field"] for p in body["problems"])
    with srv.ctx.db.session() as s:
        assert s.scalar(select(func.count(PlanRow.id))) == 0


def test_a_survey_registers_or_is_refused_with_every_reason(srv: Served) -> None:
    c, h = srv.as_("operator")
    h = h | {"content-type": "application/json"}
    r = c.post("/api/surveys", content=(PLANS / "face-demo-survey.json").read_bytes(), headers=h)
    assert r.status_code == 201, r.text
    reg = r.json()["registration"]
    assert reg["rms_m"] < reg["rms_tolerance_m"] and len(reg["T_rig_plan"]) == 4
    bad = b'{"version": 1, "rig_targets": [{"name": "R1", "scan": [0, 0, 0]}, {"name": "R9", "scan": [1, 0, 0]}]}'
    r = c.post("/api/surveys", content=bad, headers=h)
    assert r.status_code == 422
    text = " ".join(p["message"] for p in r.json()["problems"])
    assert ("R9" in text and "three" in text) or "3" in text
    one = c.get("/api/surveys/1").json()
    assert one["survey"]["rig_targets"][0]["name"] == "R1" and one["registration"] == reg
    assert [x["id"] for x in c.get("/api/surveys").json()] == [1]
    plan = _upload(srv, PLANS / "face-demo.json")
    sig = c.get(f"/api/surveys/1/uncertainty?plan_id={plan['id']}").json()
    assert len(sig) == plan["n_holes"] and all(0 < s["sigma_m"] < 0.05 for s in sig)


# ----- rounds without a rig -----------------------------------------------------------------
def _survey(srv: Served, path: Path) -> int:
    """The survey file posted (its JSON as the body, as the Surveys page sends it): its id."""
    c, h = srv.as_("operator")
    r = c.post(
        "/api/surveys", content=path.read_bytes(), headers=h | {"content-type": "application/json"}
    )
    assert r.status_code == 201, r.text
    return int(r.json()["id"])


def test_a_survey_given_to_a_rig_frame_plans_round_says_it_places_no_hole(srv: Served) -> None:
    """The README's round pastes Trælen's survey for Trælen's rig-frame plan: taken (a face
    scan in the scanner's frame needs it), and the checklist says the survey moves no hole,
    where it said only the registration's RMS, as if the plan stood on it."""
    c, h = srv.as_("operator")
    plan = _upload(srv, PLANS / "traelen.json")
    sid = _survey(srv, PLANS / "traelen-survey.json")
    rnd = c.post("/api/rounds", json={"plan_id": plan["id"], "survey_id": sid}, headers=h).json()
    (item,) = [i for i in rnd["checklist"] if i["key"] == "registration"]
    assert item["text"].startswith("registration RMS ") and item["text"].endswith(
        "; the plan is in the rig frame: the survey places none of its holes (only a face scan "
        "in the scanner's frame)"
    ), item
    site = _upload(srv, PLANS / "face-demo.json")
    sid = _survey(srv, PLANS / "face-demo-survey.json")
    rnd = c.post("/api/rounds", json={"plan_id": site["id"], "survey_id": sid}, headers=h).json()
    (item,) = [i for i in rnd["checklist"] if i["key"] == "registration"]
    assert "rig frame" not in item["text"], item


def test_a_site_plan_with_another_sites_survey_is_refused_not_blamed_on_the_boom(
    srv: Served,
) -> None:
    """The face demo's plan with Trælen's survey: its holes land far from the rig, and the
    check said every one was out of the boom's reach ("boom_slew above its limit"). The round
    is refused, naming the survey, the plan and the distance; nothing is stored."""
    from server.db import AuditRow, RoundRow

    c, h = srv.as_("operator")
    site = _upload(srv, PLANS / "face-demo.json")
    sid = _survey(srv, PLANS / "traelen-survey.json")
    before = stored(srv, (RoundRow, AuditRow))
    r = c.post("/api/rounds", json={"plan_id": site["id"], "survey_id": sid}, headers=h)
    assert r.status_code == 422, r.text
    said = r.json()["detail"]
    assert said.startswith(f"survey {sid} places plan {site['id']}'s holes up to "), said
    assert "its plan targets are of another site than this plan's" in said
    assert stored(srv, (RoundRow, AuditRow)) == before


def test_a_round_is_not_approvable_until_its_checklist_passes(srv: Served) -> None:
    c, h = srv.as_("operator")
    site = _upload(srv, PLANS / "face-demo.json")
    r = c.post("/api/rounds", json={"plan_id": site["id"]}, headers=h)
    assert r.status_code == 422 and "needs a survey" in r.json()["detail"]
    plan = _upload(srv, PLANS / "traelen.json")
    r = c.post("/api/rounds", json={"plan_id": plan["id"], "rig_id": "r7"}, headers=h)
    assert r.status_code == 422 and "no rig 'r7'" in r.json()["detail"]
    rnd = c.post("/api/rounds", json={"plan_id": plan["id"]}, headers=h).json()
    assert rnd["status"] == "created" and not rnd["ready"]
    failing = {i["key"] for i in rnd["checklist"] if not i["ok"]}
    assert failing == {"reachable", "online", "machine"}
    r = c.post(f"/api/rounds/{rnd['id']}/approve", headers=h)
    assert r.status_code == 409 and "not checked yet" in r.json()["detail"]
    r = c.post(f"/api/rounds/{rnd['id']}/start", headers=h)
    assert r.status_code == 409 and "approve it first" in r.json()["detail"]
    r = c.post(f"/api/rounds/{rnd['id']}/check", headers=h)
    assert r.status_code == 409 and "offline" in r.json()["detail"]
    r = c.put(f"/api/rounds/{rnd['id']}/excluded", json={"holes": ["99"]}, headers=h)
    assert r.status_code == 422 and "no hole(s) 99" in r.json()["detail"]
    r = c.put(f"/api/rounds/{rnd['id']}/excluded", json={"holes": ["3"]}, headers=h)
    assert r.status_code == 200 and r.json()["excluded"] == ["3"]
    assert [x["status"] for x in r.json()["holes"]].count("excluded") == 1
    assert c.get(f"/api/rounds/{rnd['id']}").json()["status"] == "created"
    for verb in ("pause", "resume", "abort"):
        r = c.post(f"/api/rounds/{rnd['id']}/{verb}", headers=h)
        assert r.status_code == 409 and f"nothing to {verb}" in r.json()["detail"]
    assert [x["id"] for x in c.get("/api/rounds").json()] == [rnd["id"]]
    assert c.get("/api/rounds/999").status_code == 404


CUT_FIRST = ("cut", "cut", "relief", "stoping", "stoping", "lifter", "contour")


def _checked_round_with_a_cut(srv: Served, kinds: tuple[str, ...] = CUT_FIRST) -> int:
    """A checked round of the Trælen plan typed as a face (``kinds``: holes 1, 2 cut, 3
    relief), on a rig ready to start; its id."""
    from tests.server_fixtures import ReadyRig

    srv.ctx.hub = ReadyRig()  # type: ignore[assignment]
    c, h = srv.as_("operator")
    doc = json.loads((PLANS / "traelen.json").read_text())
    for hole, kind in zip(doc["holes"], kinds, strict=True):
        hole["type"] = kind
    r = c.post("/api/plans", files={"file": ("typed.json", json.dumps(doc).encode())}, headers=h)
    assert r.status_code == 201, r.text
    rid: int = c.post("/api/rounds", json={"plan_id": r.json()["id"]}, headers=h).json()["id"]
    assert c.post(f"/api/rounds/{rid}/check", headers=h).status_code == 200
    return rid


@pytest.fixture
def cut_left_out(srv: Served) -> tuple[Served, int]:
    """:func:`_checked_round_with_a_cut` with holes 1 and 3 of its cut left out."""
    rid = _checked_round_with_a_cut(srv)
    c, h = srv.as_("operator")
    assert c.put(f"/api/rounds/{rid}/excluded", json={"holes": ["1", "3"]}, headers=h).is_success
    return srv, rid


@settings(
    max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(named=st.lists(st.sampled_from(["1", "2", "3", "4", "7", "x"]), max_size=5))
def test_an_approval_accepts_the_cut_left_out_only_naming_exactly_its_holes(
    cut_left_out: tuple[Served, int], named: list[str]
) -> None:
    """Whatever holes an approval names, in any order and repeated: approved only if they are
    the item's (1, 3), all and no other; else refused, the round unchanged. (One round through
    every example: an approval is voided after, by leaving one more hole out and letting it in.)"""
    srv, rid = cut_left_out
    c, h = srv.as_("operator")
    r = c.post(f"/api/rounds/{rid}/approve", json={"accept_cut_left_out": named}, headers=h)
    if set(named) == {"1", "3"}:
        assert r.status_code == 200 and r.json()["status"] == "approved", r.text
        for holes in (["1", "3", "4"], ["1", "3"]):
            assert c.put(f"/api/rounds/{rid}/excluded", json={"holes": holes}, headers=h).is_success
    else:
        assert r.status_code == 409 and "'cut' item now names 1, 3 " in r.text, r.text
    d = c.get(f"/api/rounds/{rid}").json()
    assert d["status"] == "checked" and d["approved_by"] is None, d["status"]


def test_a_round_with_holes_of_its_cut_left_out_is_approved_only_accepting_it(srv: Served) -> None:
    """The cut opens the void the round breaks into: a round with cut or relief holes left out
    is refused its approval, naming them, until the operator accepts it (audited, by name);
    left out again after the approval, it must be accepted again."""
    from server.db import RoundRow

    c, h = srv.as_("operator")
    rid = _checked_round_with_a_cut(srv)
    r = c.put(f"/api/rounds/{rid}/excluded", json={"holes": ["4"]}, headers=h)
    assert all(i["key"] != "cut" for i in r.json()["checklist"]), r.json()["checklist"]
    r = c.put(f"/api/rounds/{rid}/excluded", json={"holes": ["3", "1", "4"]}, headers=h)
    (item,) = [i for i in r.json()["checklist"] if i["key"] == "cut"]
    assert not item["ok"] and item["text"].startswith("2 hole(s) of the cut left out: 1, 3;")
    assert item["holes"] == ["1", "3"]
    for body in (None, {"accept_cut_left_out": None}, {"accept_unheld": []}):
        r = c.post(f"/api/rounds/{rid}/approve", json=body, headers=h)
        assert r.status_code == 409 and "of the cut left out: 1, 3" in r.text, r.text
    r = c.post(f"/api/rounds/{rid}/approve", json={"accept_unheld": ["1", "3"]}, headers=h)
    assert r.status_code == 409 and "'holdable' item now names no hole" in r.text, r.text
    for bad in (True, "1, 3", [1, 3]):  # the holes by id, as the item names them: no yes/no
        r = c.post(f"/api/rounds/{rid}/approve", json={"accept_cut_left_out": bad}, headers=h)
        assert r.status_code == 422 and "accept_cut_left_out" in r.text, r.text
    assert c.get(f"/api/rounds/{rid}").json()["status"] == "checked"
    r = c.post(f"/api/rounds/{rid}/approve", json={"accept_cut_left_out": ["3", "1"]}, headers=h)
    assert r.status_code == 200 and r.json()["status"] == "approved", r.text
    (item,) = [i for i in r.json()["checklist"] if i["key"] == "cut"]
    assert item["ok"] and "accepted at the approval: 1, 3" in item["text"]
    with srv.ctx.db.session() as db:
        said = db.scalars(select(AuditRow.detail).where(AuditRow.action == "approve")).one()
    assert "accepted 2 hole(s) of the cut left out: 1, 3" in said, said
    r = c.put(f"/api/rounds/{rid}/excluded", json={"holes": ["1", "2", "3"]}, headers=h)
    assert r.status_code == 200 and r.json()["status"] == "checked"  # the approval voided
    r = c.post(f"/api/rounds/{rid}/approve", headers=h)
    assert r.status_code == 409 and "of the cut left out: 1, 2, 3" in r.text, r.text
    # the operator read the round before hole 2 was left out too: what he accepted is not
    # what it now is, so nothing is approved (nor audited)
    r = c.post(f"/api/rounds/{rid}/approve", json={"accept_cut_left_out": ["1", "3"]}, headers=h)
    assert r.status_code == 409 and "'cut' item now names 1, 2, 3" in r.text, r.text
    assert c.get(f"/api/rounds/{rid}").json()["status"] == "checked"
    with srv.ctx.db.session() as db:
        n = db.scalar(select(func.count()).where(AuditRow.action == "approve"))
    assert n == 1
    # approved before the console checked the cut (its drilling order has no such key): as
    # approved, and its start goes out
    r = c.post(
        f"/api/rounds/{rid}/approve", json={"accept_cut_left_out": ["1", "2", "3"]}, headers=h
    )
    assert r.status_code == 200, r.text
    with srv.ctx.db.session() as db:
        row = db.get(RoundRow, rid)
        assert row is not None and row.drill_order is not None
        row.drill_order = {k: v for k, v in row.drill_order.items() if k != "accepted_cut_left_out"}
    d = c.get(f"/api/rounds/{rid}").json()
    (item,) = [i for i in d["checklist"] if i["key"] == "cut"]
    assert item["ok"] and "approved before the console checked the cut: 1, 2, 3" in item["text"]
    # approved again, it accepts only what it names: not the holes approved before
    for body in (None, {"accept_unheld": []}):
        r = c.post(f"/api/rounds/{rid}/approve", json=body, headers=h)
        assert r.status_code == 409 and "accepts them again, naming them" in r.text, r.text
    r = c.post(f"/api/rounds/{rid}/approve", json={"accept_unheld": ["5"]}, headers=h)
    assert r.status_code == 409 and "'holdable' item now names no hole" in r.text, r.text
    with srv.ctx.db.session() as db:
        row = db.get(RoundRow, rid)
        assert row is not None and row.drill_order is not None
        assert "accepted_cut_left_out" not in row.drill_order  # unchanged by the refusals
    r = c.post(f"/api/rounds/{rid}/start", headers=h)
    assert r.status_code == 200 and r.json()["status"] == "running", r.text


def test_a_hole_of_the_cut_the_rig_skips_is_warned_of_and_at_the_end_every_one_not_drilled(
    srv: Served,
) -> None:
    """The round's ``cut_not_drilled``, through the rig's events as ingested: none while the
    cut goes as planned; a hole of it the rig skips, at once; once the round ended, every hole
    of it not drilled, but those left out before the approval (accepted there). The report
    names every one not drilled."""
    from tests.server_fixtures import rig_events

    c, h = srv.as_("operator")
    kinds = ("cut", "cut", "relief", "relief", "stoping", "lifter", "contour")
    rid = _checked_round_with_a_cut(srv, kinds)
    assert c.put(f"/api/rounds/{rid}/excluded", json={"holes": ["3"]}, headers=h).is_success
    assert c.get(f"/api/rounds/{rid}").json()["cut_not_drilled"] == []
    drilled(srv, rid, ["1"])
    assert c.get(f"/api/rounds/{rid}").json()["cut_not_drilled"] == []  # 2 yet to come
    skip = wire.HoleSkipped(hole="2", reason="no contact with the face within the reach")
    rig_events(srv, [wire.HoleStarted(hole="2", joints=(0.0,) * 6, move_s=5.0), skip])
    d = c.get(f"/api/rounds/{rid}").json()
    assert d["status"] == "running" and d["cut_not_drilled"] == ["2"], d["cut_not_drilled"]
    d = c.post(f"/api/rounds/{rid}/abort", headers=h).json()
    assert d["status"] == "aborted" and d["cut_not_drilled"] == ["2", "4"], d["cut_not_drilled"]
    report = c.get(f"/api/rounds/{rid}/report?format=json").json()
    assert report["summary"]["cut_not_drilled"] == ["2", "3", "4"]
    assert "The cut is not whole" in c.get(f"/api/rounds/{rid}/report?format=html").text


def test_the_live_sockets_snapshot_is_the_rounds_answer_and_its_events(srv: Served) -> None:
    """The snapshot a browser gets first on the live socket, made on a worker thread with the
    round's kept holes, is the round as its HTTP answer gives it and every event so far; a
    reason in a rig's event with a lone surrogate is sent as its escape, not dropped."""
    from tests.server_fixtures import rig_events

    c, _ = srv.as_("operator")
    rid = _checked_round_with_a_cut(srv)
    drilled(srv, rid, ["1", "4"])
    rig_events(srv, [wire.HoleSkipped(hole="2", reason="odd \ud800 rock")])
    for _ in range(2):  # made, then kept
        with c.websocket_connect(f"/api/rounds/{rid}/live") as ws:
            text = ws.receive_text()
        snap = json.loads(text)
        assert snap["type"] == "snapshot"
        assert snap["round"] == c.get(f"/api/rounds/{rid}").json()
        assert snap["events"] == c.get(f"/api/rounds/{rid}/events").json()
        assert [e["kind"] for e in snap["events"]][-1] == "hole_skipped"
        assert "odd \\ud800 rock" in text
    assert snap["round"]["cut_not_drilled"] == ["2"]


def test_an_event_stored_while_a_socket_opens_is_sent_once_and_any_text_is_sent(
    srv: Served, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The live socket subscribes before it reads its snapshot: an event stored just before the
    snapshot is read is in it, and not sent again; one stored just after it is sent. An event
    published on an open socket with a lone surrogate in its reason comes as its escape, and
    the socket stays open."""
    import server.api.live as live
    from tests.server_fixtures import rig_events

    c, _ = srv.as_("operator")
    rid = _checked_round_with_a_cut(srv)
    drilled(srv, rid, ["4"])
    real = live._snapshot

    def around(ctx: Any, round_id: int) -> Any:
        rig_events(srv, [wire.HoleStarted(hole="1", joints=(0.0,) * 6, move_s=5.0)])
        snap = real(ctx, round_id)
        rig_events(srv, [wire.HoleSkipped(hole="1", reason="before the accept")])
        return snap

    monkeypatch.setattr(live, "_snapshot", around)
    with c.websocket_connect(f"/api/rounds/{rid}/live") as ws:
        snap = json.loads(ws.receive_text())
        assert [e["kind"] for e in snap["events"]][-1] == "hole_started"
        late = json.loads(ws.receive_text())
        assert late["type"] == "event" and late["kind"] == "hole_skipped", late
        assert late["id"] > snap["events"][-1]["id"]
        rig_events(srv, [wire.HoleSkipped(hole="2", reason="odd \ud800 rock")])
        text = ws.receive_text()
        assert "odd \\ud800 rock" in text  # the escape it came as
        assert json.loads(text)["data"]["reason"] == "odd \ud800 rock"
        rig_events(srv, [wire.HoleSkipped(hole="3", reason="still open")])
        assert json.loads(ws.receive_text())["data"]["reason"] == "still open"


def test_events_become_hole_status_and_a_report(srv: Served) -> None:
    """Controller events through the server's ingestion (as Zenoh hands them over): stored once
    each, mapped to the round, and the report built from the controller's own estimate."""
    c, h = srv.as_("operator")
    plan = _upload(srv, PLANS / "traelen.json")
    rnd = c.post("/api/rounds", json={"plan_id": plan["id"]}, headers=h).json()
    with srv.ctx.db.session() as s:
        from server.db import RoundRow

        row = s.get(RoundRow, rnd["id"])
        assert row is not None
        row.status = "running"
    holes = c.get(f"/api/rounds/{rnd['id']}").json()["holes"]
    ingest = Ingest(srv.ctx)
    rid = rnd["rig_round"]
    evs: list[wire.EventData] = [wire.RoundStarted(round=rid, holes=())]
    for x in reversed(holes[:2]):  # drilled in another order than the plan's
        col = (x["collar_rig_m"][0] + 0.02, x["collar_rig_m"][1], x["collar_rig_m"][2] - 0.01)
        d = (-0.02, 0.0, 0.01)
        evs += [
            wire.HoleStarted(hole=x["id"], joints=(0.0,) * 6, move_s=5.0),
            wire.HoleCollared(
                hole=x["id"], collar_rig_m=col, deviation_m=d, e_m=0.0224, feeder_telescope_m=1.0
            ),
            wire.HoleDrilled(
                hole=x["id"], depth_m=5.0, collar_rig_m=col, toe_rig_m=tuple(x["toe_rig_m"])
            ),
        ]
    for seq, data in enumerate(evs, start=1):
        ev = wire.Event(
            rig_id="r1", boot="b1", seq=seq, kind=data.kind, t_s=float(seq), data=data.model_dump()
        )
        ingest.on_event(ev)
        ingest.on_event(ev)  # a replayed sample is stored once
    with srv.ctx.db.session() as s:
        assert s.scalar(select(func.count(EventRow.id))) == len(evs)
    d = c.get(f"/api/rounds/{rnd['id']}").json()
    assert [x["status"] for x in d["holes"][:3]] == ["drilled", "drilled", "planned"]
    assert d["holes"][0]["e_m"] == pytest.approx(0.0224)
    ev = c.get(f"/api/rounds/{rnd['id']}/events?after=2").json()
    assert [e["kind"] for e in ev][:2] == ["hole_collared", "hole_drilled"]
    rep = c.get(f"/api/rounds/{rnd['id']}/report?format=json")
    assert rep.status_code == 200 and "controller" in rep.headers["x-jumbo-as-drilled-source"]
    body = rep.json()
    assert body["holes"][0]["e"] == pytest.approx((0.02**2 + 0.01**2) ** 0.5, abs=1e-6)
    csv = c.get(f"/api/rounds/{rnd['id']}/report?format=csv&download=true")
    assert 'filename="round-' in csv.headers["content-disposition"]
    assert csv.headers["content-disposition"].endswith("report.csv")
    assert any(line.startswith("id,") for line in csv.text.splitlines())
    html = c.get(f"/api/rounds/{rnd['id']}/report?format=html").text
    assert "<svg" in html
    xml = c.get(f"/api/rounds/{rnd['id']}/report?format=iredes").text
    seq = re.findall(r"<HoleId>([^<]+)</HoleId>.*?<DrillSeq>(\d+)</DrillSeq>", xml, re.S)
    assert seq == [(holes[1]["id"], "1"), (holes[0]["id"], "2")]  # the order drilled
    # the scanner's survey of the whole face replaces the controller's estimate; the round's
    # report takes of it the 2 holes the round drilled (it said 7 drilled: the face's)
    ad = (PLANS / "traelen-as-drilled.json").read_bytes()
    r = c.post(f"/api/rounds/{rnd['id']}/as-drilled", files={"file": ("ad.json", ad)}, headers=h)
    assert r.status_code == 200, r.text
    summary = c.get(f"/api/rounds/{rnd['id']}/report?format=json").json()["summary"]
    assert summary["drilled"] == 2, summary
    assert sorted(summary["not_drilled"]) == sorted(x["id"] for x in holes[2:7]), summary
    drilled(srv, rnd["id"], [x["id"] for x in holes[2:7]])  # and then the rest
    rep = c.get(f"/api/rounds/{rnd['id']}/report?format=json").json()
    assert rep["summary"]["mean_e"] == pytest.approx(0.191, abs=0.001)  # the paper's Table 5
    # one e per hole: the scanner's for the drilled holes it measured, none for the others
    scanner = {x["id"]: x["e"] for x in rep["holes"]}
    d = c.get(f"/api/rounds/{rnd['id']}").json()
    for x in d["holes"]:
        if x["status"] == "drilled":
            assert (x["e_source"], x["e_m"]) == ("surveyed", pytest.approx(scanner[x["id"]]))
            assert x["collar_drilled_rig_m"] is not None and x["verdict"] is None
        else:
            assert (x["e_source"], x["e_m"], x["collar_drilled_rig_m"]) == (None, None, None)
    # a survey the plan cannot be compared with (another frame) is refused, nothing changed
    other = json.loads(ad) | {"frame": "plan"}
    r = c.post(
        f"/api/rounds/{rnd['id']}/as-drilled",
        files={"file": ("site.json", json.dumps(other).encode())},
        headers=h,
    )
    assert r.status_code == 422 and "site.json" in r.json()["detail"], r.text
    assert "frame" in r.json()["detail"]
    assert c.get(f"/api/rounds/{rnd['id']}").json() == d
    r = c.post(
        f"/api/rounds/{rnd['id']}/as-drilled", files={"file": ("x.csv", b"id,x\n1,2\n")}, headers=h
    )
    assert r.status_code == 422 and r.json()["problems"]
    with srv.ctx.db.session() as s:
        actions = s.scalars(select(AuditRow.action).order_by(AuditRow.id)).all()
    assert actions == ["create", "as-drilled"]


def test_an_as_drilled_survey_is_for_a_round_that_drilled_and_none_is_lost(srv: Served) -> None:
    """Uploaded for a round that drilled nothing (the wrong round, most likely): refused, with
    nothing stored. Once it drilled: taken, and a second upload becomes the round's (the
    report's) while the first stays, as it came, in ``as_drilled_uploads``."""
    from server.db import AsDrilledRow, AuditRow, RoundRow

    c, h = srv.as_("operator")
    plan = _upload(srv, PLANS / "traelen.json")
    rid = c.post("/api/rounds", json={"plan_id": plan["id"]}, headers=h).json()["id"]
    first = (PLANS / "traelen-as-drilled.json").read_bytes()
    tables = (RoundRow, AuditRow, AsDrilledRow)
    before = stored(srv, tables)
    r = c.post(f"/api/rounds/{rid}/as-drilled", files={"file": ("ad.json", first)}, headers=h)
    assert r.status_code == 409, r.text
    assert r.json()["detail"].startswith(f"ad.json: round {rid} (created) has drilled no hole")
    assert stored(srv, tables) == before
    drilled(srv, rid, [str(i) for i in range(1, 8)])
    r = c.post(f"/api/rounds/{rid}/as-drilled", files={"file": ("ad.json", first)}, headers=h)
    assert r.status_code == 200, r.text
    # a collar 1.5 m off its plan's, a toe behind its collar: not this round's survey
    for hole, field, change in (("2", "collar", (1.5, 0, 0)), ("3", "toe", (-12.0, 0, 0))):
        bad = json.loads(first)
        at = next(x for x in bad["holes"] if x["id"] == hole)
        at.setdefault("toe", [c + d for c, d in zip(at["collar"], (5.0, 0.0, 0.0), strict=True)])
        at[field] = [v + d for v, d in zip(at[field], change, strict=True)]
        r = c.post(
            f"/api/rounds/{rid}/as-drilled",
            files={"file": ("bad.json", json.dumps(bad).encode())},
            headers=h,
        )
        assert r.status_code == 422, r.text
        assert [(p["hole"], p["field"]) for p in r.json()["problems"]] == [(hole, field)], r.json()
    doc = json.loads(first)
    doc["holes"][0]["collar"][0] += 0.5  # a second survey of hole 1, 0.5 m off the first
    second = json.dumps(doc).encode()
    r = c.post(f"/api/rounds/{rid}/as-drilled", files={"file": ("again.json", second)}, headers=h)
    assert r.status_code == 200, r.text
    assert [u["filename"] for u in r.json()["as_drilled_uploads"]] == ["ad.json", "again.json"]
    assert "again.json" in r.json()["as_drilled_source"]
    with srv.ctx.db.session() as db:
        rows = db.scalars(select(AsDrilledRow).order_by(AsDrilledRow.id)).all()
        assert [(x.filename, x.source) for x in rows] == [
            ("ad.json", first),
            ("again.json", second),
        ]
    rep = c.get(f"/api/rounds/{rid}/report?format=json").json()
    one = next(x for x in rep["holes"] if x["id"] == "1")
    assert one["drilled_collar"][0] == pytest.approx(doc["holes"][0]["collar"][0])


def test_events_are_filed_only_under_rounds_sent_to_that_rig(srv: Served) -> None:
    """A rig's event that names a round this server never sent it (not yet approved, or another
    rig's) is kept as the rig's event, under no round: it builds no report and ends no round."""
    c, h = srv.as_("operator")
    plan = _upload(srv, PLANS / "traelen.json")
    mine = c.post("/api/rounds", json={"plan_id": plan["id"]}, headers=h).json()
    ingest = Ingest(srv.ctx)
    with srv.ctx.db.session() as s:
        from server.db import RoundRow

        row = s.get(RoundRow, mine["id"])
        assert row is not None
        row.rig_id = "r2"  # sent (running) on another rig
        row.status = "running"
    rid = mine["rig_round"]
    drilled = wire.HoleDrilled(
        hole="1", depth_m=5.0, collar_rig_m=(11.0, 0.0, 2.0), toe_rig_m=(16.0, 0.0, 2.0)
    )
    finished = wire.RoundFinished(round=rid, drilled=("1",), skipped=())
    for seq, data in enumerate((drilled, finished), start=1):
        ingest.on_event(
            wire.Event(
                rig_id="r1", boot="b", seq=seq, kind=data.kind, t_s=0.0, data=data.model_dump()
            )
        )
    with srv.ctx.db.session() as s:
        rows = s.scalars(select(EventRow)).all()
        assert [(e.kind, e.round_id) for e in rows] == [
            ("hole_drilled", None),
            ("round_finished", None),
        ]
        assert s.get(RoundRow, mine["id"]).status == "running"  # type: ignore[union-attr]
        s.get(RoundRow, mine["id"]).status = "created"  # type: ignore[union-attr]
        s.get(RoundRow, mine["id"]).rig_id = "r1"  # type: ignore[union-attr]
    # its own rig, but never approved or started
    ev = wire.Event(
        rig_id="r1", boot="b", seq=3, kind="round_finished", t_s=0.0, data=finished.model_dump()
    )
    ingest.on_event(ev)
    with srv.ctx.db.session() as s:
        assert s.scalars(select(EventRow.round_id).where(EventRow.seq == 3)).one() is None
        assert s.get(RoundRow, mine["id"]).status == "created"  # type: ignore[union-attr]
        s.get(RoundRow, mine["id"]).status = "running"  # type: ignore[union-attr]
    ingest.on_event(ev.model_copy(update={"seq": 4}))
    with srv.ctx.db.session() as s:
        assert s.scalars(select(EventRow.round_id).where(EventRow.seq == 4)).one() == mine["id"]
        assert s.get(RoundRow, mine["id"]).status == "finished"  # type: ignore[union-attr]


def test_another_consoles_round_of_the_same_number_is_not_ours(srv: Served) -> None:
    """Two consoles (or one whose database was made again) both have a round 1. The rig knows
    ours as ``R<id>-<tag>``, 32 random bits of its own; an event naming the same number with
    another tag, or none, is kept as the rig's and ends nothing of ours."""
    c, h = srv.as_("operator")
    plan = _upload(srv, PLANS / "traelen.json")
    mine = c.post("/api/rounds", json={"plan_id": plan["id"]}, headers=h).json()
    other = c.post("/api/rounds", json={"plan_id": plan["id"]}, headers=h).json()
    assert re.fullmatch(rf"R{mine['id']}-[0-9a-f]{{8}}", mine["rig_round"]), mine["rig_round"]
    assert other["rig_round"].split("-")[1] != mine["rig_round"].split("-")[1]
    with srv.ctx.db.session() as s:
        from server.db import RoundRow

        s.get(RoundRow, mine["id"]).status = "running"  # type: ignore[union-attr]
    ingest = Ingest(srv.ctx)
    names = [f"R{mine['id']}", f"R{mine['id']}-00000000", f"R{mine['id']}-{'f' * 8}"]
    for seq, name in enumerate(names, start=1):
        data = wire.RoundFinished(round=name, drilled=("1",), skipped=()).model_dump()
        ingest.on_event(
            wire.Event(rig_id="r1", boot="b", seq=seq, kind="round_finished", t_s=0.0, data=data)
        )
    with srv.ctx.db.session() as s:
        assert s.scalars(select(EventRow.round_id)).all() == [None] * len(names)
        assert s.get(RoundRow, mine["id"]).status == "running"  # type: ignore[union-attr]
    data = wire.RoundFinished(round=mine["rig_round"], drilled=("1",), skipped=()).model_dump()
    ingest.on_event(
        wire.Event(rig_id="r1", boot="b", seq=9, kind="round_finished", t_s=0.0, data=data)
    )
    with srv.ctx.db.session() as s:
        assert s.scalars(select(EventRow.round_id).where(EventRow.seq == 9)).one() == mine["id"]
        assert s.get(RoundRow, mine["id"]).status == "finished"  # type: ignore[union-attr]


def test_the_live_view_shows_a_rigs_state_only_under_a_round_sent_to_it(srv: Served) -> None:
    """A state naming R<id> reaches the round's live sockets only once the database says this
    server sent that round to that rig; another rig's state naming it never does."""

    class Now:
        def __init__(self) -> None:
            self.states: dict[str, wire.State] = {}  # the hub's last states: none kept

        def defer(self, job: Any) -> None:
            job()

    published: list[tuple[int, dict[str, Any]]] = []

    class Live:
        def publish(self, rid: int, msg: dict[str, Any]) -> None:
            published.append((rid, msg))

    c, h = srv.as_("operator")
    plan = _upload(srv, PLANS / "traelen.json")
    rnd = c.post("/api/rounds", json={"plan_id": plan["id"]}, headers=h).json()
    kept = srv.ctx.hub, srv.ctx.live
    srv.ctx.hub, srv.ctx.live = Now(), Live()  # type: ignore[assignment]
    try:
        _live_only_when_sent(srv, rnd["id"], rnd["rig_round"], published)
    finally:
        srv.ctx.hub, srv.ctx.live = kept


def _live_only_when_sent(
    srv: Served, rid: int, rig_round: str, published: list[tuple[int, Any]]
) -> None:
    from server.db import RoundRow

    ingest = Ingest(srv.ctx)

    def state(rig: str, name: str = rig_round) -> wire.State:
        return wire.State(
            rig_id=rig, t_s=1.0, phase="IDLE", round_id=name, hole=None,
            joints=(0.0,) * 6, q7_m=0.0, rock_drill_m=0.0, valves=(0,) * 8, faults=(),
            drilled=(), skipped=(), supervised=True, machine_ok=True,
        )  # fmt: skip

    ingest.on_state(state("r1"))  # created: never sent
    assert not [m for _, m in published if m["type"] == "state"]
    with srv.ctx.db.session() as s:
        row = s.get(RoundRow, rid)
        assert row is not None
        row.status = "running"
    ingest.on_state(state("r1"))  # asked again only after 2 s
    assert not [m for _, m in published if m["type"] == "state"]
    ingest._sent.clear()
    ingest.on_state(state("r1"))  # learned now (the worker ran at once), and this one shown
    ingest.on_state(state("r1"))
    assert [r for r, m in published if m["type"] == "state"] == [rid, rid]
    for _ in range(3):
        ingest.on_state(state("r2"))  # another rig naming our round
        ingest._sent.pop((f"R{rid}", "r1"), None)
        ingest.on_state(state("r1", f"R{rid}"))  # our rig, on another console's round {rid}
    assert len([m for _, m in published if m["type"] == "state"]) == 2


@pytest.mark.parametrize(
    "data, says",
    [
        ({"holes": "all of them"}, "answered the check with something else"),
        ({"holes": [], "move_total_s": 0.0, "extra": 1}, "answered the check with something else"),
        ({"holes": [], "move_total_s": 0.0}, "answered the check for other holes"),
    ],
)
def test_a_check_answer_of_another_shape_is_refused_and_changes_nothing(
    srv: Served, data: dict[str, Any], says: str
) -> None:
    """The controller's ``cmd/check`` answer is a ``CheckReply`` for exactly the holes asked;
    anything else is a 502 that names the rig, and the round stays as it was."""
    from controller.wire import Reply

    class Answers:
        def online(self, rig_id: str) -> bool:
            return True

        def state(self, rig_id: str, max_age_s: float = 2.0) -> None:
            return None

        def command(
            self, rig_id: str, verb: str, payload: Any = None, timeout_s: float = 5.0
        ) -> Reply:
            return Reply(ok=True, data=data)

        def close(self) -> None:
            pass

    c, h = srv.as_("operator")
    plan = _upload(srv, PLANS / "traelen.json")
    rnd = c.post("/api/rounds", json={"plan_id": plan["id"]}, headers=h).json()
    kept = srv.ctx.hub
    srv.ctx.hub = Answers()  # type: ignore[assignment]
    try:
        r = c.post(f"/api/rounds/{rnd['id']}/check", headers=h)
    finally:
        srv.ctx.hub = kept
    assert r.status_code == 502 and says in r.json()["detail"] and "r1" in r.json()["detail"]
    after = c.get(f"/api/rounds/{rnd['id']}").json()
    assert after["status"] == "created" and after["move_total_s"] is None


# ----- the role matrix -----------------------------------------------------------------------
def _routes(srv: Served) -> list[tuple[str, str]]:
    """Every API route from the OpenAPI document, path parameters filled in."""
    out = []
    for path, ops in srv.app.openapi()["paths"].items():
        concrete = re.sub(r"\{[^}]+\}", "1", path).replace("/rigs/1", "/rigs/r1")
        out.extend((m.upper(), concrete) for m in ops)
    return sorted(out)


PUBLIC = {("POST", "/api/auth/login")}
ANY_USER = {("GET", "/api/auth/me"), ("POST", "/api/auth/logout"), ("POST", "/api/auth/password")}
ADMIN = {
    ("GET", "/api/auth/users"),
    ("POST", "/api/auth/users"),
    ("PATCH", "/api/auth/users/1"),
    ("POST", "/api/auth/users/1/reset-password"),
}


def test_role_matrix_over_every_route(srv: Served) -> None:
    routes = _routes(srv)
    changing = [(m, p) for m, p in routes if m != "GET"]
    assert len(changing) >= 15
    for method, path in routes:
        if (method, path) in PUBLIC:
            continue
        r = srv.anon.request(method, path)
        assert r.status_code == 401, (method, path, r.status_code)
    vc, vh = srv.as_("viewer")
    for method, path in changing:
        if (method, path) in PUBLIC | ANY_USER:
            continue
        r = vc.request(method, path, headers=vh)
        assert r.status_code == 403, (method, path, r.status_code, r.text)
        assert "needs the" in r.json()["detail"]
    oc, oh = srv.as_("operator")
    for method, path in sorted(ADMIN):
        assert oc.request(method, path, headers=oh).status_code == 403
    for method, path in routes:  # a viewer reads everything it may without a server error
        if (method, path) in ADMIN:
            assert vc.request(method, path, headers=vh).status_code == 403, path
        elif method == "GET":
            assert vc.get(path).status_code in (200, 404, 409, 422), path
    assert {r for r in routes if r[1].startswith("/api/auth/users")} == ADMIN


def test_security_headers_on_pages_and_api(srv: Served) -> None:
    for path in ("/", "/api/plans", "/web/app.js"):
        r = srv.anon.get(path)
        assert "default-src 'self'" in r.headers["content-security-policy"]
        assert r.headers["x-content-type-options"] == "nosniff"
        assert r.headers["x-frame-options"] == "SAMEORIGIN"
    assert srv.anon.get("/api/plans").headers["cache-control"] == "no-store"


def test_settings_refuse_to_run_without_a_secret_outside_dev_mode(tmp_path: Path) -> None:
    from pydantic import ValidationError

    from server.settings import Settings

    with pytest.raises(ValidationError, match="JUMBO_SECRET_KEY is not set"):
        Settings(data_dir=tmp_path)
    s = Settings(data_dir=tmp_path, secret_key="x" * 40)
    assert s.secure_cookies and s.database_url.startswith("sqlite:///")


def test_a_full_database_refuses_cleanly_and_keeps_what_it_had(tmp_path: Path) -> None:
    """Disk full, simulated with SQLite's page limit: the request gets 507 and a reason, nothing
    half-written, everything accepted before still there, the file intact."""
    for srv in serve(tmp_path / "data"):
        _full_database(srv)


def _full_database(srv: Served) -> None:
    from sqlalchemy import event, text

    c, h = srv.as_("operator")
    first = _upload(srv, PLANS / "traelen.json")
    engine = srv.ctx.db.engine

    def cap(dbapi_conn, _record) -> None:  # type: ignore[no-untyped-def]
        cur = dbapi_conn.cursor()
        pages = cur.execute("PRAGMA page_count").fetchone()[0]
        cur.execute(f"PRAGMA max_page_count = {pages}")
        cur.close()

    engine.dispose()
    event.listen(engine, "connect", cap)
    try:
        big = (PLANS / "face-demo.xml").read_bytes()
        r = c.post("/api/plans", files={"file": ("face.xml", big)}, headers=h)
        assert r.status_code == 507 and "database is full" in r.json()["detail"]
        assert [p["id"] for p in c.get("/api/plans").json()] == [first["id"]]
    finally:
        event.remove(engine, "connect", cap)
        engine.dispose()
    with engine.connect() as conn:
        assert conn.execute(text("PRAGMA integrity_check")).scalar() == "ok"
    assert c.post("/api/plans", files={"file": ("face.xml", big)}, headers=h).status_code == 201


def test_the_reports_per_hole_times_leave_a_stop_out(srv: Served) -> None:
    """A pause of 8 s in hole 1's move: its move took 4 s, not 12 (the report says "stops
    left out")."""
    import uuid

    c, h = srv.as_("operator")
    plan = _upload(srv, PLANS / "traelen.json")
    rid = c.post("/api/rounds", json={"plan_id": plan["id"]}, headers=h).json()["id"]
    drilled(srv, rid, ["1"])
    boot = uuid.uuid4().hex[:12]
    for seq, (t, data) in enumerate(
        [
            (100.0, wire.PhaseEntered(phase="MOVE", hole="1")),
            (102.0, wire.Paused(reason="operator pause")),
            (110.0, wire.Resumed(phase="MOVE")),
            (112.0, wire.PhaseEntered(phase="COLLAR", hole="1")),
            (113.0, wire.PhaseEntered(phase="DRILL", hole="1")),
            (120.0, wire.PhaseEntered(phase="RETRACT_DRILL", hole="1")),
        ],
        start=1,
    ):
        Ingest(srv.ctx).on_event(
            wire.Event(
                rig_id="r1", boot=boot, seq=seq, kind=data.kind, t_s=t, data=data.model_dump()
            )
        )
    r = c.get(f"/api/rounds/{rid}/report", headers=h)
    assert r.status_code == 200, r.text
    assert r.json()["timings"]["1"] == {
        "MOVE": 4.0,
        "COLLAR": 1.0,
        "DRILL": 7.0,
        "RETRACT_DRILL": 0.0,
    }


def test_the_report_names_the_round_rig_and_approval_and_gives_its_units(srv: Served) -> None:
    c, h = srv.as_("operator")
    plan = _upload(srv, PLANS / "traelen.json")
    rid = c.post("/api/rounds", json={"plan_id": plan["id"]}, headers=h).json()["id"]
    drilled(srv, rid, ["1", "2"])
    record = c.get(f"/api/rounds/{rid}/report", headers=h).json()["record"]
    assert (record["round"], record["rig"], record["approved"]) == (str(rid), "r1", "not approved")
    assert record["created"].endswith(" UTC by olga")  # the operator of these tests
    assert record["as-drilled collars"].startswith("controller (encoders and model")
    page = c.get(f"/api/rounds/{rid}/report?format=html", headers=h).text
    assert f"<th class='l'>round</th><td class='l'>{rid}</td>" in page
    assert "<th>e, m</th>" in page and "<th>mean e, m</th>" in page


def test_a_survey_far_from_the_rigs_own_measurement_is_flagged_in_the_report(srv: Served) -> None:
    """The rig measured its collars on the plan's (e 0); the paper's Table 4 survey puts them
    centimetres off: the report says so and flags it. A survey that agrees is not flagged."""
    c, h = srv.as_("operator")
    plan = _upload(srv, PLANS / "traelen.json")
    rid = c.post("/api/rounds", json={"plan_id": plan["id"]}, headers=h).json()["id"]
    drilled(srv, rid, [str(i) for i in range(1, 8)])
    table4 = (PLANS / "traelen-as-drilled.json").read_bytes()
    r = c.post(f"/api/rounds/{rid}/as-drilled", files={"file": ("t4.json", table4)}, headers=h)
    assert r.status_code == 200, r.text
    said = c.get(f"/api/rounds/{rid}/report", headers=h).json()["record"]["the rig's own estimate"]
    assert said.startswith("mean e 0.0 cm over 7 holes; the survey's collars are ")
    assert said.endswith(
        ": more than 5 cm, check the survey's frame and registration, or the rig's calibration"
    )
    agrees = {
        "frame": "rig",
        "holes": [
            {"id": x.id, "collar": [v + 0.01 for v in x.collar], "toe": list(x.toe)}
            for x in load_plan(PLANS / "traelen.json").holes
        ],
    }
    r = c.post(
        f"/api/rounds/{rid}/as-drilled",
        files={"file": ("ok.json", json.dumps(agrees).encode())},
        headers=h,
    )
    assert r.status_code == 200, r.text
    said = c.get(f"/api/rounds/{rid}/report", headers=h).json()["record"]["the rig's own estimate"]
    assert (
        said
        == "mean e 0.0 cm over 7 holes; the survey's collars are 1.7 cm from the rig's on average"
    )
