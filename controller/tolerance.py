"""Each hole's collar tolerance, held before and while it is drilled (issue 13, live tolerance).

Before: a hole cannot be held within its type's tolerance ``tol`` when the registration alone
puts its collar beyond it at two standard deviations,

    2 σ_reg > tol,

σ_reg the 1σ collar error of the survey's registration at that hole (√trace of its covariance,
:meth:`controller.registration.Registration.point_sigma_m`). Flagged by ``jumbo plan check
--survey`` and on the console's check page, before the round is approved.

While: at contact the controller knows where its feeder front met the rock (encoders and its
model), so the collar it will drill, ``e_rig = ‖planned − front‖``, and

    within    e_rig + 2 σ_reg ≤ tol
    at risk   e_rig ≤ tol < e_rig + 2 σ_reg
    out       e_rig > tol

The verdict goes out with the hole's ``hole_collared`` event, with the reason: the part of
``e_rig`` along the planned axis is where the rock stood off the plan's face, which no boom can
change; the part across it is the boom's aim. An ``out`` is named the rock's when the aim alone
is within the tolerance, else the aim's.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Literal

import numpy as np

from controller.plans.model import HoleType
from controller.slide import Slide

DEFAULT_TOLERANCES_M: dict[HoleType, float] = {
    HoleType.CONTOUR: 0.03,
    HoleType.LIFTER: 0.03,
    HoleType.CUT: 0.05,
    HoleType.RELIEF: 0.05,
    HoleType.STOPING: 0.10,
    HoleType.UNDEFINED: 0.05,
}
"""Collar tolerance (e, m) per hole type. The paper: 4.6 cm "is acceptable for many holes … but is
insufficient for holes near the tunnel floor and periphery", so contour and lifter holes get 3 cm;
cut and relief holes keep the cut's geometry within 5 cm; stoping holes between them tolerate 10 cm;
an untyped hole is held to 5 cm."""

HOLD_SIGMAS = 2.0
"""How many of the registration's standard deviations a held collar must keep inside its
tolerance (2: about 95 % of collars, were the error one-dimensional and normal)."""


def cannot_hold(tolerance_m: float, sigma_m: float | None) -> str | None:
    """Why the registration alone cannot hold this hole within its tolerance, or ``None``."""
    if sigma_m is None or HOLD_SIGMAS * sigma_m <= tolerance_m:
        return None
    return (
        f"the registration's collar error here is {sigma_m * 1e3:.1f} mm (1σ): "
        f"{HOLD_SIGMAS:g}σ = {HOLD_SIGMAS * sigma_m * 1e3:.1f} mm exceeds the tolerance "
        f"{tolerance_m * 1e3:.0f} mm (more targets, or targets nearer the face, shrink it)"
    )


def along_across(
    d_m: Sequence[float], collar_m: Sequence[float], toe_m: Sequence[float]
) -> tuple[float, float]:
    """A collar deviation ``d`` split along the planned hole's unit axis â (collar to toe)::

    e_along = d · â        (+ towards the rig when d = planned − drilled)
    e_across = ‖d − e_along â‖"""
    d = np.asarray(d_m, dtype=np.float64)
    axis = np.asarray(toe_m, dtype=np.float64) - np.asarray(collar_m, dtype=np.float64)
    axis /= np.linalg.norm(axis)
    along = float(d @ axis)
    return along, float(np.linalg.norm(d - along * axis))


Verdict = Literal["within", "at risk", "out"]


def verdict_at_contact(
    e_rig_m: float, e_along_m: float, tolerance_m: float, sigma_m: float | None
) -> tuple[Verdict, str]:
    """``(verdict, reason)`` for a collar the controller measured ``e_rig_m`` off its plan,
    ``e_along_m`` of it along the planned axis (+ towards the rig): ``within``, ``at risk`` or
    ``out``; the reason names what decides it."""
    band = HOLD_SIGMAS * (sigma_m or 0.0)
    tol_mm, e_mm = tolerance_m * 1e3, e_rig_m * 1e3
    if e_rig_m > tolerance_m:
        across_m = math.sqrt(max(0.0, e_rig_m**2 - e_along_m**2))
        where = (
            f"the rock stands {abs(e_along_m) * 1e3:.0f} mm "
            f"{'nearer than' if e_along_m > 0 else 'beyond'} the plan's face here"
            if across_m <= tolerance_m  # the aim alone is within: the rock decides it
            else f"the boom's aim is {across_m * 1e3:.0f} mm off the planned axis"
        )
        return "out", f"collar {e_mm:.0f} mm off its plan, tolerance {tol_mm:.0f} mm: {where}"
    if e_rig_m + band > tolerance_m:
        return "at risk", (
            f"collar {e_mm:.0f} mm off its plan, and the registration's {HOLD_SIGMAS:g}σ "
            f"{band * 1e3:.0f} mm takes it past the tolerance {tol_mm:.0f} mm"
        )
    return (
        "within",
        f"collar {e_mm:.0f} mm off its plan{_band_text(band)}, tolerance {tol_mm:.0f} mm",
    )


def _band_text(band_m: float) -> str:
    """The registration's 2σ band, named (none without a registration: a rig-frame plan)."""
    return f" (+ the registration's {HOLD_SIGMAS:g}σ {band_m * 1e3:.0f} mm)" if band_m else ""


def kept_slide_verdict(
    e_rig_m: float, tolerance_m: float, sigma_m: float | None, slide: Slide
) -> tuple[Verdict, str]:
    """A collar :func:`verdict_at_contact` calls ``within``, on a touch whose front slid and was
    drilled all the same (``controller/slide.py``): the front may stand the slide's size ``s``
    off where the encoders put it, in a direction they cannot see::

        within    e_rig + 2 σ_reg + s ≤ tol
        at risk   otherwise, and always when s is unknown"""
    band = HOLD_SIGMAS * (sigma_m or 0.0)
    tol_mm, e_mm = tolerance_m * 1e3, e_rig_m * 1e3
    s = slide.lateral_m
    if s is not None and e_rig_m + band + s <= tolerance_m:
        return "within", (
            f"collar {e_mm:.0f} mm off its plan{_band_text(band)}, + a slide of about "
            f"{s * 1e3:.0f} mm, tolerance {tol_mm:.0f} mm"
        )
    size = "of a size the scan cannot tell" if s is None else f"about {s * 1e3:.0f} mm"
    least = "" if slide.least_m is None else f", at least {slide.least_m * 1e3:.0f} mm"
    return "at risk", (
        f"collar {e_mm:.0f} mm off its plan by the encoders, but the front slid on its touch "
        f"({size}{least}) in a direction they cannot see; tolerance {tol_mm:.0f} mm"
    )


def tolerance_fields(
    types: Sequence[HoleType], sigma_m: Sequence[float | None] | None = None
) -> list[dict[str, float | None]]:
    """Per hole, what the start command carries for the verdict at contact: its type's
    tolerance and, when the plan was registered, the registration's 1σ at its collar."""
    sig: Sequence[float | None] = sigma_m if sigma_m is not None else [None] * len(types)
    return [
        {"tolerance_m": DEFAULT_TOLERANCES_M[t], "registration_sigma_m": s}
        for t, s in zip(types, sig, strict=True)
    ]
