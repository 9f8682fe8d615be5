"""The parameters of the impedance law: its gains and its safety limits, validated values.

Both are frozen and validated when built, so the 1 kHz loop never checks them. Each also
carries its fields packed for the C law (:attr:`ImpedanceGains.packed`,
:attr:`SafetyLimits.packed`); :class:`LawParameters` joins the two into the one structure
``robot/_native.c`` reads (``law_params`` there), laid out as :data:`LAW_PARAMETERS`.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from telemap.robot.errors import RobotError
from telemap.robot.model import TORQUE_LIMITS_NM
from telemap.robot.types import N_JOINTS

__all__ = [
    "GAINS_LAYOUT",
    "LAW_PARAMETERS",
    "LIMITS_LAYOUT",
    "ImpedanceGains",
    "LawParameters",
    "SafetyLimits",
]

FloatArray = NDArray[np.float64]

#: :attr:`ImpedanceGains.packed`: 7 float64 in native byte order, in this order:
#: kp [N/m], kv [N s/m], kpr [N m/rad], kvr [N m s/rad], k_null [N m/rad],
#: d_null [N m s/rad], damping_lambda [-].
GAINS_LAYOUT = struct.Struct("=7d")
#: :attr:`SafetyLimits.packed`: 19 float64 in native byte order, in this order:
#: torque_rate_max_nm_per_s, ee_speed_max_mps, force_max_n, moment_max_nm,
#: brake_gain_n_per_mps, has_box (1.0: clamp x_d into the box, 0.0: no box),
#: workspace_min_m (3), workspace_max_m (3) (zeros without a box), torque_max_nm (7).
LIMITS_LAYOUT = struct.Struct("=6d3d3d7d")
#: The law's parameters as robot/_native.c reads them (``law_params``, 208 bytes): the
#: gains (:data:`GAINS_LAYOUT`) followed by the limits (:data:`LIMITS_LAYOUT`).
LAW_PARAMETERS = struct.Struct("=" + GAINS_LAYOUT.format[1:] + LIMITS_LAYOUT.format[1:])


def _positive(owner: str, name: str, value: float, *, allow_zero: bool = True) -> None:
    ok = math.isfinite(value) and (value >= 0 if allow_zero else value > 0)
    if not ok:
        bound = ">= 0" if allow_zero else "> 0"
        raise RobotError(f"{owner}.{name} must be finite and {bound}, got {value!r}")


@dataclass(frozen=True)
class ImpedanceGains:
    """Gains of eq. 2 (defaults are the paper's) and of the null-space posture task.

    Attributes:
        kp: Translational stiffness k_p [N/m].
        kv: Translational damping k_v [N s/m].
        kpr: Rotational stiffness k_pr [N m/rad].
        kvr: Rotational damping k_vr [N m s/rad].
        k_null: Posture stiffness in the null space [N m/rad].
        d_null: Posture damping in the null space [N m s/rad].
        damping_lambda: Damping λ of the pseudo-inverse used for the null-space projector
            (keeps it finite at singular poses) [-].
        packed: The gains as :data:`GAINS_LAYOUT` bytes (derived).
    """

    kp: float = 300.0
    kv: float = 10.0
    kpr: float = 15.0
    kvr: float = 2.0
    k_null: float = 10.0
    d_null: float = 1.0
    damping_lambda: float = 0.005
    packed: bytes = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        names = ("kp", "kv", "kpr", "kvr", "k_null", "d_null", "damping_lambda")
        for name in names:
            _positive("ImpedanceGains", name, float(getattr(self, name)))
        packed = GAINS_LAYOUT.pack(*(float(getattr(self, name)) for name in names))
        object.__setattr__(self, "packed", packed)


@dataclass(frozen=True)
class SafetyLimits:
    """Limits applied by the law (:mod:`telemap.robot.law`) and the controller.

    Attributes:
        torque_max_nm: Per-joint torque saturation |τ_i| <= τ_max,i [N m] (Panda: 87/12).
        torque_rate_max_nm_per_s: |τ_k - τ_{k-1}| / dt bound [N m/s] (Franka: 1 N m/ms).
        ee_speed_max_mps: TCP speed limit [m/s]; the law stops pushing along the motion
            from half this speed and brakes above 80 % of it; ẋ_d is clipped to it.
        force_max_n: Bound on the norm of the translational wrench f[:3] [N].
        moment_max_nm: Bound on the norm of the rotational wrench f[3:] [N m].
        workspace_min_m: Lower corner of the box the target position is clamped into [m]
            (workspace frame), or None for no box.
        workspace_max_m: Upper corner of that box [m], or None.
        brake_gain_n_per_mps: Braking force per [m/s] above 80 % of the speed limit.
        target_speed_max_mps: If set, the controller moves its internal target toward the
            requested one at most this fast (rate-limited engagement) [m/s].
        packed: The limits the law reads as :data:`LIMITS_LAYOUT` bytes (derived).
    """

    torque_max_nm: FloatArray = field(default_factory=lambda: TORQUE_LIMITS_NM.copy())
    torque_rate_max_nm_per_s: float = 1000.0
    ee_speed_max_mps: float = 1.0
    force_max_n: float = 50.0
    moment_max_nm: float = 10.0
    workspace_min_m: FloatArray | None = None
    workspace_max_m: FloatArray | None = None
    brake_gain_n_per_mps: float = 300.0
    target_speed_max_mps: float | None = None
    packed: bytes = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        o = "SafetyLimits"
        tmax = np.array(self.torque_max_nm, dtype=float)
        if tmax.shape != (N_JOINTS,) or not np.isfinite(tmax).all() or (tmax <= 0).any():
            raise RobotError(f"{o}.torque_max_nm must be 7 positive numbers, got {tmax.tolist()}")
        if (tmax > TORQUE_LIMITS_NM).any():
            raise RobotError(
                f"{o}.torque_max_nm {tmax.tolist()} exceeds the Panda's limits "
                f"{TORQUE_LIMITS_NM.tolist()} N m"
            )
        tmax.flags.writeable = False
        object.__setattr__(self, "torque_max_nm", tmax)
        for name in ("torque_rate_max_nm_per_s", "ee_speed_max_mps", "force_max_n"):
            _positive(o, name, float(getattr(self, name)), allow_zero=False)
        _positive(o, "moment_max_nm", float(self.moment_max_nm), allow_zero=False)
        _positive(o, "brake_gain_n_per_mps", float(self.brake_gain_n_per_mps))
        if self.target_speed_max_mps is not None:
            _positive(o, "target_speed_max_mps", float(self.target_speed_max_mps), allow_zero=False)
        if (self.workspace_min_m is None) != (self.workspace_max_m is None):
            raise RobotError(f"{o}: give both workspace_min_m and workspace_max_m, or neither")
        box = self.workspace_min_m is not None and self.workspace_max_m is not None
        lo, hi = np.zeros(3), np.zeros(3)
        if box:
            lo = np.array(self.workspace_min_m, dtype=float)
            hi = np.array(self.workspace_max_m, dtype=float)
            if (
                lo.shape != (3,)
                or hi.shape != (3,)
                or not (np.isfinite(lo).all() and np.isfinite(hi).all())
            ):
                raise RobotError(f"{o}: workspace corners must be 3 finite numbers each")
            if (lo >= hi).any():
                raise RobotError(
                    f"{o}: workspace_min_m {lo.tolist()} must be below workspace_max_m "
                    f"{hi.tolist()} on every axis"
                )
            lo.flags.writeable = False
            hi.flags.writeable = False
            object.__setattr__(self, "workspace_min_m", lo)
            object.__setattr__(self, "workspace_max_m", hi)
        packed = LIMITS_LAYOUT.pack(
            float(self.torque_rate_max_nm_per_s),
            float(self.ee_speed_max_mps),
            float(self.force_max_n),
            float(self.moment_max_nm),
            float(self.brake_gain_n_per_mps),
            1.0 if box else 0.0,
            *lo.tolist(),
            *hi.tolist(),
            *tmax.tolist(),
        )
        object.__setattr__(self, "packed", packed)


@dataclass(frozen=True)
class LawParameters:
    """The gains and limits the law runs with, and the one structure the C law reads.

    Built once when the gains or the limits are set (the controller keeps one per control
    mode), never per tick.

    Attributes:
        gains: The impedance gains.
        limits: The safety limits.
        packed: ``gains.packed + limits.packed``, laid out as :data:`LAW_PARAMETERS`
            (robot/_native.c's ``law_params``) (derived).
    """

    gains: ImpedanceGains
    limits: SafetyLimits
    packed: bytes = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not isinstance(self.gains, ImpedanceGains):
            raise RobotError(f"LawParameters.gains must be ImpedanceGains, got {self.gains!r}")
        if not isinstance(self.limits, SafetyLimits):
            raise RobotError(f"LawParameters.limits must be SafetyLimits, got {self.limits!r}")
        object.__setattr__(self, "packed", self.gains.packed + self.limits.packed)
