"""How often what a round's holes are shown from has changed (its check, exclusions, as-drilled
survey): a server keeps a round's holes made until it does, and reads no check to know.

Revision ID: 0009
Revises: 0008
Create Date: 2026-12-25
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0009"
down_revision = "0008"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("rounds") as t:
        t.add_column(sa.Column("holes_changes", sa.Integer, nullable=False, server_default="0"))


def downgrade() -> None:
    with op.batch_alter_table("rounds") as t:
        t.drop_column("holes_changes")
