"""An admin's users: list, add with a one-time password, change a role, disable, reset a
password. Every change ends the user's sessions, and the last enabled admin is kept."""

from __future__ import annotations

import re
import threading
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from sqlalchemy import select
from starlette.websockets import WebSocketDisconnect

from server.api import live as live_api
from server.auth import USERNAME, add_user, hash_password
from server.db import AuditRow, User
from tests.server_fixtures import PASSWORD, ROOT, Served, login, serve


@pytest.fixture
def srv(tmp_path: Path, database_url: str) -> Iterator[Served]:
    yield from serve(tmp_path, database_url=database_url)


def _users(srv: Served) -> dict[str, dict]:  # type: ignore[type-arg]
    c, _ = srv.as_("admin")
    r = c.get("/api/auth/users")
    assert r.status_code == 200, r.text
    return {u["username"]: u for u in r.json()}


def test_the_list_names_every_user_with_role_and_state_and_no_secret(srv: Served) -> None:
    users = _users(srv)
    assert {"admin", "adam", "olga", "vera"} <= set(users)
    assert users["olga"]["role"] == "operator" and users["olga"]["disabled"] is False
    assert users["admin"]["must_change_password"] is True  # the first admin's one-time password
    assert all(u["one_time_password"] is None for u in users.values())
    assert all("hash" not in k for u in users.values() for k in u)


def test_an_added_user_gets_a_one_time_password_shown_once(srv: Served) -> None:
    c, h = srv.as_("admin")
    r = c.post("/api/auth/users", json={"username": "nina", "role": "viewer"}, headers=h)
    assert r.status_code == 201, r.text
    one_time = r.json()["one_time_password"]
    assert one_time and len(one_time) >= 10
    assert _users(srv)["nina"]["one_time_password"] is None
    with TestClient(srv.app) as n:
        login(n, "nina", one_time)
        assert n.get("/api/auth/me").json()["must_change_password"] is True
        # as every viewer's route, the round's live socket waits for her own password (a review
        # opened it, and the 3D view's, with the one-time one; the 3D view's socket runs the same
        # check, server/deps.py websocket_login, and this server has no viewer to reach it by)
        plan = (ROOT / "plans" / "traelen.json").read_bytes()
        pid = c.post("/api/plans", files={"file": ("t.json", plan)}, headers=h).json()["id"]
        rid = c.post("/api/rounds", json={"plan_id": pid}, headers=h).json()["id"]
        assert n.get(f"/api/rounds/{rid}").status_code == 403
        path = f"/api/rounds/{rid}/live"
        with pytest.raises(WebSocketDisconnect) as closed, n.websocket_connect(path) as ws:
            ws.receive_json()
        assert closed.value.code == 4401  # the login refused (4404: no such round)


def test_disabling_ends_the_session_and_refuses_the_login_until_enabled(srv: Served) -> None:
    c, h = srv.as_("admin")
    olga, olga_h = srv.as_("operator")
    assert olga.get("/api/auth/me").status_code == 200
    r = c.patch("/api/auth/users/olga", json={"disabled": True}, headers=h)
    assert r.status_code == 200 and r.json()["disabled"] is True
    assert olga.get("/api/auth/me").status_code == 401  # her open session is gone
    assert olga.post("/api/rigs/r1/estop", headers=olga_h).status_code == 401
    with TestClient(srv.app) as again:
        r = again.post("/api/auth/login", json={"username": "olga", "password": PASSWORD})
        assert r.status_code == 401 and r.json()["detail"] == "wrong user name or password"
    assert c.patch("/api/auth/users/olga", json={"disabled": False}, headers=h).status_code == 200
    with TestClient(srv.app) as again:
        login(again, "olga", PASSWORD)


def test_a_role_change_takes_effect_at_the_next_login(srv: Served) -> None:
    c, h = srv.as_("admin")
    vera, _ = srv.as_("viewer")
    r = c.patch("/api/auth/users/vera", json={"role": "operator"}, headers=h)
    assert r.status_code == 200 and r.json()["role"] == "operator"
    assert vera.get("/api/auth/me").status_code == 401
    with TestClient(srv.app) as v:
        login(v, "vera", PASSWORD)
        assert v.get("/api/auth/me").json()["role"] == "operator"


def test_a_reset_password_ends_the_sessions_and_must_be_changed(srv: Served) -> None:
    c, h = srv.as_("admin")
    olga, _ = srv.as_("operator")
    r = c.post("/api/auth/users/olga/reset-password", headers=h)
    assert r.status_code == 200, r.text
    one_time = r.json()["one_time_password"]
    assert r.json()["must_change_password"] is True
    assert olga.get("/api/auth/me").status_code == 401
    with TestClient(srv.app) as o:
        r = o.post("/api/auth/login", json={"username": "olga", "password": PASSWORD})
        assert r.status_code == 401  # the old password is gone
        login(o, "olga", one_time)
        assert o.get("/api/plans").json()["detail"] == "change the one-time password first"


def test_the_last_enabled_admin_is_kept_and_a_refusal_changes_nothing(srv: Served) -> None:
    c, h = srv.as_("admin")  # adam; the first admin "admin" is the other
    assert c.patch("/api/auth/users/admin", json={"disabled": True}, headers=h).status_code == 200
    before = _users(srv)
    for change, why in (
        ({"role": "operator"}, "last enabled admin"),
        ({"role": "viewer"}, "last enabled admin"),
        ({"disabled": True}, "yourself"),  # only the last admin could: themself
        ({"role": "viewer", "disabled": True}, "yourself"),
    ):
        r = c.patch("/api/auth/users/adam", json=change, headers=h)
        assert r.status_code == 409, r.text
        assert why in r.json()["detail"]
    assert _users(srv) == before
    assert c.get("/api/auth/me").status_code == 200  # and adam is still logged in


def test_unknown_users_and_bad_changes_are_refused_by_name(srv: Served) -> None:
    c, h = srv.as_("admin")
    r = c.patch("/api/auth/users/nobody", json={"disabled": True}, headers=h)
    assert r.status_code == 404 and "nobody" in r.json()["detail"]
    assert c.post("/api/auth/users/nobody/reset-password", headers=h).status_code == 404
    r = c.patch("/api/auth/users/olga", json={"role": "superuser"}, headers=h)
    assert r.status_code == 422 and "role" in r.text
    assert _users(srv)["olga"]["role"] == "operator"


def test_an_admin_neither_disables_nor_resets_themself(srv: Served) -> None:
    c, h = srv.as_("admin")
    for r in (
        c.patch("/api/auth/users/adam", json={"disabled": True}, headers=h),
        c.post("/api/auth/users/adam/reset-password", headers=h),
    ):
        assert r.status_code == 409 and "yourself" in r.json()["detail"], r.text
    assert c.get("/api/auth/me").status_code == 200


@pytest.mark.parametrize("loose", ["yes", "true", 1, 0, None, [True]])
def test_disabled_takes_a_json_boolean_only(srv: Served, loose: object) -> None:
    c, h = srv.as_("admin")
    r = c.patch("/api/auth/users/olga", json={"disabled": loose}, headers=h)
    if loose is None:  # null: no change asked
        assert r.status_code == 200
    else:
        assert r.status_code == 422, r.text
    assert _users(srv)["olga"]["disabled"] is False


@given(name=st.one_of(st.text(max_size=70), st.from_regex(r"[A-Za-z0-9_-]{1,64}", fullmatch=True)))
@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
def test_a_user_name_is_ascii_and_unique_whatever_its_case(srv: Served, name: str) -> None:
    before = {n.lower() for n in _users(srv)}
    c, h = srv.as_("admin")
    r = c.post("/api/auth/users", json={"username": name, "role": "viewer"}, headers=h)
    if re.fullmatch(r"[A-Za-z0-9_-]{1,64}", name) is None:
        assert r.status_code == 422, (name, r.text)
    elif name.lower() in before:
        assert r.status_code == 409 and "exists" in r.json()["detail"], (name, r.text)
    else:
        assert r.status_code == 201, (name, r.text)
    assert len(_users(srv)) == len(before) + (r.status_code == 201)


def test_look_alikes_of_a_name_are_refused() -> None:
    for name in ("аdmin", "ａｄｍｉｎ", "admin²", "Ⅻ", "٣٤"):
        assert USERNAME.fullmatch(name) is None, name


def test_user_changes_are_in_the_audit(srv: Served) -> None:
    c, h = srv.as_("admin")
    c.post("/api/auth/users", json={"username": "nina", "role": "viewer"}, headers=h)
    c.patch("/api/auth/users/nina", json={"role": "operator", "disabled": True}, headers=h)
    c.post("/api/auth/users/nina/reset-password", headers=h)
    with srv.ctx.db.session() as db:
        rows = [(a.username, a.action, a.detail) for a in db.scalars(select(AuditRow))]
    assert ("adam", "user add", "nina (viewer)") in rows
    assert ("adam", "user change", "nina: role viewer to operator, disabled") in rows
    assert ("adam", "password reset", "nina") in rows


RACES = 6


def _race(requests: list[tuple[TestClient, str, dict[str, str]]]) -> list[int]:
    """The PATCHes (demote to viewer) at the same moment, each from its own thread."""
    gate = threading.Barrier(len(requests))

    def one(req: tuple[TestClient, str, dict[str, str]]) -> int:
        client, user, headers = req
        gate.wait()
        r = client.patch(f"/api/auth/users/{user}", json={"role": "viewer"}, headers=headers)
        return r.status_code

    with ThreadPoolExecutor(len(requests)) as pool:
        return list(pool.map(one, requests))


def _enabled_admins(srv: Served) -> list[str]:
    with srv.ctx.db.session() as db:
        return [
            u.username for u in db.scalars(select(User)) if u.role == "admin" and not u.disabled
        ]


@pytest.mark.parametrize("shape", ["each other", "themselves"])
def test_two_admins_at_once_never_leave_none_and_never_fail_with_500(
    srv: Served, shape: str
) -> None:
    """The last-admin rule under a race: with exactly two enabled admins, both demote at the
    same moment (each other, or each themself). One wins; the other is refused (its session
    ended: 401; its role gone: 403; or the rule: 409). Never 500, never no admin. ``RACES`` times, on both
    databases (each race is two logins: argon2, a tenth of a second each)."""
    with srv.ctx.db.session() as db:
        add_user(db, "bea", PASSWORD, "admin")
        db.scalars(select(User).where(User.username == "admin")).one().disabled = True
    for _ in range(RACES):
        with srv.ctx.db.session() as db:  # two enabled admins again
            for u in db.scalars(select(User).where(User.username.in_(("adam", "bea")))):
                u.role = "admin"
        with TestClient(srv.app) as a, TestClient(srv.app) as b:
            ah = {"X-CSRF-Token": login(a, "adam", PASSWORD)}
            bh = {"X-CSRF-Token": login(b, "bea", PASSWORD)}
            targets = ("bea", "adam") if shape == "each other" else ("adam", "bea")
            codes = _race([(a, targets[0], ah), (b, targets[1], bh)])
        assert 500 not in codes, codes
        # the loser: its session ended (401), its admin role already gone (403), or the rule
        # (409); the users' lock orders them, so no deadlock, no 503
        assert sorted(codes)[0] == 200 and sorted(codes)[1] in (401, 403, 409), codes
        assert len(_enabled_admins(srv)) == 1, codes


def test_one_name_whatever_its_case_also_when_two_admins_add_it_at_once(srv: Served) -> None:
    """ "Nina" and "nina" added at the same moment by two admins: one is added (201), the other
    refused (409); never both, never a 500."""
    with srv.ctx.db.session() as db:
        add_user(db, "bea", PASSWORD, "admin")
    with TestClient(srv.app) as a, TestClient(srv.app) as b:
        heads = [{"X-CSRF-Token": login(c, n, PASSWORD)} for c, n in ((a, "adam"), (b, "bea"))]
        for i in range(RACES):
            gate = threading.Barrier(2)

            def one(
                c: TestClient, h: dict[str, str], name: str, gate: threading.Barrier = gate
            ) -> int:
                gate.wait()
                body = {"username": name, "role": "viewer"}
                return c.post("/api/auth/users", json=body, headers=h).status_code

            with ThreadPoolExecutor(2) as pool:
                codes = sorted(pool.map(one, (a, b), heads, (f"Nina{i}", f"nina{i}")))
            assert codes[0] == 201 and codes[1] == 409, codes
            with srv.ctx.db.session() as db:
                names = [
                    u.username for u in db.scalars(select(User)) if u.username.lower() == f"nina{i}"
                ]
            assert len(names) == 1, names


def test_a_reset_at_the_moment_of_a_password_change_always_wins(srv: Served) -> None:
    """An admin resets olga's password while she changes it (her argon2 hashes take a while):
    whichever comes first, the reset holds. She must change the one-time password, and no
    session of hers is left: a change that began before the reset is refused (401), never
    written over it with a session of its own."""
    from server.db import LoginSession

    admin, ah = srv.as_("admin")
    for _ in range(RACES):
        with TestClient(srv.app) as o:
            oh = {"X-CSRF-Token": login(o, "olga", PASSWORD)}
            gate = threading.Barrier(2)

            def change(
                o: TestClient = o, oh: dict[str, str] = oh, gate: threading.Barrier = gate
            ) -> int:
                gate.wait()
                body = {"old_password": PASSWORD, "new_password": "olga's own words"}
                return o.post("/api/auth/password", json=body, headers=oh).status_code

            def reset(gate: threading.Barrier = gate) -> int:
                gate.wait()
                return admin.post("/api/auth/users/olga/reset-password", headers=ah).status_code

            with ThreadPoolExecutor(2) as pool:
                changed, was_reset = pool.submit(change), pool.submit(reset)
                codes = (changed.result(), was_reset.result())
        assert codes[1] == 200 and codes[0] in (200, 401), codes
        with srv.ctx.db.session() as db:
            olga = db.scalars(select(User).where(User.username == "olga")).one()
            assert olga.must_change_password, codes
            left = db.scalars(select(LoginSession).where(LoginSession.user_id == olga.id)).all()
            assert left == [], codes
            olga.password_hash = hash_password(PASSWORD)  # for the next race
            olga.must_change_password = False


def test_a_live_socket_refused_at_its_second_check_leaves_no_subscriber(
    srv: Served, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The socket's login is checked again once subscribed (a disable may come between): a
    refusal there, or an error, must not leave the subscriber behind."""
    c, h = srv.as_("operator")
    plan = ROOT / "plans" / "traelen.json"
    with plan.open("rb") as f:
        pid = c.post("/api/plans", files={"file": ("t.json", f)}, headers=h).json()["id"]
    rid = c.post(
        "/api/rounds", json={"plan_id": pid, "survey_id": None, "rig_id": "r1"}, headers=h
    ).json()["id"]
    live = srv.ctx.live
    assert live is not None
    calls = {"n": 0}
    real = live_api.websocket_login

    def second_fails(ws):  # type: ignore[no-untyped-def]
        calls["n"] += 1
        if calls["n"] == 2:
            raise RuntimeError("the database went away between the checks")
        return real(ws)

    monkeypatch.setattr(live_api, "websocket_login", second_fails)
    with pytest.raises(WebSocketDisconnect), c.websocket_connect(f"/api/rounds/{rid}/live") as ws:
        ws.receive_json()
    assert calls["n"] == 2
    assert live.watchers() == 0
