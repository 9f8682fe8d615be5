"""The pure impedance law (paper eq. 1-2) and its limits, without any simulator.

Every test runs twice: on :func:`impedance_law` (the C kernel when built) and on the
pure-Python reference :func:`impedance_law_python`.
"""

from __future__ import annotations

import numpy as np
import pytest

from telemap.robot.errors import RobotError
from telemap.robot.gains import ImpedanceGains, SafetyLimits
from telemap.robot.law import impedance_law, impedance_law_python, limit_torque
from telemap.robot.model import Q_HOME, Q_MAX, Q_MIN, TORQUE_LIMITS_NM, PandaModel
from telemap.robot.rotations import matrix_from_quat

MODEL = PandaModel()
GAINS = ImpedanceGains()
LIMITS = SafetyLimits()
LAW = [impedance_law]


@pytest.fixture(autouse=True, params=["dispatch", "python"])
def _implementation(request: pytest.FixtureRequest) -> None:
    LAW[0] = impedance_law if request.param == "dispatch" else impedance_law_python


def _law(q, dq, xd, vd=None, Rd=None, wd=None, gains=GAINS, limits=LIMITS, **kw):  # type: ignore[no-untyped-def]
    t = MODEL.compute(np.asarray(q, float), np.asarray(dq, float))
    return t, LAW[0](
        np.asarray(q, float),
        np.asarray(dq, float),
        t.position_m,
        t.rotation,
        t.J,
        t.g,
        t.c,
        np.asarray(xd, float),
        np.zeros(3) if vd is None else np.asarray(vd, float),
        Rd,
        np.zeros(3) if wd is None else np.asarray(wd, float),
        gains,
        limits,
        q_null=kw.pop("q_null", np.asarray(q, float)),
        **kw,
    )


def test_at_rest_on_target_the_law_is_gravity_compensation() -> None:
    t, (tau, f) = _law(Q_HOME, np.zeros(7), MODEL.forward_kinematics(Q_HOME)[0])
    np.testing.assert_allclose(f, 0.0, atol=1e-12)
    np.testing.assert_allclose(tau, t.g, atol=1e-9)


def test_wrench_is_eq2_when_no_limit_is_active() -> None:
    rng = np.random.default_rng(3)
    for _ in range(20):
        q = rng.uniform(Q_MIN + 0.3, Q_MAX - 0.3)
        dq = rng.normal(scale=0.05, size=7)
        x, R = MODEL.forward_kinematics(q)
        e = rng.normal(scale=0.01, size=3)
        vd = rng.normal(scale=0.05, size=3)
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        ang = 0.1
        Rd = matrix_from_quat(np.r_[np.cos(ang / 2), np.sin(ang / 2) * axis]) @ R
        no_null = ImpedanceGains(k_null=0.0, d_null=0.0)
        t, (tau, f) = _law(q, dq, x + e, vd=vd, Rd=Rd, gains=no_null)
        twist = t.J @ dq
        np.testing.assert_allclose(f[:3], 300.0 * e + 10.0 * (vd - twist[:3]), atol=1e-9)
        np.testing.assert_allclose(f[3:], 15.0 * ang * axis - 2.0 * twist[3:], atol=1e-9)
        np.testing.assert_allclose(tau, t.J.T @ f + t.g + t.c, atol=1e-9)  # eq. 1


def test_null_space_posture_term_does_not_push_the_tcp() -> None:
    q = Q_HOME + 0.1
    x, _ = MODEL.forward_kinematics(q)
    t, (tau, f) = _law(q, np.zeros(7), x, q_null=Q_HOME)
    tau_null = tau - (t.J.T @ f + t.g + t.c)
    tau_posture = GAINS.k_null * (Q_HOME - q)
    assert np.linalg.norm(tau_null) > 0.1  # the posture task is active ...
    # ... only in the null space, up to the damping λ of the pseudo-inverse:
    # J τ_null = λ² (J Jᵀ + λ² I)⁻¹ J τ_posture, so |J τ_null| <= λ²/(σ_min² + λ²) |J τ_posture|.
    lam2 = GAINS.damping_lambda**2
    s_min = np.linalg.svd(t.J, compute_uv=False).min()
    bound = lam2 / (s_min**2 + lam2) * np.linalg.norm(t.J @ tau_posture)
    assert np.linalg.norm(t.J @ tau_null) <= bound * (1 + 1e-6)
    assert np.linalg.norm(t.J @ tau_null) < 1e-3 * np.linalg.norm(t.J @ tau_posture)


def test_wrench_limits_hold_for_huge_errors_and_speeds() -> None:
    rng = np.random.default_rng(4)
    for _ in range(50):
        q = rng.uniform(Q_MIN, Q_MAX)
        dq = rng.normal(scale=2.0, size=7)
        xd = rng.normal(scale=5.0, size=3)
        Rd = matrix_from_quat(rng.normal(size=4))
        _, (tau, f) = _law(q, dq, xd, vd=rng.normal(scale=10, size=3), Rd=Rd)
        assert np.linalg.norm(f[:3]) <= LIMITS.force_max_n + 1e-9
        assert np.linalg.norm(f[3:]) <= LIMITS.moment_max_nm + 1e-9
        assert (np.abs(tau) <= TORQUE_LIMITS_NM + 1e-12).all()


def test_torque_rate_limit_bounds_the_step_from_the_previous_command() -> None:
    prev = np.zeros(7)
    _, (tau, _) = _law(Q_HOME, np.zeros(7), [2.0, 2.0, 2.0], tau_prev=prev, dt_s=0.001)
    assert np.abs(tau - prev).max() <= 1.0 + 1e-12  # 1 N m per 1 ms tick
    out = limit_torque(np.full(7, 100.0), np.full(7, 86.5), LIMITS, 0.001)
    np.testing.assert_allclose(out, [87, 87, 87, 87, 12, 12, 12])


def test_speed_limit_stops_pushing_along_the_motion() -> None:
    q = Q_HOME
    x, R = MODEL.forward_kinematics(q)
    J = MODEL.jacobian(q)
    v = np.array([0.95, 0.0, 0.0]) * LIMITS.ee_speed_max_mps  # fast, toward +x
    dq = np.linalg.lstsq(J[:3], v, rcond=None)[0]
    _, (_, f) = _law(q, dq, x + np.array([0.5, 0, 0]), Rd=R)
    assert f[0] < 0.0  # target far ahead, yet the law brakes


def test_workspace_box_clamps_the_target() -> None:
    x, R = MODEL.forward_kinematics(Q_HOME)
    box = SafetyLimits(workspace_min_m=x - 0.01, workspace_max_m=x + 0.01)
    _, (_, f_far) = _law(Q_HOME, np.zeros(7), x + np.array([1.0, 0, 0]), Rd=R, limits=box)
    _, (_, f_edge) = _law(Q_HOME, np.zeros(7), x + np.array([0.01, 0, 0]), Rd=R, limits=box)
    np.testing.assert_allclose(f_far, f_edge, atol=1e-12)
    np.testing.assert_allclose(f_edge[:3], [3.0, 0, 0], atol=1e-9)


def test_singular_poses_give_finite_torques() -> None:
    singular = [np.zeros(7), np.array([0, 0, 0, -0.0698, 0, 0, 0]), np.r_[Q_HOME[:5], 0.0, 0.0]]
    for q in singular:
        x, R = MODEL.forward_kinematics(q)
        _, (tau, f) = _law(q, np.ones(7), x + 0.3, Rd=R.T, q_null=Q_HOME)
        assert np.isfinite(tau).all()
        assert np.isfinite(f).all()
        t = MODEL.compute(q, np.zeros(7))
        # a rank-deficient Jacobian (zero rows) is also handled
        _, (tau2, _) = _law(q, np.zeros(7), x, q_null=Q_HOME, tau_prev=t.g)
        assert np.isfinite(tau2).all()


def test_feed_forward_needs_the_mass_matrix() -> None:
    with pytest.raises(RobotError, match="mass_matrix"):
        _law(Q_HOME, np.zeros(7), [0.3, 0, 0.5], ddq_ff=np.ones(7))
    t = MODEL.compute(Q_HOME, np.zeros(7), mass_matrix=True)
    _, (tau, _) = _law(Q_HOME, np.zeros(7), t.position_m, ddq_ff=np.ones(7), mass_matrix=t.M)
    np.testing.assert_allclose(
        tau, np.clip(t.g + t.M @ np.ones(7), -TORQUE_LIMITS_NM, TORQUE_LIMITS_NM)
    )


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"kp": -1.0}, "kp"),
        ({"kv": float("nan")}, "kv"),
    ],
)
def test_gains_are_validated(kwargs: dict[str, float], match: str) -> None:
    with pytest.raises(RobotError, match=match):
        ImpedanceGains(**kwargs)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"torque_max_nm": np.full(7, 100.0)}, "exceeds"),
        ({"torque_max_nm": np.ones(6)}, "7 positive"),
        ({"force_max_n": 0.0}, "force_max_n"),
        ({"workspace_min_m": np.zeros(3)}, "both"),
        ({"workspace_min_m": np.ones(3), "workspace_max_m": np.zeros(3)}, "below"),
    ],
)
def test_limits_are_validated(kwargs: dict[str, object], match: str) -> None:
    with pytest.raises(RobotError, match=match):
        SafetyLimits(**kwargs)  # type: ignore[arg-type]
