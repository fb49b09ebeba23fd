"""Live tolerance: the flag before a hole is drilled and the verdict at its contact, over the whole
input space (Hypothesis), and the controller's collar event split along and across the axis."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controller.sequencer import HoleTarget
from controller.sequencer.phases import collared
from controller.slide import Slide
from controller.tolerance import HOLD_SIGMAS, cannot_hold, kept_slide_verdict, verdict_at_contact

_tol = st.floats(0.005, 0.5)
_sigma = st.one_of(st.none(), st.floats(0.0, 0.1))


@given(tol=_tol, sigma=_sigma)
def test_a_hole_is_flagged_exactly_when_two_sigma_exceed_its_tolerance(
    tol: float, sigma: float | None
) -> None:
    why = cannot_hold(tol, sigma)
    assert (why is not None) == (sigma is not None and HOLD_SIGMAS * sigma > tol)
    if why is not None:
        assert sigma is not None and f"{sigma * 1e3:.1f} mm (1σ)" in why


@given(e=st.floats(0.0, 0.5), share=st.floats(-1.0, 1.0), tol=_tol, sigma=_sigma)
def test_the_verdict_at_contact_follows_the_inequalities(
    e: float, share: float, tol: float, sigma: float | None
) -> None:
    along = share * e
    verdict, why = verdict_at_contact(e, along, tol, sigma)
    band = HOLD_SIGMAS * (sigma or 0.0)
    if e > tol:
        assert verdict == "out"
        # the rock is blamed only where the aim, the part across the axis, is within the tolerance
        across = (e**2 - along**2) ** 0.5
        assert ("rock stands" in why) == (across <= tol), (across, tol, why)
        assert ("the boom's aim is" in why) == (across > tol)
    elif e + band > tol:
        assert verdict == "at risk"
    else:
        assert verdict == "within"
    assert f"tolerance {tol * 1e3:.0f} mm" in why


_slide = st.builds(
    lambda lateral, least: Slide(0.005, lateral, least, 0.02),
    st.one_of(st.none(), st.floats(0.0, 0.2)),
    st.one_of(st.none(), st.floats(0.0, 0.2)),
)


@given(e=st.floats(0.0, 0.5), share=st.floats(-1.0, 1.0), tol=_tol, sigma=_sigma, slide=_slide)
def test_a_kept_slide_is_within_only_if_its_size_cannot_take_the_collar_out(
    e: float, share: float, tol: float, sigma: float | None, slide: Slide
) -> None:
    """The encoders do not see a slide's direction: a collar they call within stays within
    only if it would with the slide's whole size added; one of unknown size is at risk; the
    slide never makes a verdict better, nor an at risk or an out any different."""
    a = np.array([1.0, 0.0, 0.0])
    front = np.array(_hole(a).collar_m) - e * np.array([share, (1 - share**2) ** 0.5, 0.0])
    hole = _hole(a, tol, sigma)
    plain, kept = collared(hole, front, 1.0), collared(hole, front, 1.0, slide)
    band = HOLD_SIGMAS * (sigma or 0.0)
    if plain.verdict != "within":
        assert (kept.verdict, kept.reason) == (plain.verdict, plain.reason)
        return
    s = slide.lateral_m
    fits = s is not None and kept.e_m + band + s <= tol
    assert kept.verdict == ("within" if fits else "at risk")
    assert kept.verdict == kept_slide_verdict(kept.e_m, tol, sigma, slide)[0]
    assert f"tolerance {tol * 1e3:.0f} mm" in kept.reason
    if not fits:
        assert "slid on its touch" in kept.reason


def _hole(axis: np.ndarray, tol: float | None = 0.03, sigma: float | None = 0.004) -> HoleTarget:
    collar = np.array([11.0, 0.4, 2.0])
    toe = collar + 5.0 * axis / np.linalg.norm(axis)
    return HoleTarget("7", tuple(collar), tuple(toe), tolerance_m=tol, registration_sigma_m=sigma)  # type: ignore[arg-type]


@settings(max_examples=100, deadline=None)
@given(
    axis=st.tuples(st.floats(0.5, 1.0), st.floats(-0.3, 0.3), st.floats(-0.3, 0.3)),
    off=st.tuples(*[st.floats(-0.2, 0.2)] * 3),
)
def test_the_collar_event_splits_the_rig_measured_error_along_and_across_the_axis(
    axis: tuple[float, float, float], off: tuple[float, float, float]
) -> None:
    a = np.array(axis) / np.linalg.norm(axis)
    hole = _hole(a)
    front = np.array(hole.collar_m) + np.array(off)
    ev = collared(hole, front, 1.2)
    assert ev.e_m == pytest.approx(float(np.linalg.norm(off)))
    assert ev.e_along_m == pytest.approx(-float(np.array(off) @ a), abs=1e-12)
    assert ev.e_m**2 == pytest.approx(ev.e_along_m**2 + ev.e_across_m**2, abs=1e-12)
    assert ev.verdict == verdict_at_contact(ev.e_m, ev.e_along_m, 0.03, 0.004)[0]


def test_a_rock_standing_off_the_face_is_out_and_named_so() -> None:
    a = np.array([1.0, 0.0, 0.0])
    hollow = collared(_hole(a), np.array(_hole(a).collar_m) + 0.06 * a, 1.0)
    assert (
        hollow.verdict == "out" and "the rock stands 60 mm beyond the plan's face" in hollow.reason
    )
    aim = collared(_hole(a), np.array(_hole(a).collar_m) + [0.0, 0.05, 0.0], 1.0)
    assert aim.verdict == "out" and "the boom's aim is 50 mm off the planned axis" in aim.reason
    # 40 mm off: 20 along, 34.6 across a 30 mm tolerance: the aim's, though the rock stood off too
    both = collared(_hole(a), np.array(_hole(a).collar_m) + [-0.02, 0.0346, 0.0], 1.0)
    assert both.verdict == "out" and "the boom's aim is 35 mm off" in both.reason
    untold = collared(_hole(a, tol=None), np.array(_hole(a).collar_m), 1.0)
    assert untold.verdict is None and untold.reason == ""
