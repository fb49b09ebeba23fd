"""Where the rock is along each hole's axis, from a scan of the face (a point cloud, rig frame).

For a hole from collar ``c`` to toe ``t``, axis ``a = (t − c)/|t − c|``, each scanned point
``p`` has an along-axis coordinate ``s = (p − c)·a`` and a distance from the axis
``ρ = |(p − c) − s a|``. The points within ``radius_m`` of the axis (the feeder front's
footprint) and ``window_m`` of the collar are the rock the front will meet; the 20th percentile
of their ``s`` is where it meets it (``rock_along_m``: + beyond the planned collar, into the
rock). A low percentile, not the median: a knob under part of the front is met first, and an
estimate too near only makes the feed creep sooner. The local slope is the angle
between the axis and the normal of the plane fitted (least squares, SVD) to the points within
``slope_radius_m``, where they make a plane (:data:`PLANE_SPREAD_M`; else no slope, and the
feed creeps onto the rock as on a steep facet); its way down, across the axis, is where a front
that slides on its touch goes (the rock pushes it along its normal ``n``, turned towards the rig)::

    downslope = (n − (n·a) a) / ‖n − (n·a) a‖        (none on a facet under 2° from square)

Too few points (a hole outside the scan, a shadow): no estimate, and the
hole is approached as without a scan.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from controller.errors import JumboError
from controller.slide import MIN_SLOPE_DEG

MIN_POINTS = 6
"""Fewer scanned points than this near a hole's axis give it no estimate."""
PLANE_SPREAD_M = 0.01
"""A slope needs a plane: the slope's patch spread (RMS) at least 1 cm along two directions
and half as much, or less, along the third (a patch 10 cm in radius spreads 5 cm; a scanner's
single line, a cut edge or a cloud of dust gives no normal, and so no slope)."""
NEAR_PERCENTILE = 20.0
"""Which of the points on the axis is taken as the rock: the nearest fifth, not the middle."""


@dataclass(frozen=True)
class RockAtHole:
    rock_along_m: float
    """Where the scanned rock meets the hole's axis, from the planned collar (m, + into the rock)."""
    slope_deg: float
    """Angle between the hole's axis and the rock's normal there (0: the face square to the hole)."""
    points: int
    downslope: tuple[float, float, float] | None = None
    """The rig-frame unit vector, across the axis, down the facet (equation above), or ``None``
    on a facet too square to tell (under :data:`~controller.slide.MIN_SLOPE_DEG`)."""


def load_scan(path: Path) -> np.ndarray:
    """The ``(n, 3)`` points of a scan file (PLY, or any point format trimesh reads), metres in
    the rig frame; :class:`JumboError` naming the file when it holds none."""
    import trimesh

    try:
        loaded = trimesh.load(str(path))
    except (OSError, ValueError, KeyError, IndexError, TypeError) as exc:
        raise JumboError(f"{path}: not a point cloud trimesh can read ({exc})") from None
    return _points(loaded, str(path))


MAX_SCAN_BYTES = 15 * 1024 * 1024
"""An uploaded scan's limit: 15 MiB (the server takes no request over 16 MiB), 1.3 million points
as binary PLY of float32 (a face at 2.5 cm spacing is some 50 000)."""


def parse_scan(raw: bytes, source: str) -> np.ndarray:
    """The points of a PLY file's bytes (an upload); :class:`JumboError` naming ``source`` for
    anything else: a file that is not PLY, or holds no finite points, whatever is in it."""
    import io

    import trimesh

    if not raw.startswith(b"ply"):
        raise JumboError(f"{source}: not a PLY file (a PLY file begins with 'ply')")
    try:
        loaded = trimesh.load(io.BytesIO(raw), file_type="ply")
    except Exception as exc:  # hostile bytes: any failure of the reader is a refusal
        raise JumboError(f"{source}: not a point cloud trimesh can read ({exc})") from None
    return _points(loaded, source)


def _points(loaded: object, source: str) -> np.ndarray:
    points = np.asarray(getattr(loaded, "vertices", ()), dtype=np.float64).reshape(-1, 3)
    if len(points) == 0:
        raise JumboError(f"{source}: a face scan needs x, y, z points; it has none")
    return within_reach(points, source)


MAX_COORDINATE_M = 1.0e7
"""A scan's coordinates are metres: a site's own frame, or a map's (UTM: eastings of some
500 km, northings up to 10 000 km). Beyond 10 000 km of its origin a point is no face's; near
1e154 its square overflows a float, and the k-d tree with it."""


def _reachable(points_m: np.ndarray) -> np.ndarray:
    """Per point: finite and within :data:`MAX_COORDINATE_M` of the origin in each coordinate."""
    return (np.abs(points_m) <= MAX_COORDINATE_M).all(axis=-1)


def within_reach(points_m: np.ndarray, source: str) -> np.ndarray:
    """``points_m`` when every point is :func:`_reachable`; :class:`JumboError` naming
    ``source`` and how many are not."""
    bad = int((~_reachable(points_m)).sum())
    if bad:
        raise JumboError(
            f"{source}: a face scan needs finite x, y, z points within "
            f"{MAX_COORDINATE_M:.0f} m of its frame's origin; {bad} of its {len(points_m)} are not"
        )
    return points_m


def rock_at_hole(
    points_m: np.ndarray,
    collar_m: np.ndarray,
    toe_m: np.ndarray,
    radius_m: float = 0.05,
    window_m: float = 0.5,
    slope_radius_m: float = 0.10,
) -> RockAtHole | None:
    """The scan's rock on one hole's axis (equations above), or ``None`` without enough points."""
    c = np.asarray(collar_m, dtype=np.float64)
    a = np.asarray(toe_m, dtype=np.float64) - c
    a /= np.linalg.norm(a)
    rel = points_m - c
    s = rel @ a
    rho = np.linalg.norm(rel - s[:, None] * a, axis=1)
    near = (rho <= radius_m) & (np.abs(s) <= window_m)
    if int(near.sum()) < MIN_POINTS:
        return None
    along = float(np.percentile(s[near], NEAR_PERCENTILE))
    patch = points_m[(rho <= slope_radius_m) & (np.abs(s - along) <= window_m)]
    slope = math.nan
    down: tuple[float, float, float] | None = None
    if len(patch) >= MIN_POINTS:
        _, singular, directions = np.linalg.svd(patch - patch.mean(axis=0), full_matrices=False)
        rms_m = singular / math.sqrt(len(patch))  # the spread along each principal direction
        if rms_m[1] >= PLANE_SPREAD_M and rms_m[2] <= rms_m[1] / 2:  # a plane
            normal = directions[-1]
            normal = -normal if normal @ a > 0 else normal  # out of the rock, towards the rig
            slope = math.degrees(math.acos(min(1.0, abs(float(normal @ a)))))
            across = normal - float(normal @ a) * a
            if slope >= MIN_SLOPE_DEG:
                x, y, z = (float(v) for v in across / np.linalg.norm(across))
                down = (x, y, z)
    return RockAtHole(
        rock_along_m=along,
        slope_deg=slope,
        points=int(near.sum()),
        downslope=down,
    )


HoleAxis = tuple[str, Sequence[float], Sequence[float]]
"""A hole as the scan needs it: id, collar and toe in the scan's frame (the rig's)."""


NEAR_COLLAR_M = 1.01
"""Every point :func:`rock_at_hole` can use lies within this of the collar (``|s|`` ≤ 2 windows
for the slope's patch, ρ ≤ its radius: √(1.0² + 0.1²) m): the scan is cut to those balls first
(a k-d tree), so a scan of millions of points costs per hole what its neighbourhood holds."""


def scanned_rock(points_m: np.ndarray, holes: Iterable[HoleAxis]) -> dict[str, RockAtHole | None]:
    """Each hole's rock from the scan (``None`` where it has too few points)."""
    from scipy.spatial import cKDTree

    tree = cKDTree(points_m)
    out: dict[str, RockAtHole | None] = {}
    for i, c, t in holes:
        collar, toe = np.asarray(c, dtype=np.float64), np.asarray(t, dtype=np.float64)
        if not _reachable(np.stack([collar, toe])).all():
            out[i] = None  # a hole no scan can reach (and no k-d tree can query)
            continue
        near = tree.query_ball_point(collar, NEAR_COLLAR_M)
        out[i] = rock_at_hole(points_m[np.asarray(near, dtype=np.intp)], collar, toe)
    return out


def scanned_fields(at: RockAtHole | None) -> dict[str, Any]:
    """The start command's fields of one hole (``wire.HoleIn``): both ``None`` without an
    estimate; a slope the plane fit could not give is ``None``; ``downslope`` where there is one."""
    if at is None:
        return {"rock_along_m": None, "slope_deg": None}
    slope = None if math.isnan(at.slope_deg) else round(at.slope_deg, 2)
    fields: dict[str, Any] = {"rock_along_m": round(at.rock_along_m, 4), "slope_deg": slope}
    if at.downslope is not None:
        fields["downslope"] = [round(v, 4) for v in at.downslope]
    return fields


def scan_fields(points_m: np.ndarray, holes: Iterable[HoleAxis]) -> dict[str, dict[str, Any]]:
    """Every hole's start-command fields from the scan: what a console sends with the holes."""
    return {i: scanned_fields(at) for i, at in scanned_rock(points_m, holes).items()}


def scan_refusal(
    rock_along_m: float | None, slope_deg: float | None, clearance_m: float, creep_zone_m: float
) -> str | None:
    """Why a controller refuses a hole's scanned values, or ``None``: a rock nearer than the
    approach clearance (the move would not clear it), or farther beyond the collar than the creep
    zone without a scan (the feed would run fast where it would have crept), or a slope not in
    0-90°. The controller's own check (``Sequencer.start``), and the console's at upload."""
    if rock_along_m is None and slope_deg is None:
        return None
    if rock_along_m is None or not -clearance_m <= rock_along_m <= creep_zone_m:
        return (
            f"the scanned rock is {rock_along_m} m from the planned collar along the hole's "
            f"axis; from -{clearance_m:.2f} m (the approach clearance) to +{creep_zone_m:.2f} m "
            "(the creep zone without a scan) expected: the scan or the plan is wrong"
        )
    if slope_deg is not None and not 0.0 <= slope_deg <= 90.0:
        return f"scanned slope {slope_deg}°; 0 to 90° expected"
    return None
