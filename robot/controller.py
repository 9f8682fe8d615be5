"""The stateful impedance controller one site runs at 1 kHz around the law of eq. 1-2.

It owns the buffers, the torque-rate limiter's memory, the pose captured for HOLD, the
optional target slew limiter and one set of gains per control mode, and it records what
the sites log (coupling wrench, largest torque, torque rate, TCP speed).

Usage, every tick::

    ee = ctl.observe(backend.read())          # Cartesian state of the TCP
    tau = ctl.compute(target, ControlMode.TRACK)
    backend.write(tau)

Gains per mode are set once, at setup (``ctl.set_gains(ControlMode.HOLD, hold_gains)``);
the mode passed to :meth:`ImpedanceController.compute` selects them.
"""

from __future__ import annotations

import math
import operator
from typing import cast

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from telemap.robot.errors import RobotError
from telemap.robot.gains import ImpedanceGains, LawParameters, SafetyLimits
from telemap.robot.law import OUT_SIZE, impedance_law_into, limit_torque
from telemap.robot.model import PandaModel
from telemap.robot.target import CartesianTarget
from telemap.robot.types import (
    EE_SIZE,
    N_JOINTS,
    CartesianState,
    ControlMode,
    JointState,
)

__all__ = ["LIMITS", "ImpedanceController"]

FloatArray = NDArray[np.float64]
#: Modes that follow the target given to compute() (the others ignore it).
_FOLLOW_TARGET = (ControlMode.TRACK, ControlMode.BRAKE)
#: Modes that run the law (FREE sends g + c only); each has its own gains.
_LAW_MODES = (ControlMode.TRACK, ControlMode.BRAKE, ControlMode.HOLD)
LIMITS = ("workspace_box", "ee_speed", "force", "moment", "torque", "torque_rate", "target_slew")
"""The safety limits whose activations :attr:`ImpedanceController.limit_ticks` counts:
the target clamped into the workspace box, the TCP speed limit (the law cuts the force
along the motion from half the speed limit on), the force and moment bounds, a joint at
its torque saturation, the torque-rate limit, and the target slew limiter."""
_AT_LIMIT = 1.0 - 1e-9  # a value this close to its bound was limited


class ImpedanceController:
    """Cartesian impedance controller (paper eq. 1-2) with modes and safety limits.

    Args:
        model: The arm model (its base pose defines the workspace frame).
        gains: Impedance gains of every mode (paper defaults) until :meth:`set_gains`
            gives a mode its own.
        limits: Safety limits; the torque-rate limit uses ``dt_s``.
        dt_s: Control period [s].
        q_null: Posture for the null-space task [rad]; default: the first observed q.

    Attributes:
        last_tau: Torque commanded by the last :meth:`compute` [N m] (7,).
        last_wrench: Wrench f of eq. 2 used by the last compute [N, N m] (6,); f[:3] is the
            coupling force the operator feels on the local side.
        last_tau_rate_nm_per_s: max_i |τ_i - τ_prev,i| / dt of the last tick [N m/s].
        last_ee_speed_mps: TCP speed at the last observe [m/s].
        last_target_position_m: Target position actually used (clamped, slewed) [m] (3,).
        max_abs_tau_nm, max_tau_rate_nm_per_s, max_ee_speed_mps: Running maxima since
            construction or :meth:`reset_statistics`.
        limit_ticks: Per limit of :data:`LIMITS`, the ticks in which it acted (since
            construction or :meth:`reset_statistics`).
    """

    def __init__(
        self,
        model: PandaModel,
        gains: ImpedanceGains | None = None,
        limits: SafetyLimits | None = None,
        *,
        dt_s: float = 0.001,
        q_null: FloatArray | None = None,
    ) -> None:
        if not (math.isfinite(dt_s) and 0.0 < dt_s <= 0.1):
            raise RobotError(f"ImpedanceController: dt_s must be in (0, 0.1] s, got {dt_s!r}")
        self.model = model
        self.limits = limits if limits is not None else SafetyLimits()
        common = LawParameters(gains if gains is not None else ImpedanceGains(), self.limits)
        self._params = dict.fromkeys(_LAW_MODES, common)
        self.dt_s = float(dt_s)
        self._q = np.zeros(N_JOINTS)
        self._dq = np.zeros(N_JOINTS)
        self._q_null = np.zeros(N_JOINTS)
        self._q_null_set = False
        if q_null is not None:
            qn = np.array(q_null, dtype=float)
            if qn.shape != (N_JOINTS,) or not np.isfinite(qn).all():
                raise RobotError(f"ImpedanceController: q_null must be 7 finite numbers: {qn}")
            self._q_null[:] = qn
            self._q_null_set = True
        self._observed = False
        self._ee = np.zeros(EE_SIZE)  # packed TCP state of the last observe (robot.types)
        self._tau_prev = np.zeros(N_JOINTS)
        self._have_prev = False
        self._mode: ControlMode | None = None
        self._hold_position = np.zeros(3)
        self._hold_rotation = np.eye(3)
        self._slew_position = np.zeros(3)
        self._slew_valid = False
        self._zero3 = np.zeros(3)
        self._out = np.zeros(OUT_SIZE)  # what the law writes: τ, f, the target used
        self.last_tau = self._out[0:N_JOINTS]
        self.last_wrench = self._out[N_JOINTS:13]
        self.last_target_position_m = self._out[13:16]
        self.last_tau_rate_nm_per_s = 0.0
        self.last_ee_speed_mps = 0.0
        self.max_abs_tau_nm = 0.0
        self.max_tau_rate_nm_per_s = 0.0
        self.max_ee_speed_mps = 0.0
        self.limit_ticks = dict.fromkeys(LIMITS, 0)
        lim = self.limits
        self._force_at = (lim.force_max_n * _AT_LIMIT) ** 2
        self._moment_at = (lim.moment_max_nm * _AT_LIMIT) ** 2
        self._speed_at = 0.5 * lim.ee_speed_max_mps
        self._rate_at = lim.torque_rate_max_nm_per_s * _AT_LIMIT
        self._torque_at = [float(t) * _AT_LIMIT for t in np.asarray(lim.torque_max_nm)]
        self._torque_at_min = min(self._torque_at)
        self._has_box = lim.workspace_min_m is not None and lim.workspace_max_m is not None

    # -- gains ---------------------------------------------------------------------------
    @property
    def gains(self) -> ImpedanceGains:
        """The gains of TRACK (see :meth:`gains_for` for the other modes)."""
        return self._params[ControlMode.TRACK].gains

    def gains_for(self, mode: ControlMode) -> ImpedanceGains:
        """The gains ``mode`` runs with (TRACK, BRAKE or HOLD)."""
        return self._law_params(mode).gains

    def set_gains(self, mode: ControlMode, gains: ImpedanceGains) -> None:
        """Give ``mode`` (TRACK, BRAKE or HOLD) its own gains; a setup call, not per tick.

        Raises:
            RobotError: FREE (it runs no law) or a value that is not ImpedanceGains.
        """
        self._law_params(mode)
        self._params[mode] = LawParameters(gains, self.limits)

    def _law_params(self, mode: ControlMode) -> LawParameters:
        params = self._params.get(mode)
        if params is None:
            name = mode.name if isinstance(mode, ControlMode) else repr(mode)
            raise RobotError(
                f"ImpedanceController: {name} has no gains; the modes with gains are "
                f"{', '.join(m.name for m in _LAW_MODES)}"
            )
        return params

    # -- state ---------------------------------------------------------------------------
    def observe(self, state: JointState) -> CartesianState:
        """Run the model at the measured state; return the TCP state (workspace frame)."""
        q, dq = state.q, state.dq
        t = self.model.compute(q, dq)
        self._q, self._dq = q, dq
        if not self._q_null_set:
            self._q_null[:] = q
            self._q_null_set = True
        self._observed = True
        # Pinocchio gives the quaternion as (x, y, z, w); the state's is (w, x, y, z), w >= 0.
        x, y, z, qx, qy, qz, qw = pin.SE3ToXYZQUAT(t.pose).tolist()
        if qw < 0.0:
            qx, qy, qz, qw = -qx, -qy, -qz, -qw
        r0, r1, r2, _ = t.H.tolist()
        twist = t.twist.tolist()
        ee = CartesianState.from_packed(
            [x, y, z, *r0[:3], *r1[:3], *r2[:3], qw, qx, qy, qz, *twist], state.time_s
        )
        # the packed buffer the law reads (robot.types layout): from_packed made the views of it
        self._ee = cast(FloatArray, ee.position_m.base)
        vx, vy, vz = twist[:3]
        speed = math.sqrt(vx * vx + vy * vy + vz * vz)
        self.last_ee_speed_mps = speed
        if speed > self.max_ee_speed_mps:
            self.max_ee_speed_mps = speed
        return ee

    @property
    def mode(self) -> ControlMode | None:
        """Mode of the last :meth:`compute` (None before the first)."""
        return self._mode

    @property
    def hold_position_m(self) -> FloatArray:
        """TCP position HOLD keeps [m] (copy)."""
        return self._hold_position.copy()

    def hold_here(self) -> None:
        """Capture the current TCP pose as the HOLD pose (done on every entry into HOLD)."""
        self._require_observed()
        self._hold_position[:] = self.model.terms.position_m
        self._hold_rotation[:, :] = self.model.terms.rotation

    def set_posture(self, q_null: FloatArray) -> None:
        """Change the null-space posture [rad] (7,)."""
        qn = np.asarray(q_null, dtype=float)
        if qn.shape != (N_JOINTS,) or not np.isfinite(qn).all():
            raise RobotError(f"set_posture: q_null must be 7 finite numbers, got {qn.tolist()}")
        self._q_null[:] = qn
        self._q_null_set = True

    def reset(self) -> None:
        """Forget the torque history: the next command starts from g(q) + c (no jump)."""
        self._have_prev = False
        self._slew_valid = False
        self._mode = None

    def reset_statistics(self) -> None:
        """Zero the running maxima and the limit counts."""
        self.max_abs_tau_nm = 0.0
        self.max_tau_rate_nm_per_s = 0.0
        self.max_ee_speed_mps = 0.0
        self.limit_ticks = dict.fromkeys(LIMITS, 0)

    # -- control -------------------------------------------------------------------------
    def compute(self, target: CartesianTarget | None, mode: ControlMode) -> FloatArray:
        """Torques for this tick [N m] (7,), all safety limits applied.

        Args:
            target: The desired motion (needed in TRACK and BRAKE; ignored in HOLD, FREE).
            mode: TRACK, BRAKE (TRACK with the braking gains), HOLD (pose captured on
                entering HOLD) or FREE (g + c only); the mode's gains apply.

        Raises:
            RobotError: :meth:`observe` was not called, or TRACK/BRAKE without a target.
        """
        if not self._observed:
            self._require_observed()
        t = self.model.terms
        if not self._have_prev:
            # Start from the model's gravity/Coriolis torque so the arm does not drop.
            self._tau_prev[:] = np.clip(
                t.nle, -self.limits.torque_max_nm, self.limits.torque_max_nm
            )
            self._have_prev = True
        if mode is ControlMode.HOLD and self._mode is not ControlMode.HOLD:
            self.hold_here()
        if mode not in _FOLLOW_TARGET:
            self._slew_valid = False
        self._mode = mode

        if mode is ControlMode.FREE:
            limit_torque(t.nle, self._tau_prev, self.limits, self.dt_s, out=self.last_tau)
            self.last_wrench[:] = 0.0
            self.last_target_position_m[:] = t.position_m
            now = self.last_tau.tolist()
            prev = self._tau_prev.tolist()
            rate = max(abs(a - b) for a, b in zip(now, prev, strict=True)) / self.dt_s
            peak = max(map(abs, now))
        else:
            xd: FloatArray = self._hold_position
            vd: FloatArray = self._zero3
            Rd: FloatArray | None = self._hold_rotation
            wd: FloatArray = self._zero3
            if mode is not ControlMode.HOLD:
                if target is None:
                    raise RobotError(
                        f"ImpedanceController.compute: {mode.name} needs a CartesianTarget"
                    )
                xd = target.position_m
                vmax = self.limits.target_speed_max_mps
                if vmax is not None:
                    xd = self._slewed(xd, vmax)
                Rd = target.rotation
                if target.linear_velocity is not None:
                    vd = target.linear_velocity
                if target.angular_velocity is not None:
                    wd = target.angular_velocity
            rate, peak = impedance_law_into(
                self._params[mode], self._q, self._dq, self._ee, t.J, t.nle, xd, vd, Rd, wd,
                self._q_null, self._tau_prev, self.dt_s, self._out,
            )  # fmt: skip
            self._count_wrench_limits(xd)
        self._count_torque_limits(rate, peak)
        self.last_tau_rate_nm_per_s = rate
        if rate > self.max_tau_rate_nm_per_s:
            self.max_tau_rate_nm_per_s = rate
        if peak > self.max_abs_tau_nm:
            self.max_abs_tau_nm = peak
        self._tau_prev[:] = self.last_tau
        return self.last_tau.copy()

    def _count_wrench_limits(self, xd: FloatArray) -> None:
        """Count the Cartesian limits the law applied this tick (see :data:`LIMITS`)."""
        counts = self.limit_ticks
        fx, fy, fz, mx, my, mz = self.last_wrench.tolist()
        if fx * fx + fy * fy + fz * fz >= self._force_at:
            counts["force"] += 1
        if mx * mx + my * my + mz * mz >= self._moment_at:
            counts["moment"] += 1
        if self.last_ee_speed_mps > self._speed_at:
            counts["ee_speed"] += 1
        if self._has_box and self.last_target_position_m.tolist() != xd.tolist():
            counts["workspace_box"] += 1

    def _count_torque_limits(self, rate: float, peak: float) -> None:
        counts = self.limit_ticks
        if self._have_prev and rate >= self._rate_at:
            counts["torque_rate"] += 1
        # |τ_i| >= bound_i for some joint (maps, not a generator: half the cost per tick)
        if peak >= self._torque_at_min and any(
            map(operator.ge, map(abs, self.last_tau.tolist()), self._torque_at)
        ):
            counts["torque"] += 1

    def _slewed(self, requested_m: FloatArray, vmax: float) -> FloatArray:
        """Move the internal target toward ``requested_m`` at most ``vmax`` [m/s]."""
        if not self._slew_valid:
            self._slew_position[:] = self.model.terms.position_m
            self._slew_valid = True
        step = requested_m - self._slew_position
        n = math.sqrt(step.dot(step))  # the BLAS dot of ``@``, without matmul's dispatch
        max_step = vmax * self.dt_s
        if n > max_step:
            step *= max_step / n
            self.limit_ticks["target_slew"] += 1
        self._slew_position += step
        return self._slew_position

    def _require_observed(self) -> None:
        if not self._observed:
            raise RobotError("ImpedanceController: call observe(state) before compute()")
