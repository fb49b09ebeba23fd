"""A fleet: two simulated rigs, each with its controller, behind a Zenoh router (``jumbo up
--rigs r1,r2 --router``), one server; a round on each at the same time, both shown in the
console (Chromium)."""

from __future__ import annotations

import subprocess
import time
from pathlib import Path

import pytest

from tests.server_fixtures import (
    CHROMIUM,
    CHROMIUM_FLAGS,
    PASSWORD,
    ROOT,
    api_session,
    start_jumbo_up,
    stop,
)

# a whole rig as real-time processes: one such test at a time (tests/conftest.py)
pytestmark = pytest.mark.realtime


def _wait(cond, timeout_s: float, what: str) -> None:  # type: ignore[no-untyped-def]
    end = time.monotonic() + timeout_s
    while not cond():
        assert time.monotonic() < end, f"timed out waiting for {what}"
        time.sleep(0.3)


def _console_shows_both(url: str, rounds: list[int]) -> None:
    """In Chromium: both rigs online in the console's bar, both rounds running in the list."""
    from playwright.sync_api import expect, sync_playwright

    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_FLAGS)
        try:
            page = browser.new_page()
            page.set_default_timeout(45_000)
            expect.set_options(timeout=45_000)
            page.goto(url)
            page.fill("input[name=username]", "admin")
            page.fill("input[name=password]", PASSWORD)
            page.click("button[type=submit]")
            expect(page.locator("h1")).to_have_text("Rounds")
            expect(page.locator("#rigs .rig.on")).to_have_text(["rig r1", "rig r2"])
            for rid, rig in zip(rounds, ("r1", "r2"), strict=True):
                row = page.locator("tr", has=page.locator(f"a[href='#/rounds/{rid}']"))
                expect(row.locator(".badge")).to_have_text("running")
                expect(row.locator("td").nth(4)).to_have_text(rig)
        finally:
            browser.close()


def test_two_rigs_through_a_router_drill_at_the_same_time(tmp_path: Path) -> None:
    proc, url, one_time = start_jumbo_up(
        tmp_path / "d", "--rigs", "r1,r2", "--router", "--penetration", "0.5", "--no-viewer"
    )
    try:
        c, h = api_session(url, one_time)

        def rigs() -> list[dict]:  # type: ignore[type-arg]
            r = c.get("/api/rigs")
            assert r.status_code == 200, r.text
            return r.json()  # type: ignore[no-any-return]

        _wait(lambda: len(rigs()) == 2 and all(r["online"] for r in rigs()), 60, "both rigs online")
        assert [r["rig_id"] for r in rigs()] == ["r1", "r2"]
        ps = subprocess.run(["ps", "-eww", "-o", "ppid=,args="], capture_output=True, text=True)
        ctl = [
            ln
            for ln in ps.stdout.splitlines()
            if "-m controller controller" in ln and ln.split()[0] == str(proc.pid)
        ]
        # each controller a client of the router, over TLS, as its own identity
        assert len(ctl) == 2, ctl
        for rig, ln in zip(
            ("r1", "r2"), sorted(ctl, key=lambda ln: ln.split("--rig-id ")[1]), strict=True
        ):
            assert "--zenoh-mode client --connect tls/127.0.0.1:" in ln, ln
            assert f"--zenoh-credentials {tmp_path / 'd' / 'zenoh' / f'rig-{rig}.cred'}" in ln, ln
            assert "--tls-ca " in ln, ln
        router_log = (tmp_path / "d" / "router.log").read_text()
        assert "listens on tls/127.0.0.1:" in router_log and "access control on" in router_log
        plan = c.post(
            "/api/plans",
            files={"file": ("t.json", (ROOT / "plans" / "traelen.json").read_bytes())},
            headers=h,
        ).json()
        rounds = []
        for rig in ("r1", "r2"):
            rnd = c.post(
                "/api/rounds", json={"plan_id": plan["id"], "rig_id": rig}, headers=h
            ).json()
            c.put(
                f"/api/rounds/{rnd['id']}/excluded",
                json={"holes": ["2", "3", "4", "5", "6", "7"]},
                headers=h,
            ).raise_for_status()
            c.post(f"/api/rounds/{rnd['id']}/check", headers=h).raise_for_status()
            rounds.append(rnd["id"])
        for rid in rounds:
            _wait(lambda rid=rid: c.get(f"/api/rounds/{rid}").json()["ready"], 30, "ready")
            c.post(f"/api/rounds/{rid}/approve", headers=h).raise_for_status()
        for rid in rounds:
            r = c.post(f"/api/rounds/{rid}/start", headers=h)
            assert r.status_code == 200, r.text
        # both drilling at once
        _wait(
            lambda: all(
                (c.get(f"/api/rounds/{rid}").json()["state"] or {}).get("phase")
                in ("MOVE", "APPROACH", "COLLAR", "DRILL", "RETRACT", "RETRACT_DRILL")
                for rid in rounds
            ),
            30,
            "both rounds moving",
        )
        try:
            _console_shows_both(url, rounds)
        except AssertionError:
            for rid in rounds:  # what the rigs said, in the CI log
                d = c.get(f"/api/rounds/{rid}").json()
                print(rid, d["status"], d["state"])
            raise
        for rid in rounds:
            _wait(
                lambda rid=rid: c.get(f"/api/rounds/{rid}").json()["status"] == "finished",
                180,
                "the end",
            )
        for rid, rig in zip(rounds, ("r1", "r2"), strict=True):
            d = c.get(f"/api/rounds/{rid}").json()
            assert d["rig_id"] == rig and d["holes"][0]["status"] == "drilled"
            assert [x["status"] for x in d["holes"][1:]] == ["excluded"] * 6
            ev = c.get(f"/api/rounds/{rid}/events").json()
            assert sum(e["kind"] == "hole_drilled" for e in ev) == 1
    finally:
        assert stop(proc) == 0
