"""A feeder front that slid on its first touch of the rock, read off the feeder telescope.

On a facet steeper than the friction angle the front slides down the slope when it meets the
rock (the paper saw it at Trælen). Down the slope the rock stands farther along the feed axis,
so the telescope follows it: between the first touch and the feed pressure building, it travels
on by its seat's give ``g`` and

    a = s tan α                 (s: the lateral slide; α: the facet's slope from square),

where a front that bit at once moves by its seat's give only (less than
``[control] slide_travel_m``). With the face scan's slope at the hole the slide is about

    s ≈ (t − g) / tan α         (t: the telescope's travel on, g: ``[control] seat_give_m``),

and at least

    s_least = (t − t_allowed) / tan(α + δα)

(the seat gave all it can; the scan's slope reads up to ``δα`` = :data:`SLOPE_ERROR_DEG` off the
rock's, tested in ``tests/controller/test_facescan.py``). Without a slope (no scan, a scan no
longer trusted, a facet the scan calls nearly along the feed) neither is known; on a facet the
scan calls nearly square the size is unknown (``tan α`` within the scan's error is as good as
0) but its least is not. The joint encoders never see a slide (the structure yields, the
cylinders are locked).

What to do (:attr:`Slide.beyond`, :attr:`Slide.surely_beyond`): a slide estimated beyond the
hole's limit, or of unknown size, is collared again; once the tries are spent, only a slide that
is beyond the limit even at its least skips the hole, and any other is drilled from that last,
slowest touch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

MIN_SLOPE_DEG = 2.0
"""Below this the scan's slope (good to a few degrees) says nothing of the slide's size; its
least, with the facet as steep as the scan's error allows, still holds."""
SLOPE_ERROR_DEG = 4.0
"""How far the scan's slope at a hole may be from the rock's (the face scan's tested bound)."""
MAX_SLOPE_DEG = 80.0
"""Above this the facet lies nearly along the feed: within the scan's error ``tan α`` runs off
towards infinity, so neither the slide's size nor its least is known."""


@dataclass(frozen=True)
class Slide:
    travel_m: float
    """The telescope's travel from the first touch to the pressure built."""
    lateral_m: float | None
    """The slide sideways it means, ``(t − g) / tan α``; ``None`` when the slope is unknown."""
    least_m: float | None
    """The least slide sideways it can mean, ``(t − t_allowed) / tan(α + δα)``."""
    limit_m: float
    """The slide this hole allows: the rig file's, or half its tolerance if less."""

    @property
    def beyond(self) -> bool:
        """Collar again, if there are tries left."""
        return self.lateral_m is None or self.lateral_m > self.limit_m

    @property
    def surely_beyond(self) -> bool:
        """Skip the hole once the tries are spent: beyond the limit even at its least."""
        return self.least_m is not None and self.least_m > self.limit_m


def slide_at_contact(
    travel_m: float,
    slope_deg: float | None,
    tolerance_m: float | None,
    travel_allowed_m: float,
    limit_m: float,
    seat_give_m: float,
) -> Slide | None:
    """The slide, or ``None`` when the telescope's travel on since the touch is within
    ``travel_allowed_m`` (the front bit where it touched; a telescope pushed back is no slide
    down the slope)."""
    if not travel_m > travel_allowed_m:  # NaN: no slide read off a reading that is none
        return None
    limit = limit_m if tolerance_m is None else min(limit_m, 0.5 * tolerance_m)
    if slope_deg is None or not 0.0 <= slope_deg <= MAX_SLOPE_DEG:  # NaN too
        return Slide(travel_m, None, None, limit)
    least = (travel_m - travel_allowed_m) / math.tan(math.radians(slope_deg + SLOPE_ERROR_DEG))
    if slope_deg < MIN_SLOPE_DEG:
        return Slide(travel_m, None, least, limit)
    lateral = max(travel_m - seat_give_m, 0.0) / math.tan(math.radians(slope_deg))
    return Slide(travel_m, lateral, least, limit)
