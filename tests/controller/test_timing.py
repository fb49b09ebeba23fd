"""Where a round's time went, per hole and phase, from its events (controller/timing.py):
stops left out, a resume booked to the phase it resumes into, nothing after the round's end."""

from __future__ import annotations

from typing import Any

from controller.timing import hole_phase_s, round_time


def _ev(t: float, kind: str, **data: Any) -> dict[str, Any]:
    return {"t_s": t, "kind": kind, **data}


def test_a_stop_is_no_holes_time_and_a_resume_goes_on_in_the_phase_it_names() -> None:
    events = [
        _ev(0.0, "phase", phase="MOVE", hole="1"),
        _ev(2.0, "paused", reason="operator pause"),
        _ev(10.0, "resumed", phase="RETRACT"),  # stopped with the feed out: it comes back first
        _ev(13.0, "phase", phase="MOVE", hole="1"),
        _ev(15.0, "phase", phase="APPROACH", hole="1"),
        _ev(16.0, "round_finished", round="R1", drilled=[], skipped=[]),
    ]
    assert hole_phase_s(events) == {"1": {"MOVE": 4.0, "RETRACT": 3.0, "APPROACH": 1.0}}
    t = round_time(events, 0)
    assert t.round_s == 8.0 and t.phase_s["PAUSED"] == 8.0


def test_nothing_after_the_rounds_end_is_the_rounds() -> None:
    """An abort in hole 3's drilling, then a calibration's e-stop filed under the round the rig
    still names: the drilling ended with the abort."""
    events = [
        _ev(0.0, "phase", phase="DRILL", hole="3"),
        _ev(5.0, "round_aborted", round="R1", drilled=[]),
        _ev(600.0, "estop", reason="machine e-stop"),
        _ev(601.0, "reset", phase="IDLE"),
    ]
    assert hole_phase_s(events) == {"3": {"DRILL": 5.0}}
    assert round_time(events, 0).round_s == 5.0
