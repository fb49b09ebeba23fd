"""A random tag per round, so the id a controller knows a round by (``R<id>-<tag>``) is this
console's round and no other's: two consoles (or one whose database was made again) both have
a round 1.

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-17
"""

from __future__ import annotations

import secrets

import sqlalchemy as sa
from alembic import op

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None


NEVER_SENT = ("created", "checked", "approved")
"""Rounds no rig has heard of yet: they get their tag now."""


def upgrade() -> None:
    with op.batch_alter_table("rounds") as t:
        t.add_column(sa.Column("tag", sa.String(16), nullable=True))
    # a round already sent keeps no tag: the controllers' journals know it as ``R<id>``
    rounds = sa.table(
        "rounds",
        sa.column("id", sa.Integer),
        sa.column("status", sa.String),
        sa.column("tag", sa.String),
    )
    conn = op.get_bind()
    for (rid,) in conn.execute(sa.select(rounds.c.id).where(rounds.c.status.in_(NEVER_SENT))):
        conn.execute(rounds.update().where(rounds.c.id == rid).values(tag=secrets.token_hex(4)))


def downgrade() -> None:
    with op.batch_alter_table("rounds") as t:
        t.drop_column("tag")
