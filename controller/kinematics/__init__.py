"""Pure kinematics of a serial boom in Product-of-Exponentials form (paper sections 3–4)."""

# isort: off
from controller.kinematics import jitcache  # noqa: F401  (first: drops stale compiled code)
# isort: on

from controller.kinematics.chain import (
    fk,
    fk_and_jacobian,
    jacobian_space,
    link_poses,
    link_poses_many,
)
from controller.kinematics.ik import IKResult, IKSettings, StopRule, solve_ik, solve_ik_many
from controller.kinematics.se3 import adjoint, exp6, inv_se3, log6, skew

__all__ = [
    "IKResult",
    "IKSettings",
    "StopRule",
    "adjoint",
    "exp6",
    "fk",
    "fk_and_jacobian",
    "inv_se3",
    "jacobian_space",
    "link_poses",
    "link_poses_many",
    "log6",
    "skew",
    "solve_ik",
    "solve_ik_many",
]
