"""``controller/slide.py``: a slide read off the feeder telescope's travel after the touch,
over the whole input space (Hypothesis)."""

from __future__ import annotations

import math

from hypothesis import given
from hypothesis import strategies as st

from controller.slide import MIN_SLOPE_DEG, slide_at_contact

travel = st.floats(-0.2, 0.2, allow_nan=False)
slope = st.one_of(st.none(), st.floats(0.0, 89.0))
tolerance = st.one_of(st.none(), st.floats(0.005, 0.2))
allowed = st.floats(0.0005, 0.01)
limit = st.floats(0.005, 0.1)


@given(travel, slope, tolerance, allowed, limit)
def test_a_slide_is_read_exactly_when_the_travel_exceeds_the_seats_give(
    a: float, alpha: float | None, tol: float | None, give: float, lim: float
) -> None:
    slide = slide_at_contact(a, alpha, tol, give, lim)
    assert (slide is None) == (a <= give)  # pushed back (a < 0) is no slide down the slope
    if slide is None:
        return
    assert slide.slid
    assert slide.limit_m == (lim if tol is None else min(lim, tol / 2))
    if alpha is None or alpha < MIN_SLOPE_DEG:
        assert slide.lateral_m is None and slide.beyond  # unknown: never taken as small
    else:
        assert slide.lateral_m is not None
        # a = s tan(alpha), back again
        assert math.isclose(slide.lateral_m * math.tan(math.radians(alpha)), a, rel_tol=1e-9)
        assert slide.beyond == (slide.lateral_m > slide.limit_m)


@given(slope, tolerance)
def test_no_reading_is_no_slide(alpha: float | None, tol: float | None) -> None:
    assert slide_at_contact(math.nan, alpha, tol, 0.003, 0.02) is None


def test_the_rig_files_numbers() -> None:
    """3 mm more on a 17 degree facet is 1 cm sideways: kept; on a 5 degree one 3.4 cm: beyond;
    3 mm pushed back is none."""
    kept = slide_at_contact(0.0031, 17.0, 0.05, 0.003, 0.02)
    assert kept is not None and kept.lateral_m is not None
    assert 0.009 < kept.lateral_m < 0.011 and not kept.beyond
    steep = slide_at_contact(0.0031, 5.0, 0.05, 0.003, 0.02)
    assert steep is not None and steep.lateral_m is not None
    assert 0.033 < steep.lateral_m < 0.037 and steep.beyond
    assert slide_at_contact(-0.003, 17.0, 0.05, 0.002, 0.02) is None
    contour = slide_at_contact(0.005, 20.0, 0.03, 0.003, 0.02)  # 1.4 cm: over half its 3 cm
    assert contour is not None and contour.limit_m == 0.015 and not contour.beyond
