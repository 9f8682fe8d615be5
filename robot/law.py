"""The Cartesian impedance law of paper eq. 1-2, as a pure function, with its safety limits.

Nothing here touches a simulator or a robot: the caller passes the model terms (from
:meth:`telemap.robot.model.PandaModel.compute` or a real robot's library) and gets torques back.

:func:`impedance_law_python` is the reference implementation, written out in numpy and
scalar Python. :func:`impedance_law` runs the same arithmetic in C (:mod:`telemap.robot.native`)
when the extension is built: some thirty small numpy operations cost about a microsecond
each in CPython, too much for a 1 kHz tick on a slow machine, while the C port costs two.
Both give the same torques to rounding (``tests/test_robot_native.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from telemap.robot import native
from telemap.robot.errors import RobotError
from telemap.robot.model import TORQUE_LIMITS_NM
from telemap.robot.rotations import log_so3_tuple
from telemap.robot.types import N_JOINTS

__all__ = [
    "ImpedanceGains",
    "SafetyLimits",
    "impedance_law",
    "impedance_law_python",
    "limit_torque",
]

FloatArray = NDArray[np.float64]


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
    """

    kp: float = 300.0
    kv: float = 10.0
    kpr: float = 15.0
    kvr: float = 2.0
    k_null: float = 10.0
    d_null: float = 1.0
    damping_lambda: float = 0.005
    packed: FloatArray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        names = ("kp", "kv", "kpr", "kvr", "k_null", "d_null", "damping_lambda")
        for name in names:
            _positive("ImpedanceGains", name, float(getattr(self, name)))
        # The gains in the order robot/_native.c reads them (read-only).
        packed = np.array([float(getattr(self, name)) for name in names])
        packed.flags.writeable = False
        object.__setattr__(self, "packed", packed)


@dataclass(frozen=True)
class SafetyLimits:
    """Limits applied by :func:`impedance_law` and :class:`telemap.robot.ImpedanceController`.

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
    packed: FloatArray = field(init=False, repr=False, compare=False)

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
        if self.workspace_min_m is not None and self.workspace_max_m is not None:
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
        # The limits in the order robot/_native.c reads them (read-only).
        box = self.workspace_min_m is not None and self.workspace_max_m is not None
        packed = np.concatenate(
            (
                [
                    self.torque_rate_max_nm_per_s,
                    self.ee_speed_max_mps,
                    self.force_max_n,
                    self.moment_max_nm,
                    self.brake_gain_n_per_mps,
                    1.0 if box else 0.0,
                ],
                self.workspace_min_m if self.workspace_min_m is not None else np.zeros(3),
                self.workspace_max_m if self.workspace_max_m is not None else np.zeros(3),
                tmax,
            )
        ).astype(np.float64)
        packed.flags.writeable = False
        object.__setattr__(self, "packed", packed)


def limit_torque(
    tau: FloatArray,
    tau_prev: FloatArray | None,
    limits: SafetyLimits,
    dt_s: float,
    out: FloatArray | None = None,
) -> FloatArray:
    """Rate-limit ``tau`` around ``tau_prev`` by ``torque_rate_max · dt``, then saturate.

    Saturation always wins. If ``tau_prev`` is within the saturation bounds, the result
    satisfies both limits (clipping toward a box that contains ``tau_prev`` never lengthens
    the step).

    Returns:
        The limited torque [N m] (7,), ``out`` if given.
    """
    tmax = limits.torque_max_nm
    out = np.empty(N_JOINTS) if out is None else out
    if tau_prev is None:
        out[:] = tau
    else:
        st = limits.torque_rate_max_nm_per_s * dt_s
        np.minimum(tau, tau_prev + st, out=out)
        np.maximum(out, tau_prev - st, out=out)
    np.minimum(out, tmax, out=out)
    np.maximum(out, -tmax, out=out)
    return out


def _scale(x: float, y: float, z: float, bound: float) -> float:
    """Factor that brings the norm of (x, y, z) down to ``bound`` (1 if already within)."""
    n = math.sqrt(x * x + y * y + z * z)
    return bound / n if n > bound else 1.0


_LAMBDA2_EYE: dict[float, FloatArray] = {}


def _lambda2_eye(lam: float) -> FloatArray:
    """λ² I (6x6), cached per λ (read-only)."""
    m = _LAMBDA2_EYE.get(lam)
    if m is None:
        m = (lam * lam) * np.eye(6)
        m.flags.writeable = False
        _LAMBDA2_EYE[lam] = m
    return m


def _solve(A: FloatArray, b: FloatArray) -> FloatArray:
    """Solve A x = b for a small SPD A (the gufunc directly: ``np.linalg.solve`` costs 4x)."""
    if _SOLVE1 is not None:
        x: FloatArray = _SOLVE1(A, b, signature="dd->d")
        return x
    return np.asarray(np.linalg.solve(A, b), dtype=np.float64)


_EXT = native.ext

try:  # numpy >= 1.8 keeps the LAPACK gufunc here; fall back to the public API otherwise.
    from numpy.linalg import _umath_linalg

    _SOLVE1: Any = getattr(_umath_linalg, "solve1", None)
except ImportError:  # pragma: no cover - depends on the numpy build
    _SOLVE1 = None


def impedance_law(
    q: FloatArray,
    dq: FloatArray,
    position_m: FloatArray,
    rotation: FloatArray,
    J: FloatArray,
    g: FloatArray,
    c: FloatArray,
    target_position_m: FloatArray,
    target_linear_velocity: FloatArray,
    target_rotation: FloatArray | None,
    target_angular_velocity: FloatArray,
    gains: ImpedanceGains,
    limits: SafetyLimits,
    *,
    q_null: FloatArray,
    tau_prev: FloatArray | None = None,
    dt_s: float = 0.001,
    mass_matrix: FloatArray | None = None,
    ddq_ff: FloatArray | None = None,
    twist: FloatArray | None = None,
    out_tau: FloatArray | None = None,
    out_wrench: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray]:
    r"""Joint torques of the Cartesian impedance controller (paper eq. 1-2) with limits.

    .. math::

        \tau = J(q)^T f + g(q) + c(q,\dot q) + M(q)\ddot q_{ff}
               + (I - J^T J^{+T})\,(k_{null}(q_{null} - q) - d_{null}\dot q)        (1)

        f = \begin{bmatrix} k_p (x_d - x) + k_v (\dot x_d - \dot x) \\
                            k_{pr} \log(R_d R^T) + k_{vr} (\omega_d - \omega) \end{bmatrix}  (2)

    with :math:`[\dot x; \omega] = J \dot q`, :math:`\log(R_d R^T)` the rotation vector of
    the orientation error (world frame), and :math:`J^{+} = J^T (J J^T + λ^2 I)^{-1}` the
    damped pseudo-inverse. The paper writes :math:`M(q)\ddot q` in eq. 1; no acceleration
    reference is exchanged between the sites, so :math:`\ddot q_{ff}` is zero unless given.

    Safety limits, in order: x_d clamped into the workspace box; ẋ_d clipped to the speed
    limit; the spring term k_p(x_d - x) and the total f[:3] clipped to ``force_max_n``; the
    component of f[:3] that accelerates along ẋ faded out between 50 % and 80 % of
    ``ee_speed_max_mps`` and a brake −b (‖ẋ‖ − 0.8 v_max) ẋ/‖ẋ‖ added above; f[3:] clipped
    to ``moment_max_nm``; τ rate-limited around ``tau_prev`` and saturated at
    ``torque_max_nm`` (:func:`limit_torque`). Singular poses give finite torques (Jᵀ f is
    always finite, the projector uses a damped inverse, log is robust near 0 and π).

    Args:
        q: Joint positions [rad] (7,).
        dq: Joint velocities [rad/s] (7,).
        position_m: TCP position x [m] (3,).
        rotation: Hand orientation R (3x3).
        J: World-aligned TCP Jacobian (6x7), rows [linear; angular].
        g: Gravity torque g(q) [N m] (7,).
        c: Coriolis/centrifugal torque c(q, q̇) [N m] (7,).
        target_position_m: x_d [m] (3,).
        target_linear_velocity: ẋ_d [m/s] (3,).
        target_rotation: R_d (3x3), or None for a free orientation (no k_pr term).
        target_angular_velocity: ω_d [rad/s] (3,).
        gains: k_p, k_v, k_pr, k_vr and the null-space gains.
        limits: The safety limits.
        q_null: Posture the null-space task pulls toward [rad] (7,).
        tau_prev: Torque commanded on the previous tick [N m], for the rate limit (None:
            no rate limit on this call).
        dt_s: Control period [s].
        mass_matrix: M(q) [kg m²], needed only with ``ddq_ff``.
        ddq_ff: Feed-forward joint acceleration q̈_ff [rad/s²] or None.
        twist: J q̇ if the caller has it already (saves a product), else None.
        out_tau: Optional (7,) buffer for τ.
        out_wrench: Optional (6,) buffer for f (after the wrench limits).

    Returns:
        (τ [N m] (7,), f [N, N m] (6,)), the given buffers if any.
    """
    if _EXT is None or ddq_ff is not None:
        return impedance_law_python(
            q, dq, position_m, rotation, J, g, c,
            target_position_m, target_linear_velocity, target_rotation, target_angular_velocity,
            gains, limits, q_null=q_null, tau_prev=tau_prev, dt_s=dt_s,
            mass_matrix=mass_matrix, ddq_ff=ddq_ff, twist=twist,
            out_tau=out_tau, out_wrench=out_wrench,
        )  # fmt: skip
    tau = np.empty(N_JOINTS) if out_tau is None else out_tau
    f = np.empty(6) if out_wrench is None else out_wrench
    ee = np.zeros(22)  # the packed TCP state of robot.types (the quaternion is not read)
    ee[0:3] = position_m
    ee[3:12] = rotation.reshape(9)
    ee[16:22] = J @ dq if twist is None else twist
    _EXT.impedance(
        q, dq, ee, J, g + c,
        target_position_m, target_linear_velocity, target_rotation, target_angular_velocity,
        q_null, tau_prev, dt_s, gains.packed, limits.packed, tau, f, None,
    )  # fmt: skip
    return tau, f


def impedance_law_python(
    q: FloatArray,
    dq: FloatArray,
    position_m: FloatArray,
    rotation: FloatArray,
    J: FloatArray,
    g: FloatArray,
    c: FloatArray,
    target_position_m: FloatArray,
    target_linear_velocity: FloatArray,
    target_rotation: FloatArray | None,
    target_angular_velocity: FloatArray,
    gains: ImpedanceGains,
    limits: SafetyLimits,
    *,
    q_null: FloatArray,
    tau_prev: FloatArray | None = None,
    dt_s: float = 0.001,
    mass_matrix: FloatArray | None = None,
    ddq_ff: FloatArray | None = None,
    twist: FloatArray | None = None,
    out_tau: FloatArray | None = None,
    out_wrench: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray]:
    """The reference implementation of :func:`impedance_law` in numpy and scalar Python.

    Same arguments and result; :func:`impedance_law` runs this arithmetic in C when the
    extension is built (``ddq_ff`` always takes this path).
    """
    if twist is None:
        twist = J @ dq
    vx, vy, vz, wx, wy, wz = twist.tolist()
    px, py, pz = position_m.tolist()
    tx, ty, tz = target_position_m.tolist()
    lo, hi = limits.workspace_min_m, limits.workspace_max_m
    if lo is not None and hi is not None:
        (lx, ly, lz), (hx, hy, hz) = lo.tolist(), hi.tolist()
        tx, ty, tz = min(max(tx, lx), hx), min(max(ty, ly), hy), min(max(tz, lz), hz)
    vmax = limits.ee_speed_max_mps
    fmax = limits.force_max_n
    dx, dy, dz = target_linear_velocity.tolist()
    s = _scale(dx, dy, dz, vmax)
    dx, dy, dz = dx * s, dy * s, dz * s

    kp, kv = gains.kp, gains.kv
    fx, fy, fz = kp * (tx - px), kp * (ty - py), kp * (tz - pz)
    s = _scale(fx, fy, fz, fmax)
    fx = fx * s + kv * (dx - vx)
    fy = fy * s + kv * (dy - vy)
    fz = fz * s + kv * (dz - vz)
    speed = math.sqrt(vx * vx + vy * vy + vz * vz)
    if speed > 0.5 * vmax:
        ux, uy, uz = vx / speed, vy / speed, vz / speed
        along = fx * ux + fy * uy + fz * uz
        if along > 0.0:
            keep = min(1.0, max(0.0, (0.8 * vmax - speed) / (0.3 * vmax)))
            cut = (1.0 - keep) * along
            fx, fy, fz = fx - cut * ux, fy - cut * uy, fz - cut * uz
        if speed > 0.8 * vmax:
            brake = limits.brake_gain_n_per_mps * (speed - 0.8 * vmax)
            fx, fy, fz = fx - brake * ux, fy - brake * uy, fz - brake * uz
    s = _scale(fx, fy, fz, fmax)
    fx, fy, fz = fx * s, fy * s, fz * s

    ox, oy, oz = target_angular_velocity.tolist()
    kvr = gains.kvr
    mx, my, mz = kvr * (ox - wx), kvr * (oy - wy), kvr * (oz - wz)
    if target_rotation is not None:
        ex, ey, ez = log_so3_tuple(target_rotation @ rotation.T)
        kpr = gains.kpr
        mx, my, mz = mx + kpr * ex, my + kpr * ey, mz + kpr * ez
    s = _scale(mx, my, mz, limits.moment_max_nm)
    f = np.array([fx, fy, fz, mx * s, my * s, mz * s])
    if out_wrench is not None:
        out_wrench[:] = f

    if gains.k_null > 0.0 or gains.d_null > 0.0:
        # Null-space posture: τ_ns = τ_p - Jᵀ (J Jᵀ + λ² I)⁻¹ J τ_p, folded into one Jᵀ(.).
        tau_posture = q_null - q
        tau_posture *= gains.k_null
        tau_posture -= gains.d_null * dq
        A = J @ J.T
        A += _lambda2_eye(gains.damping_lambda)
        raw = J.T @ (f - _solve(A, J @ tau_posture))
        raw += tau_posture
    else:
        raw = J.T @ f
    raw += g
    raw += c
    if ddq_ff is not None:
        if mass_matrix is None:
            raise RobotError("impedance_law: ddq_ff needs mass_matrix")
        raw += mass_matrix @ ddq_ff
    tau = limit_torque(raw, tau_prev, limits, dt_s, out=out_tau)
    return tau, (f if out_wrench is None else out_wrench)
