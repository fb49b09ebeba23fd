"""Where the rock is along each hole's axis, from a scan of the face (a point cloud, rig frame).

For a hole from collar ``c`` to toe ``t``, axis ``a = (t − c)/|t − c|``, each scanned point
``p`` has an along-axis coordinate ``s = (p − c)·a`` and a distance from the axis
``ρ = |(p − c) − s a|``. The points within ``radius_m`` of the axis and ``window_m`` of the
collar are the rock about the axis. The front meets the rock on the axis (its spike), so the
rock there is the plane fitted to those points along the axis, where it crosses it, less a
margin (``rock_along_m``: + beyond the planned collar, into the rock)::

    s = s0 + g·w          least squares, w = (p − c) − s a (each point's place across the axis)
    rock_along = min(clip(s0, min s, max s), median s + MEDIAN_CAP_M) − NEAR_MARGIN_M

fitted again after each trim of the points beyond it by more than three robust σ (returns from
a crack or a socket; points in front, dust or a knob, are kept, as they only bring it nearer),
and the points' median where they span no plane. The margin leans the estimate near, as an
estimate too near only makes the feed creep sooner. The local slope is the angle
between the axis and the normal of the plane fitted (least squares, SVD) to the points within
``slope_radius_m``; its way down, across the axis, is where a front that slides on its touch
goes (the rock pushes it along its normal ``n``, turned towards the rig)::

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
NEAR_MARGIN_M = 0.003
"""How much nearer than the plane on the axis the rock is taken. Against the simulator's rock
(Trælen rough, seeds 1-40, 278 holes with an estimate) the estimate is 3.3 mm near on the
mean and 2 holes' rock (0.7 %) is more than 4 mm nearer than it says, the worst 8.7 mm. The
20th percentile of the same points, the estimate before, had the same tail (2 holes, 8.6 mm)
but leaned 5.6 mm near on the mean (6.4 mm on the steep facets, where the feed creeps): its
footprint's near side, not the axis. With one or two stray returns 10 cm beyond the rock at
every hole the tail is the same; with three, 5 cm beyond, 11 holes more than 4 mm and the
worst 14.9 mm (the percentile: 5, 8.6 mm)."""
TRIM_PASSES = 3
"""Fits of the plane, each after trimming the points beyond the last one."""
TRIM_SIGMAS = 3.0
"""A point beyond the plane by more than this many robust σ (``MAD_TO_SIGMA`` × the median
absolute residual, at least ``TRIM_FLOOR_M``) is left out: a return from a crack or a socket.
Points in front of it (dust, a knob) are kept, as they only bring the estimate nearer."""
MAD_TO_SIGMA = 1.4826
TRIM_FLOOR_M = 0.003
MEDIAN_CAP_M = 0.003
"""Never beyond the points' median by more than this: where the trimming keeps bad points, the
median still holds while fewer than half of them are bad."""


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


MAX_COORDINATE_M = 1.0e5
"""A scan's coordinates are metres of a site: beyond 100 km from its origin a point is no
face's (and squared, as distances are, it would overflow a float)."""


def within_reach(points_m: np.ndarray, source: str) -> np.ndarray:
    """``points_m`` when every point is finite and within :data:`MAX_COORDINATE_M` of the
    origin in each coordinate; :class:`JumboError` naming ``source`` and how many are not."""
    bad = int((~(np.abs(points_m) <= MAX_COORDINATE_M).all(axis=1)).sum())
    if bad:
        raise JumboError(
            f"{source}: a face scan needs finite x, y, z points within "
            f"{MAX_COORDINATE_M:.0f} m of its origin; {bad} of its {len(points_m)} are not"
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
    along = _on_axis(points_m[near], s[near], c, a) - NEAR_MARGIN_M
    patch = points_m[(rho <= slope_radius_m) & (np.abs(s - along) <= window_m)]
    slope = math.nan
    down: tuple[float, float, float] | None = None
    if len(patch) >= MIN_POINTS:
        centred = patch - patch.mean(axis=0)
        normal = np.linalg.svd(centred, full_matrices=False)[2][-1]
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


def _on_axis(points_m: np.ndarray, s: np.ndarray, c: np.ndarray, a: np.ndarray) -> float:
    """The rock's place on the axis (equation above): ``s0`` of the plane ``s = s0 + g·w``
    fitted along the axis to the points left after those beyond it are trimmed, within their
    ``s``, and never beyond the median of all of them by more than ``MEDIAN_CAP_M``."""
    w = (points_m - c) - s[:, None] * a  # each point's place across the axis
    basis = np.linalg.svd(w - w.mean(axis=0), full_matrices=False)[2][:2]
    X = np.column_stack([np.ones(len(s)), w @ basis.T])
    median = float(np.median(s))
    on_axis, r, keep = median, s - median, np.ones(len(s), dtype=bool)  # from the median, level
    for _ in range(TRIM_PASSES):
        r0 = float(np.median(r[keep]))
        sigma = max(MAD_TO_SIGMA * float(np.median(np.abs(r[keep] - r0))), TRIM_FLOOR_M)
        kept = r <= r0 + TRIM_SIGMAS * sigma  # only beyond: a crack's or a socket's return
        if int(kept.sum()) < MIN_POINTS:
            break
        keep = kept
        coef, _res, rank, _sv = np.linalg.lstsq(X[keep], s[keep], rcond=None)
        if rank < 3:  # the points on a line across the axis, or on one spot: no plane
            on_axis = float(np.median(s[keep]))
            break
        on_axis = float(np.clip(coef[0], s[keep].min(), s[keep].max()))
        r = s - X @ coef
    return min(on_axis, median + MEDIAN_CAP_M)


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
        near = tree.query_ball_point(np.asarray(c, dtype=np.float64), NEAR_COLLAR_M)
        out[i] = rock_at_hole(points_m[np.asarray(near, dtype=np.intp)], np.array(c), np.array(t))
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
