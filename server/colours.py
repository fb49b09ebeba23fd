"""How a hole is shown, in the console's face view and in the 3D view alike: one rule
(:func:`hole_shown`) and one palette (``HOLE_FILLS``, also in ``web/wire.js``).

A hole with an e (the rig's at contact, or the scanner's) is shown by it against its type's
tolerance: ``out`` beyond it, ``at risk`` within it when the rig's verdict said so (the
registration's 2σ takes it over), else ``within``; a hole without one by its status."""

from __future__ import annotations

HOLE_FILLS = {
    "planned": "#d8dee4",
    "drilling": "#0969da",
    "drilled": "#6e7781",
    "within": "#1a7f37",
    "at risk": "#d4a72c",
    "out": "#cf222e",
    "skipped": "#bf8700",
    "excluded": "#ffffff",
    "unreachable": "#24292f",
}
"""``drilled``: drilled with no e measured, by neither the rig nor the scanner."""


def hole_shown(status: str, e_m: float | None, tolerance_m: float, verdict: str | None) -> str:
    if e_m is not None:
        if e_m > tolerance_m:
            return "out"
        return "at risk" if verdict == "at risk" else "within"
    return status if status in HOLE_FILLS else "planned"


def rgb(hex_colour: str) -> tuple[int, int, int]:
    """``"#1a7f37"`` → ``(26, 127, 55)``."""
    h = hex_colour.lstrip("#")
    return int(h[0:2], 16), int(h[2:4], 16), int(h[4:6], 16)
