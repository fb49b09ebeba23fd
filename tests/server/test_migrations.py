"""The schema's migrations on a real SQLite file: a database of the previous revision, with
rounds in it, brought to head keeps every row."""

from __future__ import annotations

import sqlite3
from pathlib import Path

from alembic import command
from alembic.config import Config

from server.db import open_database

MIGRATIONS = Path(__file__).resolve().parents[2] / "server" / "migrations"


def _at_revision(tmp_path: Path, revision: str) -> tuple[Path, str]:
    """A new SQLite file brought to ``revision``: its path and URL."""
    path = tmp_path / "jumbo.db"
    url = f"sqlite:///{path}"
    cfg = Config()
    cfg.set_main_option("script_location", str(MIGRATIONS))
    cfg.set_main_option("sqlalchemy.url", url)
    command.upgrade(cfg, revision)
    return path, url


def test_rounds_never_sent_get_a_tag_and_rounds_sent_keep_the_id_their_rig_knows(
    tmp_path: Path,
) -> None:
    path, url = _at_revision(tmp_path, "0001")
    with sqlite3.connect(path) as c:
        for rid, status in ((1, "finished"), (2, "running"), (3, "approved"), (4, "created")):
            c.execute(
                "INSERT INTO rounds (id, plan_id, rig_id, status, excluded, created_by, "
                "created_at) VALUES (?, 1, 'r1', ?, '[]', 'olga', '2026-12-01 00:00:00')",
                (rid, status),
            )
    db = open_database(url)  # to head, as the server does at start
    from server.db import RoundRow

    with db.session() as s:
        names = {r.id: r.rig_round for r in s.query(RoundRow).order_by(RoundRow.id)}
    db.engine.dispose()
    assert names[1] == "R1" and names[2] == "R2"  # the rig's journal knows them so
    for rid in (3, 4):
        assert names[rid].startswith(f"R{rid}-") and len(names[rid]) == len(f"R{rid}-") + 8
    assert names[3] != names[4].replace("R4", "R3")


def test_users_from_before_disabling_stay_enabled_and_keep_their_password(tmp_path: Path) -> None:
    path, url = _at_revision(tmp_path, "0004")
    with sqlite3.connect(path) as c:
        c.execute(
            "INSERT INTO users (id, username, password_hash, role, must_change_password, "
            "created_at) VALUES (1, 'olga', 'h', 'operator', 0, '2026-12-01 00:00:00')"
        )
    db = open_database(url)
    from server.db import User

    with db.session() as s:
        u = s.get(User, 1)
        assert u is not None and (u.username, u.password_hash, u.disabled) == ("olga", "h", False)
    db.engine.dispose()
