"""A real server on a real SQLite file (in-process ASGI client), with users of every role."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from fastapi import FastAPI
from fastapi.testclient import TestClient

from server.app import bootstrap, create_app
from server.auth import add_user
from server.deps import AppContext
from server.settings import Settings

PASSWORD = "correct horse battery"


@dataclass
class Served:
    ctx: AppContext
    app: FastAPI
    anon: TestClient
    users: dict[str, tuple[TestClient, str]]
    """role → (client logged in with that role, its CSRF token)."""

    def as_(self, role: str) -> tuple[TestClient, dict[str, str]]:
        client, csrf = self.users[role]
        return client, {"X-CSRF-Token": csrf}


def login(client: TestClient, username: str, password: str) -> str:
    r = client.post("/api/auth/login", json={"username": username, "password": password})
    assert r.status_code == 200, r.text
    return str(r.json()["csrf_token"])


def serve(data_dir: Path, connect_rigs: bool = False, **settings: object) -> Iterator[Served]:
    ctx, first = bootstrap(Settings(data_dir=data_dir, dev_mode=True, viewer=False, **settings))  # type: ignore[arg-type]
    assert first is not None
    with ctx.db.session() as s:
        add_user(s, "olga", PASSWORD, "operator")
        add_user(s, "vera", PASSWORD, "viewer")
        add_user(s, "adam", PASSWORD, "admin")
    app = create_app(ctx, connect_rigs=connect_rigs)
    clients = []
    try:
        with TestClient(app) as anon:
            users = {}
            for role, name in (("operator", "olga"), ("viewer", "vera"), ("admin", "adam")):
                c = TestClient(app)
                c.__enter__()
                clients.append(c)
                users[role] = (c, login(c, name, PASSWORD))
            yield Served(ctx, app, anon, users)
    finally:
        for c in clients:
            c.__exit__(None, None, None)
