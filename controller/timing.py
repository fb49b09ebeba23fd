"""Where a round's time went, from its events (issue 14's figures).

A ``phase`` event starts a phase at its ``t_s``; the phase lasts until the next ``phase`` event,
the last one until the round's end (``round_finished`` or ``round_aborted``), else its last
event. The round lasts from its first ``phase`` event to its
last event, less the time stopped (PAUSED, ESTOP, FAULT: an operator's or a fault's, not the
cycle's) (``round_s``). Per phase, the total seconds::

    phase_s[p] = Σ (t_next − t)   over the events that start p

and the time around drilling per drilled hole, the lever the cycle-time work pulls::

    non_drilling_s_per_hole = (round_s − phase_s[COLLAR] − phase_s[DRILL]) / holes drilled

Per hole (``hole_s``), the same sums over the phase events that name it: a hole's RETRACT,
MOVE and APPROACH lead to it, its RETRACT_DRILL brings the bit out of it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

IN_ROCK = ("COLLAR", "DRILL")
"""The phases in which the bit is in the rock."""
STOPPED = ("PAUSED", "ESTOP", "FAULT")
"""The phases that are no part of the cycle."""


@dataclass(frozen=True)
class RoundTime:
    round_s: float
    phase_s: dict[str, float]
    non_drilling_s_per_hole: float | None
    """``None`` when no hole was drilled."""


STOP_KINDS = {"paused": "PAUSED", "estop": "ESTOP", "fault": "FAULT"}
"""A stop's event starts a stopped stretch; ``resumed`` goes back to the phase it stopped."""


ENDS = ("round_finished", "round_aborted")
"""A round's end: its last phase ends there, and nothing after it is the round's (an e-stop of
a calibration after an abort, filed under the round the rig still names)."""


def _marks(events: Sequence[dict[str, Any]]) -> tuple[list[tuple[float, str, Any]], float]:
    """(t, phase, hole) whenever the phase changes: phase events, stops, and resumes (into the
    phase the resume names: a move stopped with the feed out resumes as a retract); and when
    the last phase ends (the round's end, else its last event)."""
    out: list[tuple[float, str, Any]] = []
    last: tuple[str, Any] | None = None
    for e in events:
        kind = e.get("kind")
        if kind in ENDS and out:
            return out, float(e["t_s"])
        if kind == "phase":
            last = (str(e["phase"]), e.get("hole"))
            out.append((float(e["t_s"]), *last))
        elif kind in STOP_KINDS and out:
            out.append((float(e["t_s"]), STOP_KINDS[str(kind)], None))
        elif kind == "resumed" and last is not None:
            last = (str(e.get("phase") or last[0]), last[1])
            out.append((float(e["t_s"]), *last))
    return out, max((float(e["t_s"]) for e in events), default=0.0)


def round_time(events: Sequence[dict[str, Any]], drilled: int) -> RoundTime:
    marks, end_s = _marks(events)
    starts = [(t, p) for t, p, _ in marks]
    if not starts:
        return RoundTime(0.0, {}, None)
    phase_s: dict[str, float] = {}
    for (t, phase), (t_next, _) in zip(starts, [*starts[1:], (end_s, "")], strict=True):
        phase_s[phase] = phase_s.get(phase, 0.0) + max(0.0, t_next - t)
    round_s = end_s - starts[0][0] - sum(phase_s.get(p, 0.0) for p in STOPPED)
    in_rock = sum(phase_s.get(p, 0.0) for p in IN_ROCK)
    per_hole = (round_s - in_rock) / drilled if drilled > 0 else None
    return RoundTime(round_s, phase_s, per_hole)


def hole_phase_s(events: Sequence[dict[str, Any]]) -> dict[str, dict[str, float]]:
    """Per hole, the seconds of each phase that named it (stops left out), in drilling order."""
    marks, end_s = _marks(events)
    if not marks:
        return {}
    out: dict[str, dict[str, float]] = {}
    for (t, phase, hole), (t_next, _, _) in zip(
        marks, [*marks[1:], (end_s, "", None)], strict=True
    ):
        if hole is None or phase in STOPPED:
            continue
        per = out.setdefault(str(hole), {})
        per[phase] = per.get(phase, 0.0) + max(0.0, t_next - t)
    return out
