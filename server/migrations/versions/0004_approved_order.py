"""The drilling order a round was approved with: the start sends that order, so the operator
approves the order the rig will drill (the solver for big faces is time-limited and need not
find the same order twice).

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-18
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0004"
down_revision = "0003"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("rounds") as t:
        t.add_column(sa.Column("drill_order", sa.JSON, nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("rounds") as t:
        t.drop_column("drill_order")
