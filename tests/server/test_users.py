"""An admin's users: list, add with a one-time password, change a role, disable, reset a
password. Every change ends the user's sessions, and the last enabled admin is kept."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from tests.server_fixtures import PASSWORD, Served, login, serve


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
    for change in ({"disabled": True}, {"role": "operator"}, {"role": "viewer", "disabled": True}):
        r = c.patch("/api/auth/users/adam", json=change, headers=h)
        assert r.status_code == 409, r.text
        assert "last enabled admin" in r.json()["detail"]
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
