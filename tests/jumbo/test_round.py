"""Whole rounds: the paper's two plans drilled end to end through CAN, skips, determinism, the CLI."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from controller.plans import dump_plan, load_plan
from controller.plans.asdrilled import validate_as_drilled
from controller.plans.model import validate_plan_data
from controller.report import build_report
from controller.rig_model import load_rig
from controller.sequencer.types import Phase
from jumbo.localround import LocalRound
from tests.conftest import PLANS, ROOT, short_plan, shortened, soft_rock, touchy_rig_file

RIG = load_rig()


@pytest.mark.parametrize(
    "name, face, bound_m, live_bound_m",
    [("flekkefjord", "smooth", 0.08, 0.02), ("traelen", "rough", 0.12, 0.10)],
)
def test_paper_round_back_to_back(
    name: str, face: str, bound_m: float, live_bound_m: float
) -> None:
    """Every hole of the plan at its full depth, in a soft rock (:func:`soft_rock`: the drilling
    a fifth of the time, the rest as in the plan's rock)."""
    plan = load_plan(PLANS / f"{name}.json")
    rig, params = soft_rock(RIG)
    lr = LocalRound(rig, plan, face, 1, params)  # type: ignore[arg-type]
    try:
        res = lr.run()
    finally:
        lr.close()
    ids = [h.id for h in plan.holes]
    assert res.status == "done" and res.drilled == ids and res.skipped == []
    # simulated time: one 10 ms control cycle per 10 ms of rig time, whatever the wall clock did
    assert res.cycles == pytest.approx(res.sim_time_s * RIG.control.rate_hz, abs=2)
    survey = validate_as_drilled(res.as_drilled, "sim")
    assert [h.id for h in survey.holes] == ids and all(h.toe is not None for h in survey.holes)
    report = build_report(plan, survey)
    assert report.summary.drilled == len(ids)
    # the machine as built (uncalibrated: the rig file's drawing), droop and (rough) face errors
    assert 0.005 < report.summary.mean_e < bound_m
    for h in report.holes:
        assert h.depth_deviation_m == pytest.approx(0.0, abs=0.01)
    live = {e["hole"]: e["e_m"] for e in res.events if e["kind"] == "hole_collared"}
    assert set(live) == set(ids)
    # The rig's own FK sees tracking error and where the front met the rock (a rough face stands
    # off the design by centimetres), never the droop or the slide: on a smooth face, millimetres
    # (up to a centimetre: on the machine as built the true feed meets the rock a little off
    # where the drawing aims it, and the rig's FK, from the drawing, sees that along the axis).
    assert max(live.values()) < live_bound_m


def test_unreachable_hole_is_skipped_and_the_round_goes_on() -> None:
    base = short_plan(2)
    holes = [h.model_dump() for h in base.holes]
    # out of reach 8 m to the side, at the face's own depth: the simulator's face is built
    # through the plan's collars, and a collar 6 m deeper made it a cliff at hole 1
    x, y, z = holes[0]["collar"]
    holes.insert(1, {"id": "far", "collar": [x, y + 8.0, z], "toe": [x + 0.8, y + 8.0, z]})
    plan = validate_plan_data({"frame": "rig", "holes": holes}, "p")
    lr = LocalRound(RIG, plan, "smooth", 1)
    try:
        res = lr.run()
    finally:
        lr.close()
    assert res.status == "done" and res.drilled == ["1", "2"]
    assert len(res.skipped) == 1 and res.skipped[0]["id"] == "far"
    assert res.skipped[0]["reason"].startswith("not reachable: "), res.skipped


def test_no_contact_within_the_telescope_is_skipped() -> None:
    lr = LocalRound(RIG, short_plan(1), "smooth", 1)
    try:
        lr.sim.face.mesh.apply_translation(
            2.5 * lr.sim.face.normal
        )  # the rock is 2.5 m further away
        res = lr.run()
    finally:
        lr.close()
    assert res.status == "done" and res.drilled == []
    assert res.skipped == [
        {"id": "1", "reason": "no contact with the face within the feeder telescope's reach"}
    ]
    assert lr.sim.drilled == []


def test_same_seed_same_round_other_seed_other_face() -> None:
    def run(seed: int) -> list[list[float]]:
        lr = LocalRound(RIG, short_plan(2), "rough", seed)
        try:
            return [h["collar"] for h in lr.run().as_drilled["holes"]]
        finally:
            lr.close()

    a, b, c = run(4), run(4), run(5)
    assert a == b
    assert not np.allclose(a, c)


@pytest.mark.parametrize(
    "mode", ["--in-process", pytest.param("--processes", marks=pytest.mark.realtime)]
)
def test_jumbo_round_cli_json(tmp_path: Path, mode: str) -> None:
    """Both paths of ``jumbo round``: simulated time in one process (many times real time), and
    hub, simulator and controller as processes over real transports (real time)."""
    plan = tmp_path / "short.json"
    plan.write_text(dump_plan(short_plan(2, 0.5), "json"))
    report = tmp_path / "report.html"
    tmp = tmp_path / "tmp"  # the round's own temporary files, all gone after it
    tmp.mkdir()
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "jumbo",
            "round",
            str(plan),
            "--json",
            "--seed",
            "2",
            "--report",
            str(report),
            "--as-drilled",
            str(tmp_path / "ad.json"),
            "--face-scan",
            *([mode] if mode == "--in-process" else ["--workdir", str(tmp_path / "var")]),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
        env=os.environ | {"TMPDIR": str(tmp)},
    )
    assert r.returncode == 0, r.stderr + r.stdout[-3000:]
    doc = json.loads(r.stdout)
    assert doc["status"] == "done" and doc["skipped"] == []
    # drilled in the order the sequence chose (the least move time from the boom's home)
    assert doc["drilled"] == doc["sequence"]["order"] and sorted(doc["drilled"]) == ["1", "2"]
    assert doc["sequence"]["method"] == "held-karp"
    assert 0 < doc["sequence"]["move_s"] <= doc["sequence"]["plan_order_move_s"]
    # two 0.5 m holes: the time is nearly all moves, approach and the feed's way back, where
    # the controller's model of the machine is off by what the simulator's differs (0.3 %
    # measured in process: 3 % here, which a bit's way out of a short hole counted as if the
    # telescope were back at once, or the last hole's feed not counted, fails) and, over the
    # processes at real time, by the link's delays (10 %); Trælen's rounds are held to 5 %
    # (tests/jumbo/test_cycle_time.py)
    rel = 0.03 if mode == "--in-process" else 0.10
    assert doc["predicted_round_s"] == pytest.approx(doc["round_s"], rel=rel)
    assert set(doc["hole_s"]) == {"1", "2"} and doc["hole_s"]["1"]["DRILL"] > 0
    assert doc["paper_faithful"] is False
    assert 0 < doc["mean_e"] < 0.08  # the machine as built, the rig file's drawing: centimetres
    assert doc["sim_time_s"] > 0 and doc["wall_time_s"] > 0  # speed: bench/bench_round.py
    assert doc["non_drilling_s_per_hole"] > 0 and doc["phase_s"]["DRILL"] > 0
    assert doc["face_scan"] is True
    assert list(tmp.iterdir()) == []  # in process, the scan's folder was left behind
    if mode == "--processes":
        assert (tmp_path / "var" / "r1.journal").exists()
        assert (tmp_path / "var" / "face-scan.ply").stat().st_size > 0
        journal = (tmp_path / "var" / "r1.journal").read_text().splitlines()
        started = next(json.loads(x) for x in journal if '"round_started"' in x)
        # the scan's values reached the controller with the holes (signed, and taken)
        assert all(-0.3 <= h["rock_along_m"] <= 0.15 for h in started["holes"]), started
    assert report.read_text().startswith("<!DOCTYPE html>")
    assert json.loads((tmp_path / "ad.json").read_text())["kind"] == "as-drilled"


def test_jumbo_round_with_a_site_plan_and_survey_needs_the_survey() -> None:
    r = subprocess.run(
        [sys.executable, "-m", "jumbo", "round", str(PLANS / "face-demo.json")],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 2 and "give --survey SURVEY" in r.stderr


class _FeedWatch:
    """The feeder telescope's speed, the machine's truth, every cycle of a round: its fastest,
    and as it first comes within the slow zone of each hole's rock (the controller's estimate)
    running out (not while it still comes back from the hole before)."""

    def __init__(self) -> None:
        self.fastest_m_s = 0.0
        self.into_zone_m_s: dict[int, float] = {}

    def __call__(self, r: LocalRound) -> None:
        s, v = r.loop.seq, float(r.sim.v[6])
        self.fastest_m_s = max(self.fastest_m_s, v)
        near = s.phase in (Phase.MOVE, Phase.APPROACH) and s.index not in self.into_zone_m_s
        if near and v > 0 and s._contact_ext - r.sim.q[6] <= s._slow_zone_m:
            self.into_zone_m_s[s.index] = v


def test_with_the_face_scanned_the_feed_creeps_only_near_the_rock(tmp_path: Path) -> None:
    """The same machine, rock and holes, with and without the scan. With it each approach runs
    fast to 3 cm before the scanned rock instead of 15 cm before the planned collar, so it is
    shorter, and every hole is still drilled, touching the rock at the creep speed. Where the
    scan shows a facet steeper than the rig file's threshold (here: every one, threshold 0°)
    the front touches at the slower contact creep. With the scan the telescope runs out at the
    scan's speed (the machine's truth: faster than the approach's fast speed ever goes without
    it), and steps down before the slow zone, so that it touches no faster for it."""
    from controller.timing import round_time

    plan = short_plan(3, 0.3)
    rig = load_rig()

    def with_creep_from(slope_deg: float) -> Any:
        return rig.model_copy(
            update={
                "control": rig.control.model_copy(update={"contact_creep_slope_deg": slope_deg})
            }
        )

    runs = {
        "no scan": (rig, None),
        "scan": (with_creep_from(90.0), tmp_path / "a.ply"),
        "scan, every facet steep": (with_creep_from(0.0), tmp_path / "b.ply"),
    }
    approach, contact, fastest, into_zone = {}, {}, {}, {}
    for name, (model, scan) in runs.items():
        lr = LocalRound(model, plan, "rough", 3, scan_file=scan)
        watch = _FeedWatch()
        try:
            res = lr.run(progress=watch, progress_every_s=0)
        finally:
            lr.close()
        fastest[name], into_zone[name] = watch.fastest_m_s, watch.into_zone_m_s
        assert res.status == "done" and res.skipped == [], (name, res.skipped)
        approach[name] = round_time(res.events, len(res.drilled)).phase_s["APPROACH"]
        contact[name] = lr.sim.contact_speeds_m_s  # the machine's truth at each touch
        # a touch per hole, and one more for each slide the controller collared again after
        # (without the scan, hole 3 slides and is collared again since the boom stands the
        # feed reserve farther back: its front meets the rough rock a few mm elsewhere)
        again = [e for e in res.events if e["kind"] == "hole_slid" and e["action"] == "recollar"]
        assert len(contact[name]) == 3 + len(again), (name, contact[name], again)
    c = rig.control
    assert approach["scan"] < 0.7 * approach["no scan"], approach
    assert max(contact["no scan"] + contact["scan"]) <= 1.5 * c.approach_slow_m_s, contact
    assert max(contact["scan, every facet steep"]) <= 1.5 * c.contact_creep_m_s, contact
    # the machine's valves run 4 % fast (sim/params.toml): 10 % either way is the rig file's
    assert c.approach_scanned_m_s is not None
    assert fastest["no scan"] <= 1.1 * c.approach_fast_m_s, fastest
    assert 1.1 * c.approach_fast_m_s < fastest["scan"] <= 1.1 * c.approach_scanned_m_s, fastest
    # stepped down before the slow zone: into it no faster than from the fast speed
    for name in runs:
        assert len(into_zone[name]) == 3, (name, into_zone)
        assert max(into_zone[name].values()) <= 1.1 * c.approach_fast_m_s, (name, into_zone)


def test_a_scan_that_puts_the_rock_too_far_is_distrusted_after_its_first_touch() -> None:
    """A scan wrong by the most the controller takes (the rock 0.15 m farther than it is): the
    first hole meets the rock at the scan's speed at most, as it would any rock standing out
    that far unseen; from then on no hole of the round is approached by the scan, so the next
    one touches at the creep speed."""
    from controller.sequencer import HoleTarget

    plan = short_plan(2, 0.3)
    lr = LocalRound(load_rig(), plan, "smooth", 1)
    c = lr.rig.control
    holes = [HoleTarget(h.id, h.collar, h.toe, c.approach_slow_zone_m, 0.0) for h in plan.holes]
    try:
        res = lr.run(holes=holes)
    finally:
        lr.close()
    assert res.status == "done" and res.skipped == [], res.skipped
    first, second = lr.sim.contact_speeds_m_s
    assert first > 2 * c.approach_slow_m_s and second <= 1.5 * c.approach_slow_m_s, (first, second)
    assert c.approach_scanned_m_s is not None
    assert 1.1 * c.approach_fast_m_s < first <= 1.1 * c.approach_scanned_m_s, first
    assert lr.loop.seq._scan_trusted is False


def test_the_rig_judges_each_collar_against_its_tolerance_as_it_meets_the_rock() -> None:
    """Live tolerance: on the rough face of seed 1 the rock stands 6.1 cm beyond the plan's face
    where hole 1 is collared (collared again: the front slid 2.3 cm on its first touch) and
    0.5 cm off at hole 2 (the simulator's truth). At contact the controller reads
    where its front met the rock, within a centimetre of that truth along the axis (the droop it
    does not model tilts the feed a little), and calls hole 1 out of its 5 cm tolerance, naming
    the rock, and hole 2 within."""
    plan = short_plan(2)
    lr = LocalRound(RIG, plan, "rough", 1, true_rig_seed=None)
    try:
        res = lr.run()
    finally:
        lr.close()
    assert res.status == "done"
    truth = {h.id: h for h in build_report(plan, validate_as_drilled(res.as_drilled, "sim")).holes}
    live = {e["hole"]: e for e in res.events if e["kind"] == "hole_collared"}
    assert truth["1"].e_along == pytest.approx(-0.0605, abs=0.002)
    for hid, ev in live.items():
        assert ev["tolerance_m"] == 0.05  # an untyped hole's
        assert ev["e_along_m"] == pytest.approx(truth[hid].e_along, abs=0.01)
    assert live["1"]["verdict"] == "out" and "beyond the plan's face" in live["1"]["reason"]
    assert live["2"]["verdict"] == "within"


def _slid_round(rig: Any) -> tuple[Any, LocalRound]:
    """Trælen on the rough face of seed 1, no scan (the front touches at the approach's slow
    speed, and slides on its steep facets), the rig file's drawing on a machine as drawn; its
    holes drilled 1 m deep (a slide happens at the touch)."""
    plan = shortened(load_plan(PLANS / "traelen.json"), 1.0)
    lr = LocalRound(rig, plan, "rough", 1, true_rig_seed=None)
    try:
        return lr.run(), lr
    finally:
        lr.close()


def test_a_front_that_slides_on_its_touch_is_collared_again_slower_and_slides_less() -> None:
    res, lr = _slid_round(RIG)
    ids = [h.id for h in lr.plan.holes]
    assert res.status == "done" and res.drilled == ids and res.skipped == []
    slid = [e for e in res.events if e["kind"] == "hole_slid"]
    again = {e["hole"] for e in slid if e["action"] == "recollar"}
    assert again, "seed 1's rough face has facets the front slides on: none was caught"
    # the machine's truth, touch by touch, in drilling order: one touch a hole, one more for
    # every time it was collared again
    speeds, slides = list(lr.sim.contact_speeds_m_s), list(lr.sim.slides_m)
    assert len(speeds) == len(ids) + sum(e["action"] == "recollar" for e in slid)
    creep = RIG.control.contact_creep_m_s
    for hole in ids:
        n = 1 + sum(e["hole"] == hole and e["action"] == "recollar" for e in slid)
        hole_speeds, hole_slides = speeds[:n], slides[:n]
        del speeds[:n], slides[:n]
        if n == 1:
            continue
        assert hole_slides[0] > 0.01, f"hole {hole}: collared again for a slide of {hole_slides[0]}"
        assert hole_speeds[-1] <= 1.5 * creep, f"hole {hole}: touched again at {hole_speeds[-1]}"
        assert hole_slides[-1] < 0.5 * hole_slides[0], f"hole {hole}: {hole_slides}"
    assert len(lr.sim.drilled) == len(ids)  # no hole drilled twice, none begun and left
    # (how much the collars gain, on machines as built and calibrated, over five seeds: in
    # bench/bench_accuracy.py --slides; here the drawing's own aim is centimetres off)


def test_a_hole_that_slides_on_every_touch_is_skipped_with_the_reason(tmp_path: Path) -> None:
    """No second touch allowed, the face scanned, every contact at the approach's slow speed
    (none at the contact creep), and every hole's slope given as 5° (a = s tan α then makes every
    millimetre of travel beyond the give 11 mm sideways, and at least 6 mm): every hole whose
    front slid beyond its limit even at the least is skipped, named and explained, and the
    round goes on; nothing is drilled there. A slide that may be within is drilled from the
    last touch, and so is one of unknown size (the first test)."""
    from controller.facescan import load_scan, scan_fields
    from controller.sequencer import HoleTarget

    strict = RIG.model_copy(
        update={
            "control": RIG.control.model_copy(
                update={"recollar_tries": 0, "contact_creep_slope_deg": 90.0}
            )
        }
    )
    plan = shortened(load_plan(PLANS / "traelen.json"), 1.0)  # slides happen at the touch
    scan = tmp_path / "scan.ply"
    lr = LocalRound(strict, plan, "rough", 1, true_rig_seed=None, scan_file=scan)
    on = scan_fields(load_scan(scan), [(h.id, h.collar, h.toe) for h in plan.holes])
    holes = [
        HoleTarget(h.id, h.collar, h.toe, on[h.id]["rock_along_m"], 5.0, 0.05) for h in plan.holes
    ]
    try:
        res = lr.run(holes=holes)
    finally:
        lr.close()
    assert res.status == "done"
    skips = {s["id"]: s["reason"] for s in res.skipped}
    every = [e for e in res.events if e["kind"] == "hole_slid"]
    assert {e["hole"] for e in every if e["action"] == "kept"} <= set(res.drilled)
    slid = {e["hole"]: e for e in every if e["action"] == "skip"}
    assert skips and set(skips) == set(slid)
    for hole, why in skips.items():
        assert "slid on its touch of the rock" in why and "mm of telescope travel" in why, why
        assert "cm sideways, at least " in why and "cm; this hole allows 2.0 cm" in why, why
        assert slid[hole]["lateral_m"] > slid[hole]["limit_m"]
    ids = [h.id for h in plan.holes]
    assert res.drilled == [i for i in ids if i not in skips]
    assert len(lr.sim.drilled) == len(res.drilled)
    # a kept slide's collar: within only if the slide's whole size could not take it out
    kept = {e["hole"]: e for e in every if e["action"] == "kept"}
    assert kept, "no slide was kept: the verdict of one is not tried"
    collars = {e["hole"]: e for e in res.events if e["kind"] == "hole_collared"}
    for hole, ev in kept.items():
        c = collars[hole]
        fits = ev["lateral_m"] is not None and c["e_m"] + ev["lateral_m"] <= 0.05
        assert (c["verdict"] == "within") == fits, (hole, c, ev)
        if not fits and c["verdict"] == "at risk":
            assert "slid on its touch" in c["reason"], c


class _StalledAtTouch(LocalRound):
    """The controller's process held for ``stall_s`` when the feeder front touches the rock
    (the machine goes on; the controller then drains its frames of those cycles at once)."""

    stall_s = 0.25  # under the machine's 0.3 s watchdog on the controller's heartbeat

    def step(self) -> None:
        self.t_s += self.dt
        self.node.step(self.dt)
        self.supervisor_heartbeat_s = self.t_s
        if self.sim.contact and not getattr(self, "_was", False):
            self._held = round(self.stall_s / self.dt)
        self._was = self.sim.contact
        if getattr(self, "_held", 0) > 0:
            self._held -= 1
        else:
            self.loop.tick(self.t_s, 0.0)
        self.cycles += 1


def test_a_touch_the_controller_sees_late_is_measured_from_where_it_happened(
    tmp_path: Path,
) -> None:
    """A rig file on which nearly every touch slides (``touchy_rig_file``): on the smooth face
    of seed 1 each hole's first touch does when the controller sees it at once, and the same
    when it sees it 0.25 s late, the pressure already built.
    (CI, under load: the touch was taken where the controller first looked, and the travel on
    read was none; this test, before the CAN adapter kept the touch's own reading, saw no
    slide on a stalled touch.)"""
    rig = load_rig(touchy_rig_file(tmp_path / "touchy.toml"))
    plan = short_plan(2)
    slid = {}
    for kind in (LocalRound, _StalledAtTouch):
        lr = kind(rig, plan, "smooth", 1, true_rig_seed=None)
        try:
            res = lr.run()
        finally:
            lr.close()
        firsts = {e["hole"] for e in res.events if e["kind"] == "hole_slid" and e["attempt"] == 1}
        slid[kind.__name__] = firsts
    ids = {h.id for h in plan.holes}
    assert slid == {"LocalRound": ids, "_StalledAtTouch": ids}, slid


def test_a_kept_slide_is_placed_by_the_scans_way_down_the_facet(tmp_path: Path) -> None:
    """A slide the rig keeps (drills from where the front slid to) is a vector in its
    ``hole_collared``: its size from the telescope's travel, its way from the scan's facet.
    Against the simulator's truth (the slide it gave at that touch), on Trælen's rough face of
    seed 2 (the machine as drawn, 1 m holes, soft rock), the three kept slides of 6.8-13.0 mm are
    placed within 0.9-5.7 mm; leaving them out, as the encoders do, misses by the whole slide.
    Not always so: on seed 3 the scan's 10 cm plane spans two facets and the estimate of an
    8.2 mm slide is 12.5 mm off, which is why the verdict does not lean on it (README)."""
    rig, params = soft_rock(RIG)
    plan = shortened(load_plan(PLANS / "traelen.json"), 1.0)
    lr = LocalRound(rig, plan, "rough", 2, params, true_rig_seed=None, scan_file=tmp_path / "s.ply")
    slides: list[np.ndarray] = []  # the truth: the slide at each touch, in order
    give = lr.sim._slip_on_contact

    def kept_truth(nrm: np.ndarray, v: float) -> None:
        give(nrm, v)
        slides.append(lr.sim._slip.copy())

    lr.sim._slip_on_contact = kept_truth  # type: ignore[method-assign]
    try:
        res = lr.run()
    finally:
        lr.close()
    assert res.status == "done" and res.skipped == []
    truth, placed = [], []
    touch = 0
    for e in res.events:
        if e["kind"] == "hole_slid" and e["action"] == "recollar":
            touch += 1  # that touch is not the one drilled from
        elif e["kind"] == "hole_collared":
            if e["slide_m"] is not None:
                truth.append(slides[touch])
                placed.append(np.array(e["slide_m"]))
                d = np.array(e["deviation_m"]) - placed[-1]
                assert e["e_slid_m"] == pytest.approx(float(np.linalg.norm(d)))
                assert "with the slide placed down the scanned facet, about" in e["reason"]
            touch += 1
    assert len(truth) >= 2 and touch == len(slides)
    missed = sum(float(np.linalg.norm(t - p)) for t, p in zip(truth, placed, strict=True))
    assert missed < 0.5 * sum(float(np.linalg.norm(t)) for t in truth), (truth, placed)
