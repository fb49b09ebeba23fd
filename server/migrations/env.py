"""Alembic environment: the URL comes from the caller (``server.db.upgrade``), never from a file."""

from __future__ import annotations

from alembic import context
from sqlalchemy import create_engine

from server.db import Base

config = context.config


def run() -> None:
    url = config.get_main_option("sqlalchemy.url")
    assert url, "server.db.upgrade sets sqlalchemy.url"
    engine = create_engine(url)
    with engine.connect() as conn:
        context.configure(
            connection=conn,
            target_metadata=Base.metadata,
            render_as_batch=url.startswith("sqlite"),
        )
        with context.begin_transaction():
            context.run_migrations()
    engine.dispose()


run()
