"""The C kernels (robot/_native.c) give the numbers of the pure-Python reference.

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

from telemap.robot import controller as controller_module
from telemap.robot import native
from telemap.robot import types as types_module
from telemap.robot.controller import ImpedanceController
from telemap.robot.law import ImpedanceGains, SafetyLimits, impedance_law_python
from telemap.robot.model import Q_HOME, Q_MAX, Q_MIN, PandaModel
from telemap.robot.rotations import matrix_from_quat, quat_from_matrix
from telemap.robot.sim import SimulatedArm
from telemap.robot.types import CartesianState, CartesianTarget, ControlMode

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
    assert ImpedanceGains().packed.size == ext.GAINS_COUNT
    assert SafetyLimits().packed.size == ext.LIMITS_COUNT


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


def _args(a: dict, out_target: np.ndarray | None = None) -> list[object]:  # type: ignore[type-arg]
    """The arguments of ``ext.impedance`` for case ``a`` (the TCP state packed in C)."""
    ee = np.empty(22)
    _ext().observe(a["H"], a["J"], a["dq"], ee)
    return [
        a["q"], a["dq"], ee, a["J"], a["nle"], a["xd"], a["vd"], a["Rd"], a["wd"],
        a["q_null"], a["tau_prev"], 0.001, a["gains"].packed, a["limits"].packed,
        np.empty(7), np.empty(6), out_target,
    ]  # fmt: skip


def _c(a: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float]:  # type: ignore[type-arg]
    args = _args(a, np.empty(3))
    rate, peak = _ext().impedance(*args)
    return args[14], args[15], args[16], rate, peak  # type: ignore[return-value]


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


def test_observe_packs_the_state_as_the_python_reference() -> None:
    rng = np.random.default_rng(5)
    rotations = [_random_rotation(rng) for _ in range(200)]
    # each branch of Shepperd's method: trace > 0, and the largest diagonal in x, y, z
    rotations += [_about(np.eye(3)[i], np.pi - 0.1) for i in range(3)] + [np.eye(3)]
    for R in rotations:
        H = np.eye(4)
        H[:3, :3], H[:3, 3] = R, rng.normal(size=3)
        J = np.asfortranarray(rng.normal(size=(6, 7)))  # Pinocchio's column-major layout
        dq, out = rng.normal(size=7), np.empty(22)
        speed = _ext().observe(H, J, dq, out)
        np.testing.assert_array_equal(out[:3], H[:3, 3])
        np.testing.assert_array_equal(out[3:12], R.reshape(9))
        np.testing.assert_allclose(out[12:16], quat_from_matrix(R), rtol=0, atol=1e-15)
        np.testing.assert_allclose(out[16:], J @ dq, rtol=1e-13, atol=1e-13)
        assert speed == pytest.approx(np.linalg.norm(out[16:19]), rel=1e-15)


def test_cartesian_state_is_the_same_with_and_without_c(monkeypatch: pytest.MonkeyPatch) -> None:
    t = MODEL.compute(Q_HOME + 0.2, np.full(7, 0.3))
    a, speed_a, _ = types_module._cartesian_from_pose(t.H, t.J, t.dq, 1.5)
    monkeypatch.setattr(types_module, "_EXT", None)
    b, speed_b, _ = types_module._cartesian_from_pose(t.H, t.J, t.dq, 1.5)
    c = CartesianState.from_model(t.position_m, t.rotation, t.twist, 1.5)
    for name in ("position_m", "rotation", "quat_wxyz", "linear_velocity", "angular_velocity"):
        for other in (b, c):
            np.testing.assert_allclose(getattr(a, name), getattr(other, name), atol=1e-14)
        assert not getattr(a, name).flags.writeable
    assert a.time_s == b.time_s == c.time_s == 1.5
    assert speed_a == pytest.approx(speed_b, rel=1e-12)


@pytest.mark.parametrize(
    ("index", "value", "error", "match"),
    [
        (3, np.zeros((6, 6)), ValueError, "J: expected a float64 array of shape \\(6, 7\\)"),
        (0, np.zeros(7, dtype=np.float32), ValueError, "q: expected a float64"),
        (2, "x, R, twist", TypeError, "ee: expected a float64 array"),
        (2, [0.0] * 21, ValueError, "ee: expected 22 numbers, got 21"),
        (4, (0.0,) * 6 + ("g",), TypeError, "bias: item 6 is not a number"),
        (7, np.eye(3)[:, :2], ValueError, "target_rotation"),
        (14, np.zeros(6), ValueError, "out_tau"),
        (14, np.zeros(14)[::2], None, ""),  # a strided output is fine
    ],
)
def test_bad_arguments_raise_errors_naming_them(
    index: int, value: object, error: type[Exception] | None, match: str
) -> None:
    args = _args(_case(np.random.default_rng(7), 1))
    args[index] = value
    if error is None:
        _ext().impedance(*args)
        assert np.isfinite(value).all()  # type: ignore[arg-type]
        assert np.abs(value).max() > 0  # type: ignore[arg-type]
        return
    with pytest.raises(error, match=match):
        _ext().impedance(*args)


def test_read_only_outputs_and_wrong_arity_are_refused() -> None:
    frozen = np.empty(7)
    frozen.flags.writeable = False
    args = _args(_case(np.random.default_rng(8), 1))
    args[14] = frozen
    with pytest.raises(TypeError, match="out_tau: expected a writable"):
        _ext().impedance(*args)
    with pytest.raises(TypeError, match="takes 17 arguments"):
        _ext().impedance(*args[:-1])
    with pytest.raises(TypeError, match="takes 4 arguments"):
        _ext().observe(np.eye(4))
    with pytest.raises(ValueError, match="H: expected a float64 array of shape \\(4, 4\\)"):
        _ext().observe(np.eye(3), np.zeros((6, 7)), np.zeros(7), np.empty(22))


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
    monkeypatch.setattr(controller_module, "_EXT", None)
    monkeypatch.setattr(types_module, "_EXT", None)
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
