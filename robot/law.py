"""The Cartesian impedance law of paper eq. 1-2, as a pure function, with its safety limits.

Its parameters (gains, limits) are the values of :mod:`telemap.robot.gains`.

Nothing here touches a simulator or a robot: the caller passes the model terms (from
:meth:`telemap.robot.model.PandaModel.compute` or a real robot's library) and gets torques back.

:func:`impedance_law_python` is the reference implementation, written out in numpy and
scalar Python. :func:`impedance_law` runs the same arithmetic in C (:mod:`telemap.robot.native`)
when the extension is built (``robot/_native.c``, reached only from here): some thirty small
numpy operations cost about a microsecond each in CPython, too much for a 1 kHz tick on a
slow machine, while the C port costs two. Both give the same torques to rounding
(``tests/test_robot_native.py``). :func:`impedance_law_into` is the same law with packed
inputs, for the controller's tick.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from telemap.robot import native
from telemap.robot.errors import RobotError
from telemap.robot.gains import LAW_PARAMETERS, ImpedanceGains, LawParameters, SafetyLimits
from telemap.robot.types import EE_SIZE, N_JOINTS

__all__ = [
    "OUT_SIZE",
    "impedance_law",
    "impedance_law_into",
    "impedance_law_python",
    "law_kernel",
    "limit_torque",
]

FloatArray = NDArray[np.float64]
#: Size of the output of :func:`impedance_law_into`: τ (7), f (6), the target used (3).
OUT_SIZE = 16
_ZERO7 = np.zeros(N_JOINTS)
_ZERO7.flags.writeable = False


def _kernel() -> Any:
    """The C law, or None; refuses an extension built from another ``robot/_native.c``."""
    ext = native.ext
    if ext is not None and getattr(ext, "PARAMS_SIZE", None) != LAW_PARAMETERS.size:
        raise RobotError(
            "telemap.robot._native was built from another robot/_native.c (law parameters "
            f"of {getattr(ext, 'PARAMS_SIZE', '?')} bytes, expected {LAW_PARAMETERS.size}): "
            "rebuild it with `pip install -e .`"
        )
    return ext


#: The C law ``impedance(params, q, dq, ee, J, bias, xd, vd, Rd, wd, q_null, tau_prev, dt_s,
#: out) -> (rate, peak)`` (robot/_native.c documents it), or None: the Python reference runs.
law_kernel = _kernel()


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
    if law_kernel is None or ddq_ff is not None:
        return impedance_law_python(
            q, dq, position_m, rotation, J, g, c,
            target_position_m, target_linear_velocity, target_rotation, target_angular_velocity,
            gains, limits, q_null=q_null, tau_prev=tau_prev, dt_s=dt_s,
            mass_matrix=mass_matrix, ddq_ff=ddq_ff, twist=twist,
            out_tau=out_tau, out_wrench=out_wrench,
        )  # fmt: skip
    ee = np.zeros(EE_SIZE)  # the packed TCP state of robot.types (the quaternion is not read)
    ee[0:3] = position_m
    ee[3:12] = rotation.reshape(9)
    ee[16:22] = J @ dq if twist is None else twist
    out = np.empty(OUT_SIZE)
    law_kernel.impedance(
        gains.packed + limits.packed, q, dq, ee, J, g + c,
        target_position_m, target_linear_velocity, target_rotation, target_angular_velocity,
        q_null, tau_prev, dt_s, out,
    )  # fmt: skip
    if out_tau is None:
        out_tau = out[:N_JOINTS]
    else:
        out_tau[:] = out[:N_JOINTS]
    if out_wrench is None:
        out_wrench = out[N_JOINTS:13]
    else:
        out_wrench[:] = out[N_JOINTS:13]
    return out_tau, out_wrench


def impedance_law_into(
    params: LawParameters,
    q: FloatArray,
    dq: FloatArray,
    ee: FloatArray,
    J: FloatArray,
    bias: FloatArray,
    target_position_m: FloatArray,
    target_linear_velocity: FloatArray,
    target_rotation: FloatArray | None,
    target_angular_velocity: FloatArray,
    q_null: FloatArray,
    tau_prev: FloatArray | None,
    dt_s: float,
    out: FloatArray,
) -> tuple[float, float]:
    """:func:`impedance_law` for the 1 kHz controller: packed inputs, one output buffer.

    The same law (in C when built, else :func:`impedance_law_python`), with the parameters
    packed once (:class:`telemap.robot.gains.LawParameters`), the TCP state as the packed
    buffer of :class:`telemap.robot.types.CartesianState` and ``bias`` = g + c.

    Args:
        params: Gains and limits.
        q: Joint positions [rad] (7,).
        dq: Joint velocities [rad/s] (7,).
        ee: Packed TCP state (22,): x (3), R row-major (9), quaternion (4), J q̇ (6).
        J: World-aligned TCP Jacobian (6x7).
        bias: g(q) + c(q, q̇) [N m] (7,).
        target_position_m: x_d [m] (3,).
        target_linear_velocity: ẋ_d [m/s] (3,).
        target_rotation: R_d (3x3) or None (free orientation).
        target_angular_velocity: ω_d [rad/s] (3,).
        q_null: Null-space posture [rad] (7,).
        tau_prev: Previous command [N m] (7,) for the rate limit, or None.
        dt_s: Control period [s].
        out: (16,) buffer that receives τ [N m] (7), f [N, N m] (6) and the target position
            used, x_d clamped into the workspace box [m] (3); written only on success.

    Returns:
        (max_i |τ_i - τ_prev,i| / dt [N m/s] (0 without ``tau_prev``), max_i |τ_i| [N m]).

    Raises:
        RobotError: An argument of the wrong shape or type (named in the message).
    """
    if law_kernel is not None:
        rate: float
        peak: float
        rate, peak = law_kernel.impedance(
            params.packed, q, dq, ee, J, bias, target_position_m, target_linear_velocity,
            target_rotation, target_angular_velocity, q_null, tau_prev, dt_s, out,
        )  # fmt: skip
        return rate, peak
    limits = params.limits
    tau, f = impedance_law_python(
        q, dq, ee[0:3], ee[3:12].reshape(3, 3), J, bias, _ZERO7,
        target_position_m, target_linear_velocity, target_rotation, target_angular_velocity,
        params.gains, limits, q_null=q_null, tau_prev=tau_prev, dt_s=dt_s, twist=ee[16:22],
    )  # fmt: skip
    lo, hi = limits.workspace_min_m, limits.workspace_max_m
    target = target_position_m
    if lo is not None and hi is not None:
        target = np.minimum(np.maximum(target_position_m, lo), hi)
    out[:N_JOINTS], out[N_JOINTS:13], out[13:16] = tau, f, target
    now = tau.tolist()
    peak = max(map(abs, now))
    if tau_prev is None:
        return 0.0, peak
    return max(abs(a - b) for a, b in zip(now, tau_prev.tolist(), strict=True)) / dt_s, peak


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
        ex, ey, ez = pin.log3(target_rotation @ rotation.T).tolist()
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
