"""The console's pages in real Chromium against `jumbo up`: the admin's users page, what a
viewer sees (only what they can use), the face view of a full face (outline, types by symbol,
labels that never collide), quick navigation without races, the favicon, and the 3D view's
frame rate (measured and printed: a timing never fails a test). Screenshots go to
``var/test-artifacts/``; the README's (``web/screenshots/``) were cut from them."""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from tests.server_fixtures import CHROMIUM, CHROMIUM_FLAGS
from tests.system.console import ROOT, console_up, log_in, shot

REALTIME = pytest.mark.realtime
ADMIN_PASSWORD = "tunnel face 2026"
FACE = ROOT / "plans" / "face-demo.json"

# every label's box, and whether any two overlap or one leaves the drawing
LABEL_BOXES = """(svg) => {
  const vb = svg.viewBox.baseVal, out = [];
  for (const t of svg.querySelectorAll("text.label")) {
    const b = t.getBBox();
    out.push({ id: t.parentNode.dataset.hole, x0: b.x, y0: b.y, x1: b.x + b.width, y1: b.y + b.height });
  }
  const clash = [];
  for (let i = 0; i < out.length; i++) for (let j = i + 1; j < out.length; j++) {
    const a = out[i], b = out[j];
    if (a.x0 < b.x1 && b.x0 < a.x1 && a.y0 < b.y1 && b.y0 < a.y1) clash.push([a.id, b.id]);
  }
  const outside = out.filter((b) => b.x0 < 0 || b.y0 < 0 || b.x1 > vb.width || b.y1 > vb.height).map((b) => b.id);
  return { n: out.length, clash, outside, holes: svg.querySelectorAll("g.hole").length };
}"""

FRAME_RATE = """() => new Promise((done) => {
  let n = 0; const t0 = performance.now();
  const tick = () => { n++; if (performance.now() - t0 < 3000) requestAnimationFrame(tick); else done(n / ((performance.now() - t0) / 1000)); };
  requestAnimationFrame(tick);
})"""

# the computed look of a primary button enabled and disabled, and of a rig's dot running and paused
STATE_LOOKS = """() => {
  const made = [];
  const make = (html) => {
    const box = document.createElement("div"); box.innerHTML = html; document.body.append(box);
    made.push(box); return box.firstElementChild;
  };
  const on = make('<button class="primary">Start</button>');
  const off = make('<button class="primary" disabled>Start</button>');
  const running = make('<span class="rig on phase-RUNNING" data-phase="RUNNING">rig r1</span>');
  const paused = make('<span class="rig on phase-PAUSED" data-phase="PAUSED">rig r1</span>');
  const out = {
    start_enabled: getComputedStyle(on).backgroundColor,
    start_disabled: getComputedStyle(off).backgroundColor,
    start_disabled_opacity: getComputedStyle(off).opacity,
    running_dot: getComputedStyle(running, "::before").color,
    paused_dot: getComputedStyle(paused, "::before").color,
  };
  made.forEach((b) => b.remove());
  return out;
}"""


@pytest.fixture
def up(tmp_path: Path) -> Iterator[tuple[str, str]]:
    with console_up(tmp_path / "data") as (url, password, _):
        yield url, password


@REALTIME
def test_users_the_viewers_console_the_face_view_navigation_and_the_3d_view(
    up: tuple[str, str],
) -> None:
    from playwright.sync_api import expect, sync_playwright

    url, one_time = up
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_FLAGS)
        admin = browser.new_page(viewport={"width": 1280, "height": 900})
        admin.set_default_timeout(30_000)
        expect.set_options(timeout=30_000)
        errors: list[str] = []
        admin.on("pageerror", lambda e: errors.append(str(e)))
        pages = [admin]
        try:
            log_in(admin, url, "admin", one_time, ADMIN_PASSWORD, expect)
            # the favicon, from the page and where a browser asks without it
            icon = admin.locator("link[rel=icon]").get_attribute("href")
            for path in (icon, "/favicon.ico"):
                r = admin.request.get(url.rstrip("/") + path)
                assert r.status == 200 and r.headers["content-type"].startswith("image/svg"), path

            # what the stylesheet says of a state: a disabled primary button (a Start not yet
            # allowed) is no blue invitation, and a paused rig's dot is not the green of all well
            looks = admin.evaluate(STATE_LOOKS)
            assert looks["start_disabled"] != looks["start_enabled"], looks
            assert looks["start_disabled_opacity"] == "1", looks  # readable, its text muted
            assert looks["paused_dot"] != looks["running_dot"], looks

            # ---- the users page: add, role, disable, reset -----------------------------
            admin.click("#nav-users")
            expect(admin.locator("h1")).to_have_text("Users")
            expect(admin.locator("#users tr[data-user=admin]")).to_contain_text("(you)")
            ones: dict[str, str] = {}
            for name, role in (("vera", "viewer"), ("olga", "operator")):
                admin.fill("input[name=new-username]", name)
                admin.select_option("select[name=new-role]", role)
                admin.click("#add-user button[type=submit]")
                expect(admin.locator("#one-time-password")).to_be_visible()
                expect(admin.locator("#one-time")).to_contain_text(f"for {name}")
                ones[name] = admin.locator("#one-time-password").inner_text()
                expect(admin.locator(f"#users tr[data-user={name}] select")).to_have_value(role)
            olga = admin.locator("#users tr[data-user=olga]")
            olga.locator("select").select_option("viewer")
            expect(admin.locator("#flash")).to_contain_text("olga: role viewer")
            expect(olga.locator("select")).to_have_value("viewer")
            admin.once("dialog", lambda d: d.accept())
            olga.locator("button.toggle").click()
            expect(olga.locator("td").nth(2)).to_have_text("disabled")
            expect(olga.locator("button.toggle")).to_have_text("Enable")
            admin.once("dialog", lambda d: d.accept())
            admin.locator("#users tr[data-user=vera] button.reset-password").click()
            expect(admin.locator("#one-time")).to_contain_text("for vera")
            reset = admin.locator("#one-time-password").inner_text()
            assert reset != ones["vera"]
            expect(admin.locator("#users tr[data-user=vera] td").nth(3)).to_have_text(
                "at next login"
            )
            shot(admin, "users")

            # the disabled user cannot log in; the old one-time password of vera is gone
            other = browser.new_page()
            pages.append(other)
            for user, password in (("olga", ones["olga"]), ("vera", ones["vera"])):
                other.goto(url)
                other.fill("input[name=username]", user)
                other.fill("input[name=password]", password)
                other.click("button[type=submit]")
                expect(other.locator("#main")).to_contain_text("wrong user name or password")

            # ---- a full face, uploaded by the admin ------------------------------------
            admin.click("nav >> text=Plans")
            admin.set_input_files("input[type=file]", str(FACE))
            admin.click("button[type=submit]")
            expect(admin.locator("h1")).to_contain_text("Plan 1")
            svg = admin.locator("#main .face svg.face-view")
            expect(svg.locator("polygon.outline")).to_have_count(1)
            types = [h.get("type") for h in json.loads(FACE.read_text())["holes"]]
            for kind, shape in (
                ("contour", "rect"),
                ("lifter", "polygon"),
                ("cut", "polygon"),
                ("stoping", "circle"),
            ):
                n = types.count(kind)
                assert n, kind
                expect(svg.locator(f"g[data-type={kind}] {shape}.symbol")).to_have_count(n)
            labels = svg.evaluate(LABEL_BOXES)
            print(
                f"face view: {labels['n']} of {labels['holes']} holes labelled, no label collides"
            )
            assert labels["holes"] == len(types)
            assert labels["clash"] == [] and labels["outside"] == [], labels
            assert labels["n"] >= 0.8 * len(types), labels  # the rest: hover and the table
            shot(admin, "face-plan")

            # a round of it: the face view by state, the hole table's one e named by source
            admin.click("nav >> text=Surveys")
            admin.fill(
                "textarea[name=survey]", (ROOT / "plans" / "face-demo-survey.json").read_text()
            )
            admin.click("button[type=submit]")
            expect(admin.locator("#flash")).to_contain_text("registered")
            admin.click("nav >> text=Rounds")
            admin.click("button[type=submit]")  # the plan, its survey (the newest), rig r1
            expect(admin.locator("#round-status")).to_have_text("created")
            round_url = admin.url
            # the holes its registration cannot hold: named, approved only if accepted
            unheld = admin.locator("#checklist li[data-key=holdable]")
            expect(unheld).to_contain_text("21 hole(s) the registration cannot hold")
            expect(unheld).to_have_class("bad")
            expect(admin.locator("#accept-unheld")).not_to_be_checked()
            expect(admin.locator("#btn-approve")).to_be_disabled()
            face = admin.locator("#face svg.face-view")
            expect(face.locator("g.hole")).to_have_count(len(types))
            expect(face.locator("g.hole[data-fill=planned]")).to_have_count(len(types))
            expect(admin.locator("#holes thead")).to_contain_text("e from")
            expect(admin.locator("#holes thead")).to_contain_text("slid")  # none yet: empty
            expect(admin.locator("#holes td[data-slides='0']")).to_have_count(len(types))
            # approved accepting those holes: the box ticked enables Approve at once (it
            # stayed disabled until something else redrew the box)
            rid = round_url.split("#/rounds/")[1]
            hdr = {"X-CSRF-Token": admin.request.get(url + "api/auth/me").json()["csrf_token"]}
            r = admin.request.post(f"{url}api/rounds/{rid}/check", headers=hdr)
            assert r.ok, r.text()
            out = [x["id"] for x in r.json()["holes"] if not x["reachable"]]  # this rock's
            admin.reload()  # the check's answer on the page: one click leaves them all out
            leave = admin.locator("#exclude-unreachable")
            expect(leave).to_have_text(f"Leave out the {len(out)} unreachable")
            leave.click()
            expect(leave).to_have_count(0)
            expect(admin.locator("#holes input[type=checkbox]:checked")).to_have_count(len(out))
            for _ in range(100):  # the server has them (the PUT went out in the background)
                got = admin.request.get(f"{url}api/rounds/{rid}").json()["excluded"]
                if sorted(got) == sorted(out):
                    break
                admin.wait_for_timeout(100)
            assert sorted(got) == sorted(out), got
            admin.reload()
            expect(admin.locator("#checklist li[data-key=holdable]")).to_have_class("bad")
            # this rock leaves holes of the cut out of reach: named, and accepted by a box of
            # its own (each box alone leaves Approve disabled)
            cut_out = [
                x["id"]
                for x in r.json()["holes"]
                if not x["reachable"] and x["type"] in ("cut", "relief")
            ]
            assert cut_out, "the face demo's rock leaves no hole of its cut out of reach"
            cut = admin.locator("#checklist li[data-key=cut]")
            expect(cut).to_contain_text(f"{len(cut_out)} hole(s) of the cut left out")
            expect(cut).to_have_class("bad")
            expect(admin.locator("#checklist li.bad")).to_have_count(2)  # those items alone
            expect(admin.locator("#btn-approve")).to_be_disabled()
            admin.check("#accept-unheld")
            expect(admin.locator("#btn-approve")).to_be_disabled()
            admin.check("#accept-cut")
            expect(admin.locator("#btn-approve")).to_be_enabled()
            # one more hole of the cut left out after the tick: the item names it, the box is
            # clear again and Approve disabled until it is ticked for what it now says
            more = next(
                h["id"]
                for h in json.loads(FACE.read_text())["holes"]
                if h.get("type") == "cut" and h["id"] not in out
            )
            admin.locator(f"#holes tr[data-hole='{more}'] input[type=checkbox]").check()
            expect(cut).to_contain_text(f"{len(cut_out) + 1} hole(s) of the cut left out")
            expect(admin.locator("#accept-cut")).not_to_be_checked()
            expect(admin.locator("#btn-approve")).to_be_disabled()
            admin.check("#accept-cut")
            expect(admin.locator("#btn-approve")).to_be_enabled()
            admin.click("#btn-approve")
            expect(admin.locator("#round-status")).to_have_text("approved")
            expect(admin.locator("#checklist li[data-key=holdable]")).to_have_class("ok")
            expect(cut).to_have_class("ok")
            expect(admin.locator("#viewer-round")).to_be_hidden()  # the rig's newest: this one
            # a newer round of the same rig: this page's 3D view now has that one's holes (the
            # rig is on no round), and says so
            me = admin.request.get(f"{url}api/rounds/{rid}").json()
            r = admin.request.post(
                f"{url}api/rounds",
                data=json.dumps({"plan_id": me["plan_id"], "survey_id": me["survey_id"]}),
                headers=hdr | {"content-type": "application/json"},
            )
            assert r.ok, r.text()
            # no reload: the console's poll of the rigs names the round the 3D view shows
            expect(admin.locator("#viewer-round")).to_have_text(
                f"The 3D view is of rig r1 as it is now, with the holes of round {r.json()['id']}; "
                "this round's are in the face view."
            )

            # ---- quick navigation: the last page wins, no live socket is left open ------
            sockets: list = []  # type: ignore[type-arg]
            admin.on("websocket", lambda ws: sockets.append(ws) if "/live" in ws.url else None)
            admin.evaluate(
                """(round) => new Promise((done) => {
                  const hashes = ["#/plans", round, "#/surveys", round, "#/plans/1", round, "#/rounds"];
                  const next = () => { location.hash = hashes.shift(); if (hashes.length) setTimeout(next, 25); else done(); };
                  next();  // 25 ms apart: each page still loading when the next is asked for
                })""",
                "#" + round_url.split("#", 1)[1],
            )
            expect(admin.locator("h1")).to_have_text("Rounds")
            admin.wait_for_timeout(2_000)  # whatever the overtaken pages opened has closed
            expect(admin.locator("h1")).to_have_text("Rounds")
            assert sockets and all(ws.is_closed() for ws in sockets), [ws.url for ws in sockets]
            print(f"quick navigation: {len(sockets)} live sockets of overtaken pages, all closed")
            admin.goto(round_url)  # and the page shown keeps its own open
            expect(admin.locator("#round-status")).to_have_text("approved")
            admin.wait_for_timeout(1_000)
            assert (
                not sockets[-1].is_closed() and round_url.split("#/rounds/")[1] in sockets[-1].url
            )

            # ---- the viewer: only what they can use --------------------------------------
            vera = browser.new_page(viewport={"width": 1280, "height": 900})
            pages.append(vera)
            vera.on("pageerror", lambda e: errors.append(str(e)))
            log_in(vera, url, "vera", reset, "vera's own words", expect)
            expect(vera.locator("#estop-all")).to_be_hidden()
            expect(vera.locator("#nav-users")).to_be_hidden()
            expect(vera.locator("#main form")).to_have_count(0)  # no new round
            for nav, title in (("Plans", "Plans"), ("Surveys", "Surveys")):
                vera.click(f"nav >> text={nav}")
                expect(vera.locator("h1")).to_contain_text(title)
                expect(vera.locator("#main form")).to_have_count(0)
                expect(vera.locator("#main input[type=file]")).to_have_count(0)
            vera.goto(round_url)
            expect(vera.locator("#round-status")).to_have_text("approved")
            expect(vera.locator("#main button")).to_have_count(0)
            expect(vera.locator("#holes input[type=checkbox]:enabled")).to_have_count(0)
            r = vera.request.get(url + "api/auth/users")
            assert r.status == 403
            shot(vera, "viewer-round")

            # ---- the 3D view: framed, the panel minimised, its frame rate measured ------
            admin.goto(round_url)
            viewer = admin.frame_locator("#viewer3d")
            expect(viewer.locator("canvas").first).to_be_visible(timeout=45_000)
            admin.locator(
                "#viewer3d"
            ).scroll_into_view_if_needed()  # offscreen frames are throttled
            admin.wait_for_timeout(4_000)  # its scene loaded (the first seconds build it)
            frame = next(f for f in admin.frames if "/viewer/" in f.url)
            fps = frame.evaluate(FRAME_RATE)
            print(f"3D view: {fps:.1f} frames/s in headless Chromium (software WebGL)")
            assert fps > 0
            shot(admin, "round-created")

            # ---- the server lost for seconds: the round fetched again, the 3D view kept ----
            # (CI, under load: polls slower than 1 s for 3 s redrew the whole page and reloaded
            # the 3D view in the middle of this test's frame-rate measurement)
            admin.evaluate("() => { window.viewerBefore = document.getElementById('viewer3d'); }")
            rid = round_url.split("#/rounds/")[1]
            fetched: list[str] = []
            admin.on("requestfinished", lambda r: fetched.append(r.url))
            admin.context.set_offline(True)
            expect(admin.locator("#alarm")).to_contain_text("connection to the server LOST")
            admin.wait_for_timeout(4_000)  # past the 3 s after which the console redraws
            before, n_sockets = len(fetched), len(sockets)
            admin.context.set_offline(False)
            expect(admin.locator("#alarm")).not_to_contain_text("LOST", timeout=20_000)
            deadline = time.monotonic() + 10
            while not any(u.endswith(f"/api/rounds/{rid}") for u in fetched[before:]):
                assert time.monotonic() < deadline, fetched[before:]
                admin.wait_for_timeout(200)
            expect(admin.locator("#round-status")).to_have_text("approved")
            admin.wait_for_timeout(1_000)  # the live socket opened anew, and open
            assert len(sockets) > n_sockets and not sockets[-1].is_closed(), sockets[n_sockets:]
            assert admin.evaluate(
                "() => window.viewerBefore.isConnected"
                " && window.viewerBefore === document.getElementById('viewer3d')"
            )
        except BaseException:
            for i, p in enumerate(pages):
                shot(p, f"failure-pages-{i}")
            raise
        finally:
            browser.close()
    assert errors == [], errors


def _logged_in(page: Any, url: str, user: str, password: str) -> None:
    """``page`` logged in as ``user`` (whose password is set), on the Rounds page."""
    from playwright.sync_api import expect

    page.goto(url)
    page.fill("input[name=username]", user)
    page.fill("input[name=password]", password)
    page.click("button[type=submit]")
    expect(page.locator("h1")).to_have_text("Rounds")


def _approve_and_start(c: Any, h: dict[str, str], rid: int) -> None:
    """The checked round approved and started, each asked again until the machine is ready
    (the checklist follows it)."""
    for verb, wait_s in (("approve", 30), ("start", 10)):
        deadline = time.monotonic() + wait_s
        while (r := c.post(f"/api/rounds/{rid}/{verb}", headers=h)).status_code != 200:
            assert time.monotonic() < deadline, r.text
            time.sleep(0.5)


@REALTIME
def test_the_hole_table_shows_each_holes_slides_as_the_rig_reported_them(tmp_path: Path) -> None:
    """The "slid" column in Chromium, on a round drilled by the real controller and simulated
    rig: a rig file on which nearly every touch slides (``touchy_rig_file``), so the column has
    slides to show. The column shows per hole what the server has from the rig's
    ``hole_slid`` events, touches and collarings again, none where there were none."""
    from playwright.sync_api import expect, sync_playwright

    from controller.plans import load_plan
    from tests.conftest import shortened, touchy_rig_file
    from tests.server_fixtures import PASSWORD, api_session

    touchy = touchy_rig_file(tmp_path / "touchy.toml")
    with console_up(tmp_path / "data", "--rig", str(touchy)) as (url, one_time, _):
        c, h = api_session(url, one_time)
        # Trælen's first two holes, drilled 1 m deep (slides happen at the touch)
        plan = json.dumps(
            shortened(load_plan(ROOT / "plans" / "traelen.json"), 1.0).model_dump(mode="json")
        )
        r = c.post("/api/plans", files={"file": ("traelen.json", plan)}, headers=h)
        assert r.status_code == 201, r.text
        rid = c.post("/api/rounds", json={"plan_id": r.json()["id"]}, headers=h).json()["id"]
        r = c.put(
            f"/api/rounds/{rid}/excluded", json={"holes": ["3", "4", "5", "6", "7"]}, headers=h
        )
        assert r.status_code == 200, r.text
        r = c.post(f"/api/rounds/{rid}/check", headers=h)
        assert r.status_code == 200, r.text
        _approve_and_start(c, h, rid)
        deadline = time.monotonic() + 240
        while (d := c.get(f"/api/rounds/{rid}").json())["status"] != "finished":
            assert d["status"] == "running" and time.monotonic() < deadline, d["status"]
            time.sleep(1.0)
        slid = {x["id"]: (x["slides"], x["recollars"]) for x in d["holes"]}
        assert any(slid[i][0] >= 1 for i in ("1", "2")), slid  # nearly every touch counts
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_FLAGS)
            page = browser.new_page(viewport={"width": 1280, "height": 900})
            page.set_default_timeout(30_000)
            expect.set_options(timeout=30_000)
            try:
                _logged_in(page, url, "admin", PASSWORD)
                page.goto(f"{url}#/rounds/{rid}")
                expect(page.locator("#round-status")).to_have_text("finished")
                for hole, (n, again) in slid.items():
                    cell = page.locator(f"#holes tr[data-hole='{hole}'] td[data-slides]")
                    expect(cell).to_have_attribute("data-slides", str(n))
                    text = (f"{n}×" + (f", collared again {again}×" if again else "")) if n else ""
                    expect(cell).to_have_text(text)
                shot(page, "slides")
                # a viewer sees the report without the upload form, and nothing in its place
                # (the form's place was written "null")
                r = c.post(
                    "/api/auth/users",
                    json={"username": "vic", "password": "first words 123", "role": "viewer"},
                    headers=h,
                )
                assert r.status_code == 201, r.text
                api_session(url, "first words 123", username="vic")
                vic = browser.new_page(viewport={"width": 1280, "height": 900})
                _logged_in(vic, url, "vic", PASSWORD)
                vic.goto(f"{url}#/rounds/{rid}")
                expect(vic.locator("#report")).to_contain_text("mean e")
                expect(vic.locator("#report form")).to_have_count(0)
                said = vic.locator("#report").evaluate(
                    "(el) => [...el.childNodes].filter((n) => n.nodeType === 3).map((n) => n.textContent)"
                )
                assert said == [], said
            finally:
                browser.close()


@REALTIME
def test_a_round_ended_without_its_whole_cut_is_warned_of_on_its_page_and_report(
    tmp_path: Path,
) -> None:
    """A round of two holes of a cut (Trælen's 1 cut, 2 relief; the rest left out), drilled by
    the real controller and simulated rig and aborted once its first hole is drilled: its page
    warns, in Chromium, that the cut is not whole, naming the hole not drilled, and so does the
    report. The same page showed no warning while the cut went as planned."""
    from playwright.sync_api import expect, sync_playwright

    from tests.server_fixtures import PASSWORD, api_session

    doc = json.loads((ROOT / "plans" / "traelen.json").read_text())
    for hole, kind in zip(doc["holes"], ["cut", "relief"] + ["stoping"] * 5, strict=True):
        hole["type"] = kind
    with console_up(tmp_path / "data") as (url, one_time, _):
        c, h = api_session(url, one_time)
        r = c.post("/api/plans", files={"file": ("cut.json", json.dumps(doc))}, headers=h)
        assert r.status_code == 201, r.text
        rid = c.post("/api/rounds", json={"plan_id": r.json()["id"]}, headers=h).json()["id"]
        r = c.put(
            f"/api/rounds/{rid}/excluded", json={"holes": ["3", "4", "5", "6", "7"]}, headers=h
        )
        assert r.status_code == 200, r.text
        assert c.post(f"/api/rounds/{rid}/check", headers=h).status_code == 200
        _approve_and_start(c, h, rid)
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_FLAGS)
            page = browser.new_page(viewport={"width": 1280, "height": 900})
            page.set_default_timeout(30_000)
            expect.set_options(timeout=30_000)
            try:
                _logged_in(page, url, "admin", PASSWORD)
                page.goto(f"{url}#/rounds/{rid}")
                expect(page.locator("#round-status")).to_have_text("running")
                deadline = time.monotonic() + 120
                while not (
                    done := [
                        x["id"]
                        for x in c.get(f"/api/rounds/{rid}").json()["holes"]
                        if x["status"] == "drilled"
                    ]
                ):
                    assert time.monotonic() < deadline, "no hole drilled"
                    time.sleep(0.2)
                expect(page.locator(f"#holes tr[data-hole='{done[0]}'] td").nth(4)).to_have_text(
                    "drilled"
                )
                expect(page.locator("#cut-warning")).to_have_count(0)  # the cut as planned
                d = c.post(f"/api/rounds/{rid}/abort", headers=h).json()
                (left,) = {"1", "2"} - set(done)
                assert d["status"] == "aborted" and d["cut_not_drilled"] == [left], d
                warning = page.locator("#cut-warning")
                expect(warning).to_contain_text(f"The cut is not whole: hole {left} not drilled.")
                expect(warning).to_contain_text("the round may not break out")
                expect(warning).to_have_class("bad")
                shot(page, "cut-not-whole")
                with page.context.expect_page() as new:
                    page.click("#report-html")
                report = new.value
                expect(report.locator("#cut-not-drilled")).to_contain_text(
                    f"1 hole(s) of the cut not drilled ({left})"
                )
            finally:
                browser.close()
