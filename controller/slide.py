"""A feeder front that slid on its first touch of the rock, read off the feeder telescope.

On a facet steeper than the friction angle the front slides down the slope when it meets the
rock (the paper saw it at Trælen). Down the slope the rock stands farther along the feed axis,
so the telescope follows it: between the first touch and the feed pressure building, it travels
on by about

    a = s tan α                 (s: the lateral slide; α: the facet's slope from square),

which a front that bit at once does not (its seat compresses by less than
``[control] slide_travel_m``). With the face scan's slope at the hole the slide is

    s ≈ |a| / tan α ,

and without one (or on a facet the scan calls nearly square) it is unknown: counted beyond any
limit. The joint encoders never see it (the structure yields, the cylinders are locked).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

MIN_SLOPE_DEG = 2.0
"""Below this the scan's slope (good to a few degrees) says nothing of the slide's size."""


@dataclass(frozen=True)
class Slide:
    travel_m: float
    """The telescope's travel from the first touch to the pressure built."""
    lateral_m: float | None
    """The slide sideways it means, ``None`` when the slope is unknown."""
    limit_m: float
    """The slide this hole allows: the rig file's, or half its tolerance if less."""

    @property
    def slid(self) -> bool:
        return self.lateral_m is None or self.lateral_m > 0.0

    @property
    def beyond(self) -> bool:
        """Collar again (or skip the hole once the tries are spent)."""
        return self.lateral_m is None or self.lateral_m > self.limit_m


def slide_at_contact(
    travel_m: float,
    slope_deg: float | None,
    tolerance_m: float | None,
    travel_allowed_m: float,
    limit_m: float,
) -> Slide | None:
    """The slide, or ``None`` when the telescope's travel on since the touch is within
    ``travel_allowed_m`` (the front bit where it touched; a telescope pushed back is no slide
    down the slope)."""
    if not travel_m > travel_allowed_m:  # NaN: no slide read off a reading that is none
        return None
    limit = limit_m if tolerance_m is None else min(limit_m, 0.5 * tolerance_m)
    lateral = None
    if slope_deg is not None and slope_deg >= MIN_SLOPE_DEG:
        lateral = travel_m / math.tan(math.radians(slope_deg))
    return Slide(travel_m, lateral, limit)
