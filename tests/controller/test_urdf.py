"""The URDF export, loaded by an independent URDF library, has our forward kinematics to 1e-9."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yourdfpy
from hypothesis import given, settings
from hypothesis import strategies as st

from controller.kinematics import fk, link_poses
from controller.rig_model import DEFAULT_RIG_PATH, RigModel, load_rig, parse_rig
from controller.urdf import TOOL_LINK, to_urdf

RIG = load_rig()
ON_AXIS = parse_rig(
    DEFAULT_RIG_PATH.read_text().replace(
        "position_m = [5.63, 0.82, 2.28]", "position_m = [5.629, 0.823, 2.28]"
    )
)


def _load(rig: RigModel, tmp: Path) -> yourdfpy.URDF:
    path = tmp / "rig.urdf"
    path.write_text(to_urdf(rig))
    return yourdfpy.URDF.load(str(path), load_meshes=False)


def test_urdf_has_the_joints_and_limits(tmp_path: Path) -> None:
    u = _load(RIG, tmp_path)
    assert u.actuated_joint_names == [*RIG.joint_names, "feeder_telescope"]
    lift = u.joint_map["boom_lift"]
    assert lift.type == "revolute" and lift.limit.lower == -0.70 and lift.limit.upper == 0.60
    assert u.joint_map["boom_telescope"].type == "prismatic"


@settings(max_examples=60)
@given(
    st.tuples(*[st.floats(j.min, j.max) for j in RIG.joints]).map(np.array),
    st.floats(0.0, 1.6),
    st.booleans(),
)
def test_urdf_forward_kinematics_equals_ours(q: np.ndarray, q7: float, on_axis: bool) -> None:
    # yourdfpy drops rotations below about 1e-8 rad (an error of θ itself); stay out of that band.
    q = np.where(np.abs(q) < 1e-5, 0.0, q)
    rig = ON_AXIS if on_axis else RIG
    u = _URDFS[on_axis]
    u.update_cfg(np.r_[q, q7])
    ours = fk(rig.screws_s, rig.M, q)
    assert np.abs(u.get_transform(TOOL_LINK, "base_link") - ours).max() < 1e-9
    poses = link_poses(rig.screws_s, rig.M, q, rig.origins_s)
    for i, name in enumerate(rig.joint_names):
        assert np.abs(u.get_transform(f"{name}_link", "base_link") - poses[i + 1]).max() < 1e-9
    front = u.get_transform("feeder_front", "base_link")
    assert np.allclose(
        front[:3, 3], ours[:3, 3] + (rig.feeder.slew_to_front_m + q7) * ours[:3, 0], atol=1e-9
    )


_URDFS: dict[bool, yourdfpy.URDF] = {}


def setup_module() -> None:
    import tempfile

    for on_axis, rig in ((False, RIG), (True, ON_AXIS)):
        with tempfile.TemporaryDirectory() as d:
            _URDFS[on_axis] = _load(rig, Path(d))
