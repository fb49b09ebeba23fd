"""From a hole's collar and toe to the pose the feeder slew frame must take, and a seed for IK.

Frames: all in the rig frame F_s (x forward, y left, z up), metres.

The hole fixes five degrees of freedom: a point (the collar) and a direction (the feed axis, the
x axis of F_fs). The sixth, roll about the hole axis, is free. **Roll rule: level feed.** The
feeder's y axis is kept horizontal (``ŷ = ẑ × x̂ / ‖ẑ × x̂‖``), so the rock drill rides on top of
the feed and the feed is never tilted sideways. This defines the target pose from the hole alone,
so the same hole always gives the same ``T_hole`` and the same joints whatever the seed or the
order of holes, and it is what an operator drilling by hand calls "not rolled". It asks almost
nothing of joint 4: the roll that ``θ4 = 0`` would leave is about ``sin θ6 · sin(θ2 + θ5)``, and on
the paper's 11 holes ``|θ4| ≤ 0.02 rad``. (controller/rigs/README.md: choosing the roll per move to save time saved
only 1–3 %, not worth a pose that depends on the previous hole.) A hole within 1° of vertical has
no horizontal direction to level against; it falls back to the rig's y axis.

Standoff: F_fs sits on the hole axis ``d`` behind the collar,
``p = collar − d x̂`` with ``d = slew_to_front + approach_clearance``; the feeder front then stops
``approach_clearance`` short of the collar, and the feeder telescope extends
``e = d − slew_to_front`` to touch it (paper Algorithm 1, "extend the feeder telescope").
"""

from __future__ import annotations

import math

import numpy as np

from controller.rig_model import RigModel

_VERTICAL_COS = math.cos(math.radians(1.0))


def hole_axes(collars_m: np.ndarray, toes_m: np.ndarray) -> np.ndarray:
    """Unit feed directions ``x̂ = (toe − collar)/‖toe − collar‖``, shape ``(k, 3)``.

    Callers validate holes first (no zero-length holes reach here).
    """
    d = np.asarray(toes_m, dtype=np.float64) - np.asarray(collars_m, dtype=np.float64)
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def feeder_poses(collars_m: np.ndarray, toes_m: np.ndarray, standoffs_m: np.ndarray) -> np.ndarray:
    """Target poses ``T_rig_fs`` for ``k`` holes under the level-feed roll rule, ``(k, 4, 4)``.

    ``x̂`` along the hole, ``ŷ = ẑ × x̂`` normalised (horizontal, to the left), ``ẑ' = x̂ × ŷ``
    (up-ish), origin ``collar − d x̂``.
    """
    collars = np.atleast_2d(np.asarray(collars_m, dtype=np.float64))
    x = hole_axes(collars, np.atleast_2d(toes_m))
    up = np.array([0.0, 0.0, 1.0])
    y = np.cross(up, x)
    n = np.linalg.norm(y, axis=1, keepdims=True)
    vertical = (np.abs(x[:, 2]) >= _VERTICAL_COS)[:, None]
    y = np.where(vertical, np.array([0.0, 1.0, 0.0]), y / np.where(n > 0, n, 1.0))
    # Re-orthogonalise after the vertical fallback (y ⟂ x exactly).
    y = y - np.sum(y * x, axis=1, keepdims=True) * x
    y /= np.linalg.norm(y, axis=1, keepdims=True)
    z = np.cross(x, y)
    k = collars.shape[0]
    T = np.zeros((k, 4, 4))
    T[:, :3, 0] = x
    T[:, :3, 1] = y
    T[:, :3, 2] = z
    T[:, :3, 3] = collars - np.asarray(standoffs_m, dtype=np.float64).reshape(k, 1) * x
    T[:, 3, 3] = 1.0
    return T


def _is_zeta_topology(rig: RigModel) -> bool:
    """Slew (z), lift (y), telescope (x), rotation (x), lift (y), slew (z): the paper's Table 1."""
    want = [
        ("revolute", 2),
        ("revolute", 1),
        ("prismatic", 3),
        ("revolute", 0),
        ("revolute", 1),
        ("revolute", 2),
    ]
    if len(rig.joints) != len(want):
        return False
    for j, (kind, axis) in zip(rig.joints, want, strict=True):
        s = np.abs(np.array(j.screw))
        if j.type != kind or s[axis] < 1.0 - 1e-9:
            return False
    return True


def seed_estimates(rig: RigModel, T_targets: np.ndarray) -> np.ndarray:
    """Analytic joint estimates for target poses ``T_rig_fs``, ``(k, 6)``; IK refines them.

    For the ZETA X topology (paper Table 1), holding ``θ4 = 0``:

    1. wrist point ``W = p − R Rz(θ6)ᵀ (o6 − o5) − R (M_p − o6)`` (joint 5's axis point; ``o5``,
       ``o6`` the home positions of joints 5 and 6), with ``θ6 = 0`` on the first of two passes;
    2. ``θ1`` = bearing of ``W`` about joint 1's axis minus that of ``o5`` at home;
    3. in the slewed vertical plane, the boom from joint 2's pivot to ``W``:
       ``θ2 = atan2(h_z, h_x) − atan2(W_z, W_x)`` (``θ2 > 0`` lowers) and
       ``θ3 = √(‖W‖² − h_z²) − h_x`` with ``h`` the home pivot-to-tip vector;
    4. with ``R = Rz(θ1) Ry(θ2 + θ5) Rz(θ6)``, ``u = Rz(−θ1) x̂ = (cβ c6, s6, −sβ c6)`` gives
       ``θ6 = asin u_y``, ``θ2 + θ5 = atan2(−u_z, u_x)``.

    Any other topology gets the middle of each joint's range.
    """
    T = np.asarray(T_targets, dtype=np.float64).reshape(-1, 4, 4)
    k = T.shape[0]
    if not _is_zeta_topology(rig):
        return np.tile((rig.q_min + rig.q_max) / 2.0, (k, 1))
    o = rig.origins_s
    o1, o2, o5, o6 = o[0], o[1], o[4], o[5]
    M_p = rig.M[:3, 3]
    R = T[:, :3, :3]
    x = T[:, :3, 0]
    bearing_home = math.atan2(o5[1] - o1[1], o5[0] - o1[0])
    hx, hz = o5[0] - o2[0], o5[2] - o2[2]
    th6 = np.zeros(k)
    for _ in range(2):
        # p = W + R Rz(θ6)ᵀ (o6 − o5) + R (M_p − o6): the second pass uses the first pass's θ6.
        c6, s6 = np.cos(th6), np.sin(th6)
        d56 = o6 - o5
        local = np.stack(
            [c6 * d56[0] + s6 * d56[1], -s6 * d56[0] + c6 * d56[1], np.full(k, d56[2])], axis=1
        )
        W = T[:, :3, 3] - np.einsum("kij,kj->ki", R, local) - R @ (M_p - o6)
        th1 = np.arctan2(W[:, 1] - o1[1], W[:, 0] - o1[0]) - bearing_home
        c1, s1 = np.cos(th1), np.sin(th1)
        # Undo the slew about joint 1's axis to work in the home vertical plane.
        rel = W[:, :2] - o1[:2]
        wx = c1 * rel[:, 0] + s1 * rel[:, 1] + o1[0]
        dx = wx - o2[0]
        dz = W[:, 2] - o2[2]
        th2 = math.atan2(hz, hx) - np.arctan2(dz, dx)
        th3 = np.sqrt(np.maximum(dx * dx + dz * dz - hz * hz, 0.0)) - hx
        ux = c1 * x[:, 0] + s1 * x[:, 1]
        uy = -s1 * x[:, 0] + c1 * x[:, 1]
        uz = x[:, 2]
        th6 = np.arcsin(np.clip(uy, -1.0, 1.0))
        beta = np.arctan2(-uz, ux)
        th5 = beta - th2
    return np.stack([th1, th2, th3, np.zeros(k), th5, th6], axis=1)
