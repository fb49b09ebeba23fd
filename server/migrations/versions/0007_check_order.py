"""The drilling order a check found: the operator sees the order (and its boom move time)
before approving it, and the approval fixes that order.

Revision ID: 0007
Revises: 0006
Create Date: 2026-12-24
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0007"
down_revision = "0006"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("rounds") as t:
        t.add_column(sa.Column("check_order", sa.JSON, nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("rounds") as t:
        t.drop_column("check_order")
