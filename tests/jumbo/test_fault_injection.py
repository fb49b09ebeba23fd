"""Fault injection in simulated time: the spec, one injected round, and the whole matrix
(``jumbo faults``), whose every row must stop the boom in time with the bit near where it was."""

from __future__ import annotations

import io
import json

import pytest

from jumbo.cli import main
from jumbo.faults import KINDS, PHASES, STOP_WITHIN_S, TOOL_MOVED_MAX_M, FaultSpecError, parse_spec
from tests.conftest import PLANS


def test_spec_parses_kind_args_phase_hole_and_offset() -> None:
    s = parse_spec("stuck_valve:boom_slew:0.9@DRILL:2")
    assert (s.kind, s.args, s.phase, s.hole, s.offset_s) == (
        "stuck_valve",
        ("boom_slew", "0.9"),
        "DRILL",
        "2",
        0.0,
    )
    s = parse_spec("frozen_sensors@collar:1+1.5")
    assert (s.phase, s.hole, s.offset_s, s.text) == (
        "COLLAR",
        "1",
        1.5,
        "frozen_sensors@COLLAR:1+1.5",
    )


@pytest.mark.parametrize(
    ("spec", "says"),
    [
        ("nonsense@DRILL", "unknown fault kind"),
        ("stuck_valve@LUNCH", "unknown phase"),
        ("stuck_valve:elbow@DRILL", "unknown axis"),
        ("stuck_valve:boom_slew:2@DRILL", "outside -1.0..1.0"),
        ("stuck_valve:boom_slew:x@DRILL", "not a number"),
        ("manual:1@DRILL", "takes no arguments"),
        ("stale_feedback:Nope@MOVE", "unknown frame"),
        ("feed_runaway:boom_lift@MOVE", "a feed is"),
        ("manual@MOVE+nan", "offset must be"),
        ("manual", "expected KIND"),
    ],
)
def test_a_bad_spec_says_what_was_expected(spec: str, says: str) -> None:
    with pytest.raises(FaultSpecError, match=says):
        parse_spec(spec)


def test_jumbo_round_inject_reports_the_fault() -> None:
    out = io.StringIO()
    code = main(
        [
            "round",
            str(PLANS / "traelen.json"),
            "--in-process",
            "--json",
            "--inject",
            "stuck_valve:boom_slew:0.9@DRILL:1",
        ],
        out,
    )
    doc = json.loads(out.getvalue())
    f = doc["fault"]
    assert code == 0 and f["passed"], f
    assert {
        "kind",
        "reason",
        "phase",
        "hole",
        "injected_at_s",
        "stopped_at_s",
        "max_tool_displacement_m",
    } <= set(f)
    assert f["kind"] == "stuck_valve" and f["phase"] == "DRILL" and f["hole"] == "1"
    assert "boom_slew" in f["reason"] and doc["status"].startswith("fault")
    assert 0 < f["stopped_at_s"] - f["injected_at_s"] <= STOP_WITHIN_S
    assert doc["drilled"] == []  # the first hole was stopped mid-drill


def test_processes_mode_refuses_what_it_cannot_do(capsys: pytest.CaptureFixture[str]) -> None:
    plan = str(PLANS / "traelen.json")
    assert main(["round", plan, "--speed", "100"], io.StringIO()) == 2
    assert "real time only" in capsys.readouterr().err
    assert main(["round", plan, "--inject", "manual@MOVE"], io.StringIO()) == 2
    assert "needs --in-process" in capsys.readouterr().err


def test_every_fault_in_every_phase_stops_the_boom_in_time() -> None:
    out = io.StringIO()
    code = main(["faults", "--json"], out)
    doc = json.loads(out.getvalue())
    rows = doc["rows"]
    assert {r["phase"] for r in rows} == set(PHASES)
    assert {r["kind"] for r in rows} == set(KINDS)
    stuck = {r["spec"].split("@")[0] for r in rows if r["kind"] == "stuck_valve"}
    assert len(stuck) == 7  # one per joint
    failed = [r for r in rows if not r["passed"]]
    assert code == 0 and not failed, json.dumps(failed, indent=1)
    for r in rows:  # the targets, checked again from the figures
        if r["observable_at_s"] is None:
            assert r["stopped_at_s"] is None or r["reason"], r
            continue
        assert r["stopped_at_s"] is not None, r
        late = r["stopped_at_s"] - max(r["observable_at_s"], r["injected_at_s"])
        limit = 0.01 if r["kind"] in ("machine_estop", "operator_estop") else STOP_WITHIN_S
        assert late <= limit + 1e-9, r
        assert r["max_tool_displacement_m"] <= TOOL_MOVED_MAX_M, r
    shown = [r for r in rows if r["observable_at_s"] is not None]
    assert len(shown) >= 0.85 * len(rows)  # most faults show: the matrix is not vacuous


def test_the_simulated_links_follow_persistence_still_stops_a_stuck_valve() -> None:
    """With the simulated link's 50 ms persistence for small follow misses (``[safety]
    follow_persist_s``; a real bus keeps 0), the stuck valve whose miss starts under twice the
    tolerance still stops the boom, 50 ms later than on a real bus and with the bit tip within
    the matrix's 5 cm; and on the rig file's 0 it passes the 100 ms target."""
    from controller.plans import load_plan
    from controller.rig_model import load_rig
    from jumbo.faults import run_matrix

    rig = load_rig()
    plan = load_plan(PLANS / "traelen.json")
    spec = parse_spec("stuck_valve:boom_telescope:0.9@MOVE:1+2.5")
    sim_link = rig.model_copy(
        update={"safety": rig.safety.model_copy(update={"follow_persist_s": 0.05})}
    )
    [bus] = run_matrix(rig, plan, [spec])
    [persisting] = run_matrix(sim_link, plan, [spec])
    assert bus.passed, bus
    assert persisting.stopped_in == "FAULT" and "does not follow" in persisting.reason, persisting
    assert persisting.stopped_at_s is not None and bus.stopped_at_s is not None
    assert 0.0 < persisting.stopped_at_s - bus.stopped_at_s <= 0.05 + 0.011
    assert persisting.max_tool_displacement_m <= TOOL_MOVED_MAX_M
