"""URDF of the boom, so the same rig opens in ROS tools (RViz, MoveIt, robot_state_publisher).

Every joint frame of the URDF sits at its home origin (``origin_m`` in the rig file, a point on the
joint's axis) with the rig frame's orientation, so a joint's URDF origin is the offset from the
previous joint's origin and its axis is the screw's ``ω`` (revolute) or ``v`` (prismatic). For a
revolute screw ``S = (ω, −ω × q)`` through ``q``, ``e^{[S]θ} = Trans(q) Rot(ω, θ) Trans(−q)``,
which is exactly what a URDF revolute joint at ``q`` does, so the URDF's forward kinematics equals
eq. 1. The end-effector F_fs is a fixed joint at ``M``; joint 7 (feeder telescope) follows it.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import numpy as np

from controller.rig_model import RigModel

BASE_LINK = "base_link"
TOOL_LINK = "feeder_slew_frame"
FEED_LINK = "feeder_front"


def _rpy(R: np.ndarray) -> tuple[float, float, float]:
    """URDF roll-pitch-yaw with ``R = Rz(yaw) Ry(pitch) Rx(roll)``."""
    pitch = math.atan2(-R[2, 0], math.hypot(R[0, 0], R[1, 0]))
    if math.hypot(R[0, 0], R[1, 0]) < 1e-12:
        return math.atan2(-R[1, 2], R[1, 1]), pitch, 0.0
    return math.atan2(R[2, 1], R[2, 2]), pitch, math.atan2(R[1, 0], R[0, 0])


def _fmt(v: tuple[float, ...] | np.ndarray) -> str:
    return " ".join(repr(float(x)) for x in v)


def _joint(
    robot: ET.Element,
    name: str,
    kind: str,
    parent: str,
    child: str,
    xyz: np.ndarray,
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> ET.Element:
    j = ET.SubElement(robot, "joint", name=name, type=kind)
    ET.SubElement(j, "parent", link=parent)
    ET.SubElement(j, "child", link=child)
    ET.SubElement(j, "origin", xyz=_fmt(xyz), rpy=_fmt(rpy))
    return j


def to_urdf(rig: RigModel) -> str:
    """The rig as URDF text; its forward kinematics equals :func:`controller.kinematics.fk`."""
    robot = ET.Element("robot", name=rig.name.lower().replace(" ", "_"))
    ET.SubElement(robot, "link", name=BASE_LINK)
    parent = BASE_LINK
    prev = np.zeros(3)
    for joint in rig.joints:
        link = f"{joint.name}_link"
        ET.SubElement(robot, "link", name=link)
        origin = np.array(joint.origin_m)
        j = _joint(robot, joint.name, joint.type, parent, link, origin - prev)
        axis = np.array(joint.screw[:3] if joint.type == "revolute" else joint.screw[3:])
        ET.SubElement(j, "axis", xyz=_fmt(axis))
        ET.SubElement(
            j,
            "limit",
            lower=repr(joint.min),
            upper=repr(joint.max),
            velocity=repr(joint.velocity_max),
            effort="0",
        )
        parent, prev = link, origin
    ET.SubElement(robot, "link", name=TOOL_LINK)
    _joint(
        robot,
        "feeder_slew_frame_fixed",
        "fixed",
        parent,
        TOOL_LINK,
        rig.M[:3, 3] - prev,
        _rpy(rig.M[:3, :3]),
    )
    tel = rig.feeder_telescope
    ET.SubElement(robot, "link", name=FEED_LINK)
    j = _joint(
        robot,
        tel.name,
        "prismatic",
        TOOL_LINK,
        FEED_LINK,
        np.array([rig.feeder.slew_to_front_m, 0.0, 0.0]),
    )
    ET.SubElement(j, "axis", xyz="1.0 0.0 0.0")
    ET.SubElement(
        j,
        "limit",
        lower=repr(tel.min),
        upper=repr(tel.max),
        velocity=repr(tel.velocity_max),
        effort="0",
    )
    ET.indent(robot)
    return '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding="unicode") + "\n"
