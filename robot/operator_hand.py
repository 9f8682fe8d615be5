"""The virtual operator's arm: its parameters and the wrench its hand puts on the TCP.

The hand is a spring-damper (a human arm's stiffness) between the TCP and the plan's
reference, clipped to what a person comfortably exerts:

    f_hand = K_h (p_plan(t) − x) + D_h (ṗ_plan(t) − ẋ),
    m_hand = K_hr log(R_plan(t) Rᵀ) + D_hr (ω_plan(t) − ω),

with R_plan = Rz(yaw_plan) R_ref and ω_plan = (0, 0, yaw rate). The plan itself is made
by :mod:`telemap.robot.operator_plan` and followed by
:class:`telemap.robot.operator.VirtualOperator`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from telemap.robot.errors import RobotError
from telemap.robot.types import CartesianState

__all__ = ["HandParameters", "hand_wrench"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class HandParameters:
    """The operator's arm and habits.

    Attributes:
        stiffness_npm: Hand stiffness K_h [N/m].
        damping_nspm: Hand damping D_h [N s/m].
        rot_stiffness_nmprad: Rotational stiffness K_hr [N m/rad].
        rot_damping_nmsprad: Rotational damping D_hr [N m s/rad].
        force_max_n: Largest hand force [N].
        moment_max_nm: Largest hand torque [N m].
        reaction_s: Mean reaction time before each movement [s].
        speed_variability: Relative standard deviation of movement durations [-].
        aim_error_m: Standard deviation of the aim per axis [m].
        hover_m: Height above objects for approaching and carrying [m].
        settle_tolerance_m: The hand waits until the arm is this close to the point [m].
        settle_timeout_s: ... or this long [s].
        comfort_radius_m: (min, max) comfortable distance of the hand from the robot base [m].
        comfort_margin_m: How far beyond the local objects' horizontal extent the hand still
            works comfortably [m] (the local workspace is laid out for the person: its task
            is within reach, a little more is, further needs a clutch; direct mapping).
        view_tolerance_m: With the direct mapping, a move is done when the remote end
            effector seen through the delayed view is this close to its aim [m] (before a
            grip: ``settle_tolerance_m``, and still).
        view_still_mps: ... and "still" is slower than this, as seen [m/s].
        max_corrections: Corrections per move after which the hand accepts what it sees.
    """

    stiffness_npm: float = 400.0
    damping_nspm: float = 30.0
    rot_stiffness_nmprad: float = 12.0
    rot_damping_nmsprad: float = 0.6
    force_max_n: float = 40.0
    moment_max_nm: float = 5.0
    reaction_s: float = 0.25
    speed_variability: float = 0.1
    aim_error_m: float = 0.0015
    hover_m: float = 0.08
    settle_tolerance_m: float = 0.006
    settle_timeout_s: float = 2.5
    comfort_radius_m: tuple[float, float] = (0.3, 0.78)
    comfort_margin_m: float = 0.03
    view_tolerance_m: float = 0.02
    view_still_mps: float = 0.03
    max_corrections: int = 4

    def __post_init__(self) -> None:
        for name in (
            "stiffness_npm",
            "damping_nspm",
            "rot_stiffness_nmprad",
            "rot_damping_nmsprad",
            "force_max_n",
            "moment_max_nm",
            "reaction_s",
            "speed_variability",
            "aim_error_m",
            "hover_m",
            "settle_tolerance_m",
            "settle_timeout_s",
            "comfort_margin_m",
            "view_tolerance_m",
            "view_still_mps",
            "max_corrections",
        ):
            v = float(getattr(self, name))
            if not (math.isfinite(v) and v >= 0):
                raise RobotError(f"HandParameters.{name} must be finite and >= 0, got {v!r}")
        lo, hi = self.comfort_radius_m
        if not 0 <= lo < hi:
            raise RobotError(f"HandParameters.comfort_radius_m must be 0 <= min < max: {lo, hi}")


def hand_wrench(
    hand: HandParameters,
    plan_p: FloatArray,
    plan_v: FloatArray,
    plan_yaw: float,
    plan_yaw_rate: float,
    R_ref: FloatArray,
    ee: CartesianState,
) -> FloatArray:
    """The hand's pull on the TCP [N, N m] (6,): a spring-damper to the plan, bounded.

    Scalar maths (a handful of numpy calls on 3-vectors would cost more at 1 kHz).

    Args:
        hand: The operator's parameters.
        plan_p: Planned TCP position [m] (3,).
        plan_v: Planned TCP velocity [m/s] (3,).
        plan_yaw: Planned hand rotation about the vertical from ``R_ref`` [rad].
        plan_yaw_rate: Its rate [rad/s].
        R_ref: The TCP orientation the plan's rotations start from (3x3).
        ee: The measured TCP state.
    """
    k, d = hand.stiffness_npm, hand.damping_nspm
    (px, py, pz), (vx, vy, vz) = plan_p.tolist(), plan_v.tolist()
    (x, y, z), (u, v, w) = ee.position_m.tolist(), ee.linear_velocity.tolist()
    fx, fy, fz = (
        k * (px - x) + d * (vx - u),
        k * (py - y) + d * (vy - v),
        k * (pz - z) + d * (vz - w),
    )
    n = math.sqrt(fx * fx + fy * fy + fz * fz)
    s = hand.force_max_n / n if n > hand.force_max_n else 1.0
    # R_plan Rᵀ with R_plan = Rz(yaw) R_ref: rotate the rows of E = R_ref Rᵀ about z.
    a, b, c3 = R_ref.dot(ee.rotation.T).tolist()  # (the BLAS product of ``@``, dispatched faster)
    cy, sy = math.cos(plan_yaw), math.sin(plan_yaw)
    rows = [
        [cy * a[0] - sy * b[0], cy * a[1] - sy * b[1], cy * a[2] - sy * b[2]],
        [sy * a[0] + cy * b[0], sy * a[1] + cy * b[1], sy * a[2] + cy * b[2]],
        c3,
    ]
    ex, ey, ez = pin.log3(np.array(rows)).tolist()
    kr, dr = hand.rot_stiffness_nmprad, hand.rot_damping_nmsprad
    ox, oy, oz = ee.angular_velocity.tolist()
    mx, my = kr * ex - dr * ox, kr * ey - dr * oy
    mz = kr * ez + dr * (plan_yaw_rate - oz)
    n = math.sqrt(mx * mx + my * my + mz * mz)
    r = hand.moment_max_nm / n if n > hand.moment_max_nm else 1.0
    return np.array([fx * s, fy * s, fz * s, mx * r, my * r, mz * r])
