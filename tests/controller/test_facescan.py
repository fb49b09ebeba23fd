"""The face scan: where the rock is on each hole's axis (controller/facescan.py), from the
simulated scanner's file (sim/scan.py), and what the controller does with it."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controller.errors import JumboError, RoundError
from controller.facescan import load_scan, rock_at_hole, scanned_fields, scanned_rock
from controller.plans import load_plan
from controller.rig_model import load_rig
from controller.sequencer import HoleTarget, Sequencer
from sim.face import build_face
from sim.params import load_params
from sim.scan import face_scan, write_scan

ROOT = Path(__file__).resolve().parents[2]
COLLAR = np.array([11.0, 0.5, 2.0])
AXIS = np.array([1.0, 0.0, 0.0])


def _plane_points(
    offset_m: float, tilt_deg: float, azimuth_deg: float, noise_m: float, seed: int
) -> np.ndarray:
    """A rock plane crossing the axis ``offset_m`` beyond the collar, its normal tilted
    ``tilt_deg`` from the axis, sampled every 2.5 cm over 1.2 m × 1.2 m, with noise."""
    rng = np.random.default_rng(seed)
    t, a = math.radians(tilt_deg), math.radians(azimuth_deg)
    n = np.array([math.cos(t), math.sin(t) * math.cos(a), math.sin(t) * math.sin(a)])
    u = np.cross(n, [0.0, 0.0, 1.0]) if abs(n[2]) < 0.9 else np.cross(n, [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    g = np.arange(-0.6, 0.6, 0.025)
    uu, vv = np.meshgrid(g, g)
    p0 = COLLAR + offset_m * AXIS
    pts = p0 + uu.reshape(-1, 1) * u + vv.reshape(-1, 1) * v
    return pts + rng.normal(0.0, noise_m, pts.shape)


@settings(max_examples=60, deadline=None)
@given(
    offset=st.floats(-0.25, 0.25),
    tilt=st.floats(0.0, 40.0),
    azimuth=st.floats(0.0, 360.0),
    seed=st.integers(0, 2**16),
)
def test_the_rock_on_the_axis_and_its_slope_are_found_on_any_plane(
    offset: float, tilt: float, azimuth: float, seed: int
) -> None:
    pts = _plane_points(offset, tilt, azimuth, 0.005, seed)
    at = rock_at_hole(pts, COLLAR, COLLAR + 4.0 * AXIS)
    assert at is not None and at.points >= 6
    # never farther than the rock beyond the noise (the feed would run fast into it); nearer by
    # at most the footprint's spread on a tilted plane, 5 cm·tan(tilt), and twice the noise
    assert at.rock_along_m <= offset + 0.004
    assert at.rock_along_m >= offset - 0.010 - 0.05 * math.tan(math.radians(tilt))
    assert abs(at.slope_deg - tilt) < 4.0


@settings(max_examples=60, deadline=None)
@given(
    tilt=st.floats(8.0, 40.0),
    azimuth=st.floats(0.0, 360.0),
    seed=st.integers(0, 2**16),
)
def test_the_way_down_the_facet_is_found_on_any_tilted_plane(
    tilt: float, azimuth: float, seed: int
) -> None:
    """Across the axis, down the plane: where a front that slides on it goes. Its error is the
    normal's (under the 4° of the slope) seen across the axis: at most asin(sin 4° / sin tilt)."""
    pts = _plane_points(0.0, tilt, azimuth, 0.005, seed)
    at = rock_at_hole(pts, COLLAR, COLLAR + 4.0 * AXIS)
    assert at is not None and at.downslope is not None
    a = math.radians(azimuth)
    down = -np.array([0.0, math.cos(a), math.sin(a)])  # the plane's normal out of the rock, across
    got = np.array(at.downslope)
    assert abs(np.linalg.norm(got) - 1.0) < 1e-9 and abs(got @ AXIS) < 1e-9
    bound = math.degrees(
        math.asin(min(1.0, math.sin(math.radians(4.0)) / math.sin(math.radians(tilt))))
    )
    assert math.degrees(math.acos(min(1.0, float(got @ down)))) <= bound


def test_a_hole_outside_the_scan_has_no_estimate() -> None:
    pts = _plane_points(0.0, 0.0, 0.0, 0.005, 1) + np.array([0.0, 5.0, 0.0])  # 5 m aside
    assert rock_at_hole(pts, COLLAR, COLLAR + 4.0 * AXIS) is None


@pytest.mark.parametrize(
    "content, says",
    [
        (b"not a scan at all", "not a point cloud"),
        (b"ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\nproperty float y\n"
         b"property float z\nend_header\n", "it has none"),
        (b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n"
         b"property float z\nend_header\nnan 1 2\n", "1 of its 1 are not"),
    ],
)  # fmt: skip
def test_a_bad_scan_file_is_refused_with_its_name(
    tmp_path: Path, content: bytes, says: str
) -> None:
    path = tmp_path / "scan.ply"
    path.write_bytes(content)
    with pytest.raises(JumboError, match=says) as err:
        load_scan(path)
    assert str(path) in str(err.value)


def test_the_simulated_scan_puts_the_rock_where_the_simulators_rock_is(tmp_path: Path) -> None:
    """Through the file only: the controller's estimate of every Trælen hole on the rough face
    against the simulator's own rock (a ray along each hole's axis)."""
    plan = load_plan(ROOT / "plans" / "traelen.json")
    p = load_params()
    rock = build_face(plan.collars_m(), plan.toes_m(), "rough", p.face, 1)
    path = write_scan(
        tmp_path / "scan.ply",
        face_scan(rock, p.survey.scan_spacing_m, p.survey.scan_noise_sigma_m, 1),
    )
    along = scanned_rock(load_scan(path), [(h.id, h.collar, h.toe) for h in plan.holes])
    for h in plan.holes:
        c, t = np.array(h.collar), np.array(h.toe)
        a = (t - c) / np.linalg.norm(t - c)
        hit = rock.hit(c - a, a)
        assert hit is not None
        true_along = hit[0] - 1.0
        at = along[h.id]
        assert at is not None and -0.02 < at.rock_along_m - true_along < 0.005, (
            h.id,
            at,
            true_along,
        )
        assert 0.0 <= at.slope_deg < 60.0


@pytest.mark.parametrize(
    "along, slope",
    [(0.16, 10.0), (-0.31, 10.0), (math.nan, 10.0), (0.02, math.nan), (math.inf, 0.0), (None, 5.0)],
)
def test_the_controller_refuses_a_scan_it_cannot_trust_and_takes_nothing(
    along: float | None, slope: float
) -> None:
    """Nearer than the approach clearance (the move would not clear the rock), farther than the
    unscanned creep zone beyond the collar (the feed would run fast where it would creep), or
    not a number: the start is refused with the hole named, and nothing of the round is taken."""
    rig = load_rig()
    seq = Sequencer(rig)
    bad = HoleTarget("7", (11.0, 0.0, 2.0), (15.0, 0.0, 2.0), along, slope)
    with pytest.raises(RoundError, match=r"hole 7: "):
        seq.start("R1", [HoleTarget("1", (11.0, 1.0, 2.0), (15.0, 1.0, 2.0), 0.02, 3.0), bad])
    assert seq.round_id is None and seq.events == []
    seq.start("R1", [HoleTarget("1", (11.0, 1.0, 2.0), (15.0, 1.0, 2.0), 0.15, 3.0)])
    assert seq.round_id == "R1"


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    offset=st.floats(-0.5, 0.5),
    spread=st.floats(0.05, 3.0),
)
def test_the_cut_to_each_collars_neighbourhood_changes_no_estimate(
    seed: int, offset: float, spread: float
) -> None:
    """The k-d tree cut of the scan (a speed-up for scans of millions of points) gives every
    hole exactly what the whole cloud gives: no point it leaves out could have counted."""
    rng = np.random.default_rng(seed)
    pts = rng.normal(0.0, spread, (4000, 3)) + [11.0 + offset, 0.0, 2.0]
    holes = [
        (str(k), (11.0, float(y), 2.0), (15.0, float(y) + 0.2, 2.1))
        for k, y in enumerate(rng.uniform(-1.5, 1.5, 6))
    ]
    cut = scanned_rock(pts, holes)
    for hid, c, t in holes:
        whole = rock_at_hole(pts, np.array(c), np.array(t))
        if whole is None:
            assert cut[hid] is None
        else:
            got = cut[hid]
            assert got is not None and got.points == whole.points
            assert got.rock_along_m == pytest.approx(whole.rock_along_m, abs=1e-12)
            assert got.slope_deg == pytest.approx(whole.slope_deg, abs=1e-9, nan_ok=True)


@settings(max_examples=60, deadline=None)
@given(
    offset=st.floats(-0.25, 0.25),
    tilt=st.floats(0.0, 40.0),
    heading=st.floats(0.0, 180.0),
    seed=st.integers(0, 2**16),
)
def test_a_scanners_single_line_or_a_cloud_of_dust_gives_the_rock_but_no_slope(
    offset: float, tilt: float, heading: float, seed: int
) -> None:
    """Points that make no plane have no normal: a single line of a scanner across the hole
    (any heading, on a plane of any tilt), or dust spread as much along the axis as across.
    The rock's place still comes from them; the slope is unknown and there is no way down (the
    feed then creeps onto the rock, as on a steep facet; tests/controller/test_scan_trust.py)."""
    rng = np.random.default_rng(seed)
    h = math.radians(heading)
    line = np.array([0.0, math.cos(h), math.sin(h)])
    t = math.radians(tilt)
    rise = math.tan(t) * line[1]  # the plane z-tilted about the axis: s rises along the line
    u = np.arange(-0.3, 0.3, 0.01)[:, None]
    pts = COLLAR + (offset + rise * u) * AXIS + u * line + rng.normal(0.0, 0.002, (len(u), 3))
    at = rock_at_hole(pts, COLLAR, COLLAR + 4.0 * AXIS)
    assert at is not None
    # as on any plane: never more than 4 mm beyond the rock, nearer by the spread and noise
    assert offset - 0.010 - 0.05 * math.tan(t) <= at.rock_along_m <= offset + 0.004
    assert math.isnan(at.slope_deg) and at.downslope is None
    assert scanned_fields(at)["slope_deg"] is None and "downslope" not in scanned_fields(at)
    dust = COLLAR + offset * AXIS + rng.normal(0.0, 0.04, (400, 3))
    cloud = rock_at_hole(dust, COLLAR, COLLAR + 4.0 * AXIS)
    assert cloud is not None and math.isnan(cloud.slope_deg) and cloud.downslope is None
