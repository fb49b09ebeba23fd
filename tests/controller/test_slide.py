"""``controller/slide.py``: a slide read off the feeder telescope's travel after the touch,
over the whole input space (Hypothesis)."""

from __future__ import annotations

import math

from hypothesis import given
from hypothesis import strategies as st

from controller.slide import MAX_SLOPE_DEG, MIN_SLOPE_DEG, SLOPE_ERROR_DEG, slide_at_contact

travel = st.floats(-0.2, 0.2, allow_nan=False)
slope = st.one_of(st.none(), st.floats(0.0, 90.0))  # the wire allows 0-90 degrees
tolerance = st.one_of(st.none(), st.floats(0.005, 0.2))
allowed = st.floats(0.0005, 0.01)
limit = st.floats(0.005, 0.1)
give = st.floats(0.0, 0.0005)


@given(travel, slope, tolerance, allowed, limit, give)
def test_a_slide_is_read_exactly_when_the_travel_exceeds_the_seats_give(
    t: float, alpha: float | None, tol: float | None, ok: float, lim: float, g: float
) -> None:
    slide = slide_at_contact(t, alpha, tol, ok, lim, g)
    assert (slide is None) == (t <= ok)  # pushed back (t < 0) is no slide down the slope
    if slide is None:
        return
    assert slide.limit_m == (lim if tol is None else min(lim, tol / 2))
    if alpha is None or alpha > MAX_SLOPE_DEG:
        # unknown, nor its least (no slope, or nearly along the feed): never skipped
        assert slide.lateral_m is None and slide.least_m is None
        assert slide.beyond and not slide.surely_beyond
        return
    assert slide.least_m is not None
    # the least: all the allowance given, the facet as steep as the scan's error allows
    steepest = math.radians(alpha + SLOPE_ERROR_DEG)
    assert math.isclose(slide.least_m * math.tan(steepest), t - ok, rel_tol=1e-9)
    assert slide.least_m > 0.0
    assert slide.surely_beyond == (slide.least_m > slide.limit_m)
    if alpha < MIN_SLOPE_DEG:  # nearly square: the size unknown, never taken as small
        assert slide.lateral_m is None and slide.beyond
        return
    assert slide.lateral_m is not None and slide.least_m <= slide.lateral_m
    # a = s tan(alpha) beyond the seat's give, back again
    assert math.isclose(slide.lateral_m * math.tan(math.radians(alpha)), t - g, rel_tol=1e-9)
    assert slide.beyond == (slide.lateral_m > slide.limit_m)
    assert not slide.surely_beyond or slide.beyond  # skipped only what is collared again


@given(slope, tolerance)
def test_no_reading_is_no_slide(alpha: float | None, tol: float | None) -> None:
    assert slide_at_contact(math.nan, alpha, tol, 0.003, 0.02, 0.001) is None


def test_the_rig_files_numbers() -> None:
    """With the rig file's 2 mm allowed and 1 mm of give: 3 mm more on a 11 degree facet is
    1 cm sideways, kept; the review's case, 2.94 mm on 11 degrees for a contour hole (1.5 cm),
    is kept too (counting the give as slide made it 1.5 cm); 5 mm on a 5 degree facet is
    4.6 cm, beyond, and at least 1.9 cm, so kept once the tries are spent, while 12 mm there
    is surely beyond; 3 mm pushed back is none."""
    kept = slide_at_contact(0.003, 11.0, 0.05, 0.002, 0.02, 0.001)
    assert kept is not None and kept.lateral_m is not None
    assert 0.0095 < kept.lateral_m < 0.0105 and not kept.beyond
    contour = slide_at_contact(0.00294, 11.0, 0.03, 0.002, 0.02, 0.001)
    assert contour is not None and contour.limit_m == 0.015 and not contour.beyond
    steep = slide_at_contact(0.005, 5.0, 0.05, 0.002, 0.02, 0.001)
    assert steep is not None and steep.lateral_m is not None and steep.least_m is not None
    assert 0.044 < steep.lateral_m < 0.047 and steep.beyond
    assert 0.018 < steep.least_m < 0.020 and not steep.surely_beyond
    far = slide_at_contact(0.012, 5.0, 0.05, 0.002, 0.02, 0.001)
    assert far is not None and far.surely_beyond
    assert slide_at_contact(-0.003, 17.0, 0.05, 0.002, 0.02, 0.001) is None
    # the review's case: 10 mm on a facet scanned at 1.9 degrees is at least 7 cm, as at 2.0
    for alpha in (1.9, 2.0):
        square = slide_at_contact(0.010, alpha, 0.05, 0.002, 0.02, 0.001)
        assert square is not None and square.least_m is not None
        assert 0.070 < square.least_m < 0.080 and square.surely_beyond
