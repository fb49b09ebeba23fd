"""A random tag per round, so the id a controller knows a round by (``R<id>-<tag>``) is this
console's round and no other's: two consoles (or one whose database was made again) both have
a round 1.

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-17
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None


def upgrade() -> None:
    # rounds made before this keep no tag: the controllers' journals know them as ``R<id>``
    with op.batch_alter_table("rounds") as t:
        t.add_column(sa.Column("tag", sa.String(16), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("rounds") as t:
        t.drop_column("tag")
