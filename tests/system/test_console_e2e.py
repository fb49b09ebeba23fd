"""The operator's whole journey in real Chromium against `jumbo up` (server, controller,
simulated rig and CAN hub as real processes). Screenshots go to ``var/test-artifacts/``.

The simulated rock is soft (``--penetration 0.5``: a 5 m hole in 10 s) and the operator excludes
five of the seven Trælen holes, so the round finishes in about a minute and a half.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.server_fixtures import CHROMIUM, CHROMIUM_FLAGS, listeners_of, start_jumbo_up
from tests.system.console import console_up, log_in, shot

REALTIME = pytest.mark.realtime  # a whole rig as processes: one at a time (tests/conftest.py)

ROOT = Path(__file__).resolve().parents[2]
NEW_PASSWORD = "tunnel face 2026"


@pytest.fixture
def up(tmp_path: Path) -> Iterator[tuple[str, str, subprocess.Popen[bytes]]]:
    with console_up(tmp_path / "data") as got:
        try:
            yield got
        finally:
            # shown only when the test fails: every stop the controller made, and why
            for log in sorted((tmp_path / "data" / "rigs").glob("*/controller.log")):
                print(f"--- {log}", *log.read_text(errors="replace").splitlines()[-40:], sep="\n")


@REALTIME
def test_operator_journey_in_chromium(
    up: tuple[str, str, subprocess.Popen[str]], tmp_path: Path
) -> None:
    """The whole journey, as an operator's browser makes it; then one Ctrl-C with the round
    page still open stops everything, and no page leave or shutdown logged a traceback."""
    from playwright.sync_api import expect, sync_playwright

    url, one_time, proc = up
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_FLAGS)
        page = browser.new_page(viewport={"width": 1280, "height": 900}, accept_downloads=True)
        page.set_default_timeout(45_000)
        expect.set_options(timeout=45_000)  # a loaded 2-core machine renders the 3D view slowly
        errors: list[str] = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        try:
            scan = next((tmp_path / "data").glob("rigs/*/face-scan.ply"))  # the simulated scanner's
            _journey(page, url, one_time, expect, scan)
            # one Ctrl-C with the round page open, its live socket and 3D view connected
            t0 = time.monotonic()
            proc.send_signal(signal.SIGINT)
            rc = proc.wait(30)
            print(f"jumbo up stopped {time.monotonic() - t0:.1f} s after one Ctrl-C, a tab open")
            assert rc == 0
        except BaseException:
            shot(page, "failure")
            for sel in ("#progress-text", "#events"):  # what the operator saw, in the CI log
                if page.locator(sel).count():
                    print(f"{sel}:", page.locator(sel).inner_text(timeout=5_000))
            raise
        finally:
            browser.close()
    assert errors == [], errors
    log = (tmp_path / "data.log").read_text(errors="replace")  # jumbo up's, by jumbo/launch.py
    assert "Traceback" not in log and "Exception in ASGI" not in log, log[-3000:]


def _login(page, url: str, one_time: str, expect) -> None:  # type: ignore[no-untyped-def]
    """Log in with the one-time password, then choose a real one."""
    log_in(page, url, "admin", one_time, NEW_PASSWORD, expect)


def _journey(page, url: str, one_time: str, expect, scan: Path) -> None:  # type: ignore[no-untyped-def]
    _login(page, url, one_time, expect)

    # a bad plan: the server's errors beside the file, nothing stored
    page.click("nav >> text=Plans")
    bad = Path(os.environ.get("TMPDIR", "/tmp")) / "bad-plan.csv"
    bad.write_text("id,x1,y1,z1,x2,y2,z2\n1,10,0,2,abc,0,2\n")
    page.set_input_files("input[type=file]", str(bad))
    page.click("button[type=submit]")
    expect(page.locator("#upload-errors")).to_contain_text("hole 1: x2")
    expect(page.locator("text=No plan yet")).to_be_visible()

    # the Trælen plan
    page.set_input_files("input[type=file]", str(ROOT / "plans" / "traelen.json"))
    page.click("button[type=submit]")
    expect(page.locator("h1")).to_contain_text("Plan 1")
    expect(page.locator(".face svg g.hole")).to_have_count(7)
    shot(page, "1-plan")

    # the survey, entered as the scanner gave it
    page.click("nav >> text=Surveys")
    page.fill("textarea[name=survey]", (ROOT / "plans" / "traelen-survey.json").read_text())
    page.click("button[type=submit]")
    expect(page.locator("text=Survey 1:")).to_be_visible()
    expect(page.locator("strong.ok")).to_contain_text("mm")
    shot(page, "2-survey")

    # the round: check, leave five holes out, approve, start
    page.click("nav >> text=Rounds")
    page.click("text=Create round")
    expect(page.locator("h1")).to_contain_text("Round 1")
    # the 3D view's start-up (software WebGL here) can hold the page's main thread for seconds
    expect(page.frame_locator("#viewer3d").locator("canvas").first).to_be_visible(timeout=90_000)
    # the face scan, as the survey scanner exported it (here the simulated one's, rig frame)
    page.set_input_files("#face-scan-file", str(scan))
    page.select_option("#face-scan-frame", "rig")
    page.click("#face-scan button[type=submit]")
    expect(page.locator("#face-scan-info")).to_contain_text("7 of 7 holes on it")
    page.click("#btn-check")
    expect(page.locator("#checklist li[data-key=reachable]")).to_have_class("ok")
    expect(page.locator("#checklist li[data-key=machine]")).to_have_class("ok", timeout=30_000)
    # the drilling order and its boom move time, before the approval fixes it
    expect(page.locator("#check-order")).to_contain_text("drilling order (least move time")
    expect(page.locator("#check-order")).to_contain_text("the approval fixes this order")
    # the check's own boom move time says which order it is in (it read as the round's)
    expect(page.locator("#check-travel")).to_contain_text("in the plan's order")
    for hole in ("3", "4", "5", "6", "7"):
        page.locator(f"#holes tr[data-hole='{hole}'] input[type=checkbox]").check()
        expect(page.locator(f"#holes tr[data-hole='{hole}'] td").nth(4)).to_have_text("excluded")
    expect(page.locator("#checklist li.bad")).to_have_count(0)
    expect(page.locator("#check-order")).to_contain_text("the approval orders the holes it")
    page.click("#btn-approve")
    expect(page.locator("#round-status")).to_have_text("approved")
    # the round's time predicted before the start, at the approval
    expect(page.locator("#time-left")).to_contain_text("predicted round time")
    expect(page.locator("#time-left")).to_contain_text("at the approval")
    shot(page, "3-approved")
    # an e-stop while idle latches: the start is refused until a confirmed reset
    page.click("#estop-all")
    expect(page.locator("#reset-all")).to_be_visible(timeout=10_000)
    page.click("#btn-start")
    expect(page.locator("#flash")).to_contain_text("reset it first")
    expect(page.locator("#round-status")).to_have_text("approved")
    page.once("dialog", lambda d: d.accept())
    page.click("#reset-all")
    try:
        expect(page.locator("#reset-all")).to_be_hidden(timeout=10_000)
    except AssertionError as exc:  # say what the console said (CI once: no clue)
        flash = page.locator("#flash").inner_text(timeout=2_000)
        raise AssertionError(f"the reset did not take; the console said: {flash!r}") from exc
    page.click("#btn-start")
    expect(page.locator("#round-status")).to_have_text("running")
    # the rig drills in the order the start chose (least boom travel): the first hole it names
    expect(page.locator("#progress-text")).to_contain_text(re.compile(r"hole \d"), timeout=10_000)
    found = re.search(r"hole (\d+)", page.locator("#progress-text").inner_text())
    assert found, page.locator("#progress-text").inner_text()
    first = found.group(1)
    # the face view marks the hole the rig is on (the rig names the round R<id>-<tag>)
    # (both from the same drawing, looked at together: on this soft rock the hole is drilled in
    # seconds, and CI once saw the rig on the next hole by the time the time-left had been read)
    expect(page.locator(f"#face g[data-hole='{first}'] circle")).to_have_attribute("r", "9")
    expect(page.locator("#face-sequence")).to_contain_text(f"current hole {first}")
    # the controller's prediction: the round's time, the time left and the finish
    expect(page.locator("#time-left")).to_contain_text("predicted round time", timeout=10_000)
    expect(page.locator("#time-left")).to_contain_text("time remaining")
    expect(page.locator("#time-left")).to_contain_text("finish about")
    # the current hole's depth as it is drilled (the rock drill's travel since collaring began)
    expect(page.locator("#progress-text")).to_contain_text(
        re.compile(r"drilled \d+\.\d\d of 5\.\d\d m"), timeout=60_000
    )

    # a hole completes: the table, the face view (green) and the 3D view is drawing
    expect(page.locator(f"#holes tr[data-hole='{first}'] td").nth(4)).to_have_text(
        "drilled", timeout=120_000
    )
    expect(page.locator(f"#face g[data-hole='{first}'] circle")).to_have_attribute(
        "fill", "#1a7f37"
    )
    # within its tolerance by the rig's own e, its drilled collar drawn, the source named
    expect(page.locator(f"#face g[data-hole='{first}']")).to_have_attribute("data-fill", "within")
    expect(page.locator(f"#face g[data-hole='{first}'] path.drilled")).to_have_count(1)
    expect(page.locator(f"#holes tr[data-hole='{first}'] td").nth(6)).to_have_text("rig-measured")
    expect(page.frame_locator("#viewer3d").locator("canvas").first).to_be_visible(timeout=30_000)
    shot(page, "4-first-hole")
    # the scanner's as-drilled file chosen now, while the round goes on (attached at the end)
    page.set_input_files("#as-drilled-file", str(ROOT / "plans" / "traelen-as-drilled.json"))

    # e-stop with one click; resume waits for a confirmed reset, which moves nothing
    page.click("#estop")
    expect(page.locator("#round-status")).to_have_text("estop")
    expect(page.locator("#progress-text")).to_contain_text("phase ESTOP", timeout=10_000)
    expect(page.locator("#btn-resume")).to_be_disabled()
    expect(page.locator("#btn-pause")).to_be_disabled()  # a pause lifts no stop: none offered
    # the time left stands while the rig is stopped (it counted down on the rig's clock)
    left = page.locator("#time-left")
    expect(left).to_contain_text("held while the rig is stopped")
    said = left.inner_text().split(" · finish")[0]
    page.wait_for_timeout(2_500)
    assert left.inner_text().split(" · finish")[0] == said
    shot(page, "5-estop")
    page.once("dialog", lambda d: d.accept())
    page.click("#btn-reset")
    expect(page.locator("#round-status")).to_have_text("paused", timeout=10_000)
    page.click("#btn-resume")  # the confirmation dismissed: nothing is sent, nothing moves
    page.wait_for_timeout(1_500)
    expect(page.locator("#round-status")).to_have_text("paused")
    page.once("dialog", lambda d: d.accept())
    page.click("#btn-resume")
    expect(page.locator("#round-status")).to_have_text("running")

    # the end, and the report
    expect(page.locator("#round-status")).to_have_text("finished", timeout=240_000)
    for hole in ("1", "2"):
        expect(page.locator(f"#holes tr[data-hole='{hole}'] td").nth(4)).to_have_text("drilled")
    expect(page.locator("#report")).to_contain_text("mean e")
    # the simulated scanner's survey came with the end: from now on the e is the scanner's
    expect(page.locator("#holes tr[data-hole='1'] td").nth(6)).to_have_text("surveyed")
    expect(page.locator("#report")).to_contain_text("e here, and in the holes table")
    shot(page, "6-finished")
    # the file chosen during the round is still chosen after every redraw since (a hole drilled,
    # the e-stop, the end, the simulated survey), and it attaches
    chosen = "e => e.files.length ? e.files[0].name : ''"
    assert page.eval_on_selector("#as-drilled-file", chosen) == "traelen-as-drilled.json"
    page.click("#report button[type=submit]")
    expect(page.locator("#report")).to_contain_text("survey upload traelen-as-drilled.json")
    with page.expect_download() as dl:
        page.click("#report-csv")
    csv = Path(dl.value.path()).read_text()
    rows = [r for r in csv.splitlines() if re.match(r"^[12],", r)]
    assert len(rows) == 2, csv
    with page.context.expect_page() as new:
        page.click("#report-html")
    report = new.value
    expect(report.locator("svg").first).to_be_visible()
    shot(report, "7-report")


@REALTIME
def test_the_alarm_banner_on_every_page_and_when_the_server_is_lost(
    up: tuple[str, str, subprocess.Popen[str]],
) -> None:
    """State at a glance: the header's e-stop latches the rig, and a full-width banner says so
    on every page until the confirmed reset; the connection to the server lost shows in the
    banner (measured: printed), and the console comes back by itself when it returns."""
    from playwright.sync_api import expect, sync_playwright

    url, one_time, _ = up
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_FLAGS)
        page = browser.new_page(viewport={"width": 1280, "height": 900})
        page.set_default_timeout(30_000)
        expect.set_options(timeout=30_000)
        errors: list[str] = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        try:
            _login(page, url, one_time, expect)
            banner = page.locator("#alarm")
            expect(banner).to_be_hidden()  # the simulated rig ready and idle: nothing to say
            expect(page.locator("#rigs .rig.on")).to_have_attribute("data-phase", "IDLE")
            page.keyboard.press("Escape")  # the e-stop's shortcut
            expect(banner).to_contain_text("rig r1 E-STOP")
            expect(banner).to_have_class("bad")
            expect(page.locator("#rigs .phase-ESTOP")).to_have_attribute("data-phase", "ESTOP")
            for nav, title in (("Plans", "Plans"), ("Surveys", "Surveys"), ("Rounds", "Rounds")):
                page.click(f"nav >> text={nav}")
                expect(page.locator("h1")).to_contain_text(title)
                expect(banner).to_contain_text("rig r1 E-STOP")
            shot(page, "banner-estop")
            page.once("dialog", lambda d: d.accept())
            page.click("#reset-all")
            expect(banner).to_be_hidden()

            t0 = time.monotonic()
            page.context.set_offline(True)
            expect(banner).to_contain_text("connection to the server LOST")
            expect(page.locator("#rigs")).to_contain_text("rig r1 unknown (last: IDLE)")
            print(f"connection loss shown {time.monotonic() - t0:.2f} s after it (target 2 s)")
            shot(page, "banner-offline")
            page.context.set_offline(False)
            expect(banner).to_be_hidden()
            expect(page.locator("h1")).to_have_text("Rounds")  # the page drawn again, live

            # a server that answers, but in 1.5 s (a slow link, a loaded machine): lost at
            # first, then back and said to be slow, and it stays back (waiting 1 s each time,
            # the console stayed lost for ever)
            def slow(route) -> None:  # type: ignore[no-untyped-def]
                time.sleep(1.5)
                route.continue_()

            page.route("**/api/rigs", slow)
            expect(banner).to_contain_text("connection to the server LOST")
            expect(banner).to_contain_text("the server is slow to answer", timeout=20_000)
            for _ in range(6):  # about 6 s: polls waiting twice the last answer stay answered
                page.wait_for_timeout(1_000)
                expect(banner).not_to_contain_text("LOST", timeout=1)
            expect(banner).to_have_class("warn")
            shot(page, "banner-slow")
            page.unroute("**/api/rigs")
            expect(banner).to_be_hidden()

            # a rig whose controller runs a calibration (``jumbo calibrate --processes``; not
            # under ``jumbo up``: the server's answer, its state's phase as such a rig's): the
            # boom moves with no round open, and the banner says so
            def calibrating(route) -> None:  # type: ignore[no-untyped-def]
                answer = route.fetch()
                rigs = answer.json()
                for rig in rigs:
                    rig["state"]["phase"] = "CALIBRATING"
                route.fulfill(response=answer, json=rigs)

            page.route("**/api/rigs", calibrating)
            expect(banner).to_contain_text("rig r1 CALIBRATING: the boom moves")
            expect(banner).to_have_class("warn")
            expect(page.locator("#rigs .rig.on")).to_have_attribute("data-phase", "CALIBRATING")
            page.unroute("**/api/rigs")
            expect(banner).to_be_hidden()
        except BaseException:
            shot(page, "failure-banner")
            raise
        finally:
            browser.close()
    assert errors == [], errors


@REALTIME
def test_viewer_and_live_need_the_login(up: tuple[str, str, subprocess.Popen[str]]) -> None:
    """The 3D view's proxy and the live WebSocket refuse a browser without a session; nothing
    listens beyond loopback."""
    import asyncio

    import httpx
    import websockets

    url, _, _ = up
    r = httpx.get(url + "viewer/r1/", timeout=10)
    assert r.status_code == 401

    async def ws(path: str) -> int | None:
        try:
            async with websockets.connect(url.replace("http", "ws") + path) as c:
                await c.recv()
        except websockets.ConnectionClosed as exc:
            return exc.rcvd.code if exc.rcvd else None
        except websockets.InvalidStatus as exc:
            return exc.response.status_code
        return None

    async def ws_status(full_url: str) -> int | None:
        try:
            async with websockets.connect(full_url, subprotocols=["viser-v1"]) as c:  # type: ignore[list-item]
                await c.recv()
        except websockets.InvalidStatus as exc:
            return exc.response.status_code
        return None

    assert asyncio.run(ws("viewer/r1")) in (4401, 403)
    assert asyncio.run(ws("api/rounds/1/live")) in (4401, 403)

    # every listener of `jumbo up` is on loopback: server, viser, the controller's Zenoh, the
    # CAN hub; the server's own Zenoh session listens nowhere (Zenoh's default: every interface)
    proc = up[2]
    end = time.monotonic() + 30
    while len(found := listeners_of(proc.pid)) < 4:  # server, viser, Zenoh, CAN hub
        assert time.monotonic() < end, found
        time.sleep(0.5)
    assert all(a.startswith("127.0.0.1:") for a in found), found

    # viser's own port (the server process's other listener) answers nobody but the proxy: not
    # a local process, not a page whose DNS name was rebound to 127.0.0.1
    console_port = int(url.rstrip("/").rsplit(":", 1)[1])
    [viser] = [
        a for a in listeners_of(proc.pid, descendants=False) if not a.endswith(f":{console_port}")
    ]
    for headers in ({}, {"Host": "attacker.example"}, {"Origin": "http://attacker.example"}):
        r = httpx.get(f"http://{viser}/", headers=headers, timeout=10)
        assert r.status_code == 403 and "<html" not in r.text.lower(), (headers, r.text[:200])
    assert asyncio.run(ws_status(f"ws://{viser}")) == 403


@REALTIME
def test_jumbo_up_without_the_simulator_waits_for_a_machine(tmp_path: Path) -> None:
    """``--no-sim``: only the controller, on the CAN interface given (here an empty virtual bus):
    the rig is online, its machine is not ready, and the console says so."""
    import httpx

    banner: list[str] = []
    proc, url, password = start_jumbo_up(
        tmp_path / "d",
        *["--no-sim", "--can-interface", "virtual", "--can-channel", "nothing-here"],
        "--no-viewer",
        banner=banner,
    )
    try:
        assert "virtual/nothing-here" in banner[1], banner
        with httpx.Client(base_url=url, timeout=10) as c:
            csrf = c.post("/api/auth/login", json={"username": "admin", "password": password})
            h = {"X-CSRF-Token": csrf.json()["csrf_token"]}
            c.post(
                "/api/auth/password",
                json={"old_password": password, "new_password": NEW_PASSWORD},
                headers=h,
            )
            end = time.monotonic() + 30
            while not (rigs := c.get("/api/rigs").json())[0]["online"] or not rigs[0]["state"]:
                assert time.monotonic() < end, rigs
                time.sleep(0.3)
            assert rigs[0]["state"]["machine_ok"] is False
        ps = subprocess.run(
            ["ps", "-eww", "-o", "ppid=,args="], capture_output=True, text=True
        ).stdout
        kids = [ln for ln in ps.splitlines() if ln.split()[0] == str(proc.pid)]
        # the rig's controller, and the server's heartbeat (server/heartbeat.py): nothing else
        assert sorted(k.split(" -m ")[1].split()[0] for k in kids) == [
            "controller",
            "server.heartbeat",
        ]
        kids = [k for k in kids if "-m controller controller" in k]
        log = (tmp_path / "d" / "rigs" / "r1" / "controller.log").read_text()
        assert "CAN feedback timeout 100 ms" in log  # a real bus: the rig file's, not the hub's
        assert "--feedback-timeout" not in kids[0]
    finally:
        proc.send_signal(signal.SIGINT)
        assert proc.wait(30) == 0


def test_jumbo_user_add(tmp_path: Path) -> None:
    r = subprocess.run(
        [sys.executable, "-m", "jumbo", "user", "add", "olga", "--role", "operator"]
        + ["--data", str(tmp_path)],
        cwd=ROOT,
        input="a long password\n",
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    assert (
        f"user olga added (operator) to sqlite:///{(tmp_path / 'jumbo.db').resolve()}" in r.stdout
    )
    again = subprocess.run(
        [sys.executable, "-m", "jumbo", "user", "add", "olga", "--role", "viewer"]
        + ["--data", str(tmp_path)],
        cwd=ROOT,
        input="a long password\n",
        capture_output=True,
        text=True,
    )
    assert again.returncode == 2 and "user olga: user 'olga' exists" in again.stderr
    short = subprocess.run(
        [sys.executable, "-m", "jumbo", "user", "add", "nina", "--role", "viewer"]
        + ["--data", str(tmp_path)],
        cwd=ROOT,
        input="short\n",
        capture_output=True,
        text=True,
    )
    assert short.returncode == 2 and "at least 10 characters" in short.stderr
