"""A throwaway PostgreSQL server for the tests, from Debian's packages (``make test`` installs
them): ``initdb`` in a temporary folder, listening on 127.0.0.1 at a free port, stopped at the
end. As root (CI), the server runs as the ``postgres`` user, which PostgreSQL requires."""

from __future__ import annotations

import glob
import os
import shutil
import subprocess
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from controller.localhost import free_port, wait_port


def _bin(name: str) -> str:
    found = sorted(glob.glob(f"/usr/lib/postgresql/*/bin/{name}"))
    if found:
        return found[-1]
    path = shutil.which(name)
    if path is None:
        raise RuntimeError(
            f"PostgreSQL's {name} is not installed: `make test` installs Debian's postgresql"
        )
    return path


def _as_owner(cmd: list[str]) -> list[str]:
    return ["runuser", "-u", "postgres", "--", *cmd] if os.geteuid() == 0 else cmd


@contextmanager
def postgres_server() -> Iterator[str]:
    """Yields a SQLAlchemy URL of an empty database ``jumbo`` on a fresh server."""
    root = Path(tempfile.mkdtemp(prefix="jumbo-pg-"))
    data = root / "data"
    data.mkdir()
    if os.geteuid() == 0:
        shutil.chown(root, "postgres")
        shutil.chown(data, "postgres")
    port = free_port()
    subprocess.run(
        _as_owner([_bin("initdb"), "-D", str(data), "-U", "jumbo", "--auth=trust", "-E", "UTF8"]),
        check=True,
        capture_output=True,
    )
    log = root / "server.log"
    subprocess.run(
        _as_owner(
            [
                _bin("pg_ctl"),
                "-D",
                str(data),
                "-l",
                str(log),
                "-o",
                f"-c listen_addresses=127.0.0.1 -p {port} -c unix_socket_directories={root} -c fsync=off",
                "-w",
                "start",
            ]
        ),
        check=True,
        capture_output=True,
    )
    try:
        assert wait_port(port, 30), log.read_text() if log.exists() else "no log"
        subprocess.run(
            _as_owner(
                [_bin("createdb"), "-h", "127.0.0.1", "-p", str(port), "-U", "jumbo", "jumbo"]
            ),
            check=True,
            capture_output=True,
        )
        yield f"postgresql+psycopg://jumbo@127.0.0.1:{port}/jumbo"
    finally:
        subprocess.run(
            _as_owner([_bin("pg_ctl"), "-D", str(data), "-m", "immediate", "stop"]),
            capture_output=True,
        )
        shutil.rmtree(root, ignore_errors=True)


def reset(url: str) -> None:
    """An empty schema for the next test (the server migrates it again)."""
    from sqlalchemy import create_engine, text

    engine = create_engine(url)
    with engine.begin() as conn:
        conn.execute(text("DROP SCHEMA public CASCADE; CREATE SCHEMA public"))
    engine.dispose()
