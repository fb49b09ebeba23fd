"""What the browser tests share: `jumbo up` for a console test, and its screenshots (in
``var/test-artifacts/``, or ``JUMBO_TEST_ARTIFACTS``)."""

from __future__ import annotations

import os
import signal
import subprocess
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from tests.server_fixtures import start_jumbo_up

ROOT = Path(__file__).resolve().parents[2]
ARTIFACTS = Path(os.environ.get("JUMBO_TEST_ARTIFACTS", ROOT / "var" / "test-artifacts"))


@contextmanager
def console_up(data: Path, *extra: str) -> Iterator[tuple[str, str, subprocess.Popen[bytes]]]:
    """`jumbo up` on soft simulated rock (``--penetration 0.5``: a 5 m hole in 10 s), with
    ``extra`` arguments: its URL (with the trailing slash), the one-time password and the
    process; stopped by one Ctrl-C."""
    proc, url, password = start_jumbo_up(data, "--penetration", "0.5", *extra)
    try:
        yield url + "/", password, proc
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(30)
            except subprocess.TimeoutExpired:
                proc.kill()


def shot(page, name: str) -> None:  # type: ignore[no-untyped-def]
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / f"{name}.png"), full_page=True)


def log_in(page, url: str, user: str, one_time: str, new_password: str, expect) -> None:  # type: ignore[no-untyped-def]
    """Log in with a one-time password, then choose one's own: the Rounds page."""
    page.goto(url)
    page.fill("input[name=username]", user)
    page.fill("input[name=password]", one_time)
    page.click("button[type=submit]")
    page.wait_for_url("**#/password")
    page.fill("input[name=old_password]", one_time)
    page.fill("input[name=new_password]", new_password)
    page.click("button[type=submit]")
    expect(page.locator("h1")).to_have_text("Rounds")
