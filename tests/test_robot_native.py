"""The C law (robot/_native.c) gives the numbers of the pure-Python reference law.

The speed target of the controller needs the C law; these tests prove it is the same law:
the same torques and wrench to rounding over thousands of random states, targets, limits
and singular poses, and the same controller trajectory in closed loop with MuJoCo.
"""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from telemap.robot import law as law_module
from telemap.robot import native
from telemap.robot.controller import ImpedanceController
from telemap.robot.errors import RobotError
from telemap.robot.gains import LAW_PARAMETERS, ImpedanceGains, LawParameters, SafetyLimits
from telemap.robot.law import impedance_law_into, impedance_law_python
from telemap.robot.model import Q_HOME, Q_MAX, Q_MIN, PandaModel
from telemap.robot.rotations import matrix_from_quat
from telemap.robot.sim import SimulatedArm
from telemap.robot.target import CartesianTarget
from telemap.robot.types import CartesianState, ControlMode

MODEL = PandaModel()


def _ext():  # type: ignore[no-untyped-def]
    assert native.ext is not None, (
        f"the C extension is not in use: {native.REASON}. Install with a C compiler "
        "(pip install -e .) so that robot/_native.c is built."
    )
    return native.ext


def test_the_extension_is_built_and_used() -> None:
    ext = _ext()
    assert native.BACKEND == "c"
    assert law_module.law_kernel is ext
    assert LawParameters(ImpedanceGains(), SafetyLimits()).packed.__len__() == ext.PARAMS_SIZE
    assert LAW_PARAMETERS.size == ext.PARAMS_SIZE == 26 * 8


def test_the_packed_parameters_are_the_fields_in_the_documented_order() -> None:
    gains = ImpedanceGains(kp=1.0, kv=2.0, kpr=3.0, kvr=4.0, k_null=5.0, d_null=6.0,
                           damping_lambda=7.0)  # fmt: skip
    lo, hi = np.array([-1.0, -2.0, -3.0]), np.array([1.0, 2.0, 3.0])
    limits = SafetyLimits(
        torque_max_nm=np.arange(1.0, 8.0), torque_rate_max_nm_per_s=8.0, ee_speed_max_mps=9.0,
        force_max_n=10.0, moment_max_nm=11.0, workspace_min_m=lo, workspace_max_m=hi,
        brake_gain_n_per_mps=12.0,
    )  # fmt: skip
    fields = LAW_PARAMETERS.unpack(LawParameters(gains, limits).packed)
    assert fields == (1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 1, -1, -2, -3, 1, 2, 3,
                      1, 2, 3, 4, 5, 6, 7)  # fmt: skip
    no_box = LAW_PARAMETERS.unpack(LawParameters(gains, SafetyLimits()).packed)
    assert no_box[12:19] == (0.0,) * 7


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    return matrix_from_quat(rng.normal(size=4))


def _about(axis: np.ndarray, angle: float) -> np.ndarray:
    a = axis / np.linalg.norm(axis)
    return matrix_from_quat(np.r_[np.cos(angle / 2), np.sin(angle / 2) * a])


def _case(rng: np.random.Generator, k: int) -> dict[str, object]:
    """One random law input; k cycles through the regimes (limits, singularities, π)."""
    if k % 11 == 0:  # singular postures: stretched arm, wrist aligned
        q = np.array([0, 0, 0, -0.0698, 0, rng.choice([0.0, 3.1]), 0]) + rng.normal(
            scale=1e-9, size=7
        )
    else:
        q = rng.uniform(Q_MIN, Q_MAX)
    dq = rng.normal(scale=[0.01, 0.5, 3.0][k % 3], size=7)
    t = MODEL.compute(q, dq)
    x, R = t.position_m.copy(), t.rotation.copy()
    xd = x + rng.normal(scale=[0.001, 0.05, 2.0][k % 4 % 3], size=3)
    vd = rng.normal(scale=[0.0, 0.1, 5.0][k % 5 % 3], size=3)
    wd = rng.normal(scale=[0.0, 0.5, 10.0][k % 7 % 3], size=3)
    choice = k % 6
    Rd: np.ndarray | None
    if choice == 0:
        Rd = None
    elif choice == 1:
        Rd = R.copy()  # zero orientation error: the θ < 1e-6 branch of log
    elif choice == 2:  # an error near π: the axis-from-diagonal branch of log
        Rd = _about(rng.normal(size=3), np.pi - rng.uniform(0, 5e-5)) @ R
    else:
        Rd = _random_rotation(rng)
    gains = ImpedanceGains() if k % 4 else ImpedanceGains(k_null=0.0, d_null=0.0)
    if k % 3 == 0:
        lo = x - rng.uniform(0.0, 0.2, size=3)
        limits = SafetyLimits(workspace_min_m=lo, workspace_max_m=lo + rng.uniform(0.01, 0.5, 3))
    elif k % 3 == 1:
        limits = SafetyLimits(ee_speed_max_mps=0.3, force_max_n=20.0, moment_max_nm=3.0)
    else:
        limits = SafetyLimits()
    tau_prev = None if k % 5 == 0 else t.g + t.c + rng.normal(scale=[0.1, 5.0][k % 2], size=7)
    return {
        "q": q,
        "dq": dq,
        "H": t.H.copy(),
        "nle": t.nle.copy(),
        "x": x,
        "R": R,
        "J": t.J.copy(),
        "twist": t.twist.copy(),
        "g": t.g.copy(),
        "c": t.c.copy(),
        "xd": xd,
        "vd": vd,
        "Rd": Rd,
        "wd": wd,
        "q_null": rng.uniform(Q_MIN, Q_MAX),
        "tau_prev": tau_prev,
        "gains": gains,
        "limits": limits,
    }


def _python(a: dict) -> tuple[np.ndarray, np.ndarray]:  # type: ignore[type-arg]
    tau, f = impedance_law_python(
        a["q"], a["dq"], a["x"], a["R"], a["J"], a["g"], a["c"],
        a["xd"], a["vd"], a["Rd"], a["wd"], a["gains"], a["limits"],
        q_null=a["q_null"], tau_prev=a["tau_prev"], dt_s=0.001, twist=a["twist"],
    )  # fmt: skip
    return tau, f


def _args(a: dict) -> list[object]:  # type: ignore[type-arg]
    """The arguments of ``ext.impedance`` for case ``a`` (the TCP state as observe packs it)."""
    ee = CartesianState.from_model(a["x"], a["R"], a["twist"]).position_m.base
    return [
        LawParameters(a["gains"], a["limits"]).packed, a["q"], a["dq"], ee, a["J"], a["nle"],
        a["xd"], a["vd"], a["Rd"], a["wd"], a["q_null"], a["tau_prev"], 0.001, np.empty(16),
    ]  # fmt: skip


def _c(a: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float]:  # type: ignore[type-arg]
    args = _args(a)
    rate, peak = _ext().impedance(*args)
    out: np.ndarray = args[13]  # type: ignore[assignment]
    return out[:7], out[7:13], out[13:16], rate, peak


def test_c_law_equals_the_python_reference_on_random_inputs() -> None:
    rng = np.random.default_rng(20261213)
    active = {"rate": 0, "saturated": 0, "force": 0, "box": 0}
    for k in range(3000):
        a = _case(rng, k)
        tau_py, f_py = _python(a)
        tau_c, f_c, target, rate, peak = _c(a)
        # Near θ = π the rotation log is ill-conditioned (dθ/dcos θ = -1/sin θ ~ 10⁴ here):
        # one ulp of difference in R_d Rᵀ (C loops vs BLAS) moves it by ~1e-9 there.
        tol = 1e-6 if k % 6 == 2 else 1e-9
        np.testing.assert_allclose(tau_c, tau_py, rtol=tol, atol=tol, err_msg=f"case {k}")
        np.testing.assert_allclose(f_c, f_py, rtol=tol, atol=tol, err_msg=f"case {k}")
        lim: SafetyLimits = a["limits"]  # type: ignore[assignment]
        lo, hi = lim.workspace_min_m, lim.workspace_max_m
        xd: np.ndarray = a["xd"]  # type: ignore[assignment]
        expected_target = xd if lo is None or hi is None else np.minimum(np.maximum(xd, lo), hi)
        np.testing.assert_allclose(target, expected_target, rtol=0, atol=0)
        assert peak == pytest.approx(np.abs(tau_c).max(), abs=0)
        prev = a["tau_prev"]
        expected_rate = 0.0 if prev is None else np.abs(tau_c - prev).max() / 0.001
        assert rate == pytest.approx(expected_rate, rel=1e-12, abs=1e-9)
        # count which limits the cases exercised, so the comparison covers them all
        active["rate"] += prev is not None and rate >= lim.torque_rate_max_nm_per_s * 0.999
        active["saturated"] += bool(np.any(np.abs(tau_c) >= lim.torque_max_nm - 1e-12))
        active["force"] += bool(np.linalg.norm(f_c[:3]) >= lim.force_max_n - 1e-9)
        active["box"] += lo is not None and not np.array_equal(target, xd)
    assert min(active.values()) > 50, active


def test_the_dispatching_law_uses_c_and_keeps_its_contract() -> None:
    from telemap.robot.law import impedance_law

    # twist=None: the dispatcher computes J q̇ itself
    a = _case(np.random.default_rng(1), 4)
    tau, f = impedance_law(
        a["q"], a["dq"], a["x"], a["R"], a["J"], a["g"], a["c"],
        a["xd"], a["vd"], a["Rd"], a["wd"], a["gains"], a["limits"],
        q_null=a["q_null"], tau_prev=a["tau_prev"],
    )  # fmt: skip
    tau_py, f_py = _python(a)
    np.testing.assert_allclose(tau, tau_py, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(f, f_py, rtol=1e-9, atol=1e-9)


def test_non_finite_input_propagates_instead_of_becoming_a_plausible_torque() -> None:
    a = _case(np.random.default_rng(2), 1)
    a["xd"] = np.array([np.nan, 0.0, 0.0])
    tau_py, _ = _python(a)
    tau_c, _, _, _, _ = _c(a)
    assert np.isnan(tau_py).all()
    assert np.isnan(tau_c).all()


@pytest.mark.parametrize(
    ("index", "value", "match"),
    [
        (4, np.zeros((6, 6)), "J must be a float64 array of shape \\(6, 7\\)"),
        (1, np.zeros(7, dtype=np.float32), "q must be a float64"),
        (3, "x, R, twist", "ee must be a float64 array, got str"),
        (3, np.zeros(21), "ee must be a float64 array of shape \\(22,\\)"),
        (5, (0.0,) * 7, "bias must be a float64 array, got tuple"),
        (8, np.eye(3)[:, :2], "target_rotation"),
        (0, b"\0" * 100, "params must be 208 bytes"),
        (0, None, "params must be the bytes"),
        (12, 0.0, "dt_s must be finite and > 0"),
        (12, "1 ms", "dt_s must be a number"),
        (13, np.zeros(6), "out must be a writable float64 array of shape \\(16,\\)"),
        (13, np.zeros(32)[::2], None),  # a strided output is fine
    ],
)
def test_bad_arguments_raise_robot_errors_naming_them(
    index: int, value: object, match: str | None
) -> None:
    args = _args(_case(np.random.default_rng(7), 1))
    args[index] = value
    if match is None:
        _ext().impedance(*args)
        assert np.isfinite(value).all()  # type: ignore[arg-type]
        assert np.abs(value).max() > 0  # type: ignore[arg-type]
        return
    with pytest.raises(RobotError, match=match):
        _ext().impedance(*args)


def test_read_only_outputs_and_wrong_arity_are_refused() -> None:
    frozen = np.empty(16)
    frozen.flags.writeable = False
    args = _args(_case(np.random.default_rng(8), 1))
    args[13] = frozen
    with pytest.raises(RobotError, match="out must be a writable"):
        _ext().impedance(*args)
    with pytest.raises(RobotError, match="takes 14 arguments"):
        _ext().impedance(*args[:-1])


def test_a_singular_solve_is_a_robot_error_and_writes_nothing() -> None:
    a = _case(np.random.default_rng(9), 1)
    a["gains"] = ImpedanceGains(damping_lambda=0.0)
    a["J"] = np.zeros((6, 7))  # J Jᵀ + 0 I is singular
    args = _args(a)
    out: np.ndarray = args[13]  # type: ignore[assignment]
    out[:] = 7.0
    with pytest.raises(RobotError, match="singular"):
        _ext().impedance(*args)
    np.testing.assert_array_equal(out, 7.0)  # not half-written


def test_the_packed_law_is_the_same_with_c_and_with_python(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    rng = np.random.default_rng(10)
    for k in range(300):
        a = _case(rng, k)
        args = _args(a)
        params = LawParameters(a["gains"], a["limits"])
        out_c, out_py = np.empty(16), np.empty(16)
        stats_c = impedance_law_into(params, *args[1:13], out_c)  # type: ignore[arg-type]
        with monkeypatch.context() as m:
            m.setattr(law_module, "law_kernel", None)
            stats_py = impedance_law_into(params, *args[1:13], out_py)  # type: ignore[arg-type]
        tol = 1e-6 if k % 6 == 2 else 1e-9
        np.testing.assert_allclose(out_c, out_py, rtol=tol, atol=tol, err_msg=f"case {k}")
        np.testing.assert_allclose(stats_c, stats_py, rtol=1e-9, atol=1e-6, err_msg=f"case {k}")


def _closed_loop(ticks: int) -> list[np.ndarray]:
    sim = SimulatedArm(q0=Q_HOME + 0.05)
    ctl = ImpedanceController(
        PandaModel(),
        limits=SafetyLimits(workspace_min_m=np.array([-1.0, -1.0, 0.0]),
                            workspace_max_m=np.array([1.0, 1.0, 0.45])),
    )  # fmt: skip
    ee = ctl.observe(sim.read())
    goal = CartesianTarget(ee.position_m + np.array([0.05, -0.03, 0.04]), rotation=ee.rotation)
    log = []
    for k in range(ticks):
        ctl.observe(sim.read())
        mode = ControlMode.TRACK if k < ticks // 2 else ControlMode.HOLD
        sim.write(ctl.compute(goal, mode))
        sim.step()
        log.append(
            np.r_[ctl.last_tau, ctl.last_wrench, ctl.last_target_position_m,
                  ctl.max_abs_tau_nm, ctl.max_tau_rate_nm_per_s, ctl.last_ee_speed_mps]
        )  # fmt: skip
    return log


def test_controller_runs_the_same_trajectory_with_c_and_with_python(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    with_c = _closed_loop(400)
    monkeypatch.setattr(law_module, "law_kernel", None)
    with_python = _closed_loop(400)
    # the box clamps the target (z <= 0.45) and the rate limit is active at the start
    assert max(row[13 + 2] for row in with_c) <= 0.45
    assert with_c[0][-2] > 900.0
    for k, (a, b) in enumerate(zip(with_c, with_python, strict=True)):
        np.testing.assert_allclose(a, b, rtol=1e-7, atol=1e-7, err_msg=f"tick {k}")


def test_telemap_native_0_selects_the_python_law() -> None:
    env = {**os.environ, "TELEMAP_NATIVE": "0"}
    out = subprocess.run(
        [sys.executable, "-c", "import telemap.robot.native as n; print(n.BACKEND, '|', n.REASON)"],
        env=env,
        capture_output=True,
        text=True,
        check=True,
        timeout=60,
    ).stdout.strip()
    assert out == "python | disabled by TELEMAP_NATIVE=0"
