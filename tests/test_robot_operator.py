"""The virtual operator: minimum-jerk plans, gripper timing, felt coupling, clutching, and
a single-process teleoperation of scenario 1 through the locally linear mapping."""

from __future__ import annotations

import numpy as np
import pytest

from telemap.mapping import LocallyLinearMapping
from telemap.robot.controller import ImpedanceController
from telemap.robot.errors import RobotError
from telemap.robot.min_jerk import min_jerk
from telemap.robot.model import PandaModel
from telemap.robot.monitor import TaskMonitor
from telemap.robot.operator import Aim, HandParameters, OperatorAction, VirtualOperator
from telemap.robot.scene import load_scenario
from telemap.robot.target import CartesianTarget
from telemap.robot.types import ControlMode
from telemap.robot.world import SimulatedWorkspace

SCENARIO = load_scenario("pick-and-place")


def test_min_jerk_profile() -> None:
    taus = np.linspace(0, 1, 101)
    s = np.array([min_jerk(t)[0] for t in taus])
    ds = np.array([min_jerk(t)[1] for t in taus])
    assert s[0] == 0.0
    assert s[-1] == pytest.approx(1.0)
    assert ds[0] == 0.0
    assert ds[-1] == pytest.approx(0.0)
    assert (np.diff(s) > 0).all()
    np.testing.assert_allclose(s + s[::-1], 1.0, atol=1e-12)  # symmetric
    assert int(np.argmax(ds)) == 50  # bell-shaped speed, peak in the middle
    np.testing.assert_allclose(np.gradient(s, taus)[1:-1], ds[1:-1], atol=2e-3)


def _drive_free(
    op: VirtualOperator,
    sim: SimulatedWorkspace,
    seconds: float,
    mode: ControlMode = ControlMode.FREE,
) -> list[OperatorAction]:
    ctl = ImpedanceController(PandaModel(sim.ws.base))
    ee0 = ctl.observe(sim.read())
    hold = CartesianTarget(ee0.position_m, rotation=ee0.rotation)
    actions = []
    for _ in range(int(seconds / sim.dt_s)):
        ee = ctl.observe(sim.read())
        act = op.step(sim.time_s, ee)
        sim.apply_external_wrench(act.wrench)
        sim.set_gripper(act.gripper_closed)
        sim.write(ctl.compute(hold, mode))
        sim.step()
        actions.append(act)
    return actions


def test_plan_runs_in_order_and_the_gripper_acts_when_settled() -> None:
    sim = SimulatedWorkspace(SCENARIO.local)
    op = VirtualOperator(SCENARIO, seed=1)
    expected = [
        "reach:ball", "descend:ball", "settle:ball", "grasp:ball", "lift:ball",
        "carry:cup_gray", "carry:cup_pink", "place:cup_pink", "settle:cup_pink",
        "release:cup_pink", "retreat:cup_pink",
    ]  # fmt: skip
    assert list(dict.fromkeys(op.steps)) == expected
    actions = _drive_free(op, sim, 12.0)
    phases = list(dict.fromkeys(a.phase for a in actions))
    assert phases == [*expected, "done"]
    assert actions[-1].done
    closed = [a.gripper_closed for a in actions]
    first_close = closed.index(True)
    assert actions[first_close].phase == "grasp:ball"
    reopen = closed.index(False, first_close)
    assert actions[reopen].phase == "release:cup_pink"
    assert all(closed[first_close:reopen])
    # the hand closed only once the TCP was at the (local) ball
    ball = SCENARIO.local.object("ball").position_m
    assert np.linalg.norm(actions[first_close].plan_position_m - ball) < 0.01
    hand = HandParameters()
    forces = np.array([np.linalg.norm(a.wrench[:3]) for a in actions])
    assert forces.max() <= hand.force_max_n + 1e-9
    assert forces.max() > 1.0  # it pushes the arm: a force, not a position override
    goal = SCENARIO.local.object("cup_pink").position_m + np.array([0, 0, hand.hover_m])
    assert np.linalg.norm(sim.tcp_pose()[0] - goal) < 0.02


def test_the_hand_feels_the_coupling() -> None:
    """Against a stiff arm (the coupling holding still) the hand lags its plan far more."""
    lags = {}
    for mode in (ControlMode.FREE, ControlMode.HOLD):
        sim = SimulatedWorkspace(SCENARIO.local)
        op = VirtualOperator(SCENARIO, seed=0)
        actions = _drive_free(op, sim, 1.6, mode)
        tcp = sim.tcp_pose()[0]
        lags[mode] = np.linalg.norm(actions[-1].plan_position_m - tcp)
    assert lags[ControlMode.HOLD] > 3 * lags[ControlMode.FREE]
    assert lags[ControlMode.HOLD] > 0.05


def test_seeded_variability() -> None:
    def trace(seed: int) -> np.ndarray:
        op = VirtualOperator(SCENARIO, seed=seed)
        sim = SimulatedWorkspace(SCENARIO.local)
        return np.array([a.plan_position_m for a in _drive_free(op, sim, 1.0)])

    a, b, c = trace(3), trace(3), trace(4)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 1e-4


def test_direct_mapping_clutches_when_the_remote_object_is_out_of_reach() -> None:
    sim = SimulatedWorkspace(SCENARIO.local)
    op = VirtualOperator(SCENARIO, seed=0, aim=Aim.REMOTE_VIEW)
    remote = SCENARIO.remote
    # the remote arm's TCP is 0.45 m behind the local one's: the ball is out of reach
    offset = np.array([-0.45, 0.0, 0.0])
    op.observe_remote(remote.object_ids, remote.positions_m, offset_m=offset)
    op.observe_remote(("ball",), remote.object("ball").position_m[None, :])
    actions = _drive_free(op, sim, 5.0)
    requests = [a.clutch_request for a in actions]
    assert any(requests)  # it clutched ...
    start = requests.index(True)
    released = requests.index(False, start)
    assert all(a.phase == "reach:ball" for a in actions[:released])  # ... while reaching
    # before the clutch it reached as far as was comfortable, coupled
    reach = actions[start].plan_position_m
    assert np.linalg.norm(reach[:2]) == pytest.approx(
        HandParameters().comfort_radius_m[1], abs=0.03
    )
    # after the clutch it pulled back, re-engaged with offset' = offset + (x_clutch − x_now),
    # and went on with the plan: the ball is now within comfortable reach
    assert np.linalg.norm(actions[released].plan_position_m[:2]) < np.linalg.norm(reach[:2]) - 0.1
    later = [a for a in actions[released:] if a.phase == "descend:ball"]
    assert later
    assert 0.3 <= np.linalg.norm(later[-1].plan_position_m[:2]) <= 0.78
    assert not any(requests[released:])


def test_bad_arguments() -> None:
    with pytest.raises(RobotError, match="aim 'telepathy' is not an Aim"):
        VirtualOperator(SCENARIO, aim="telepathy")  # type: ignore[arg-type]
    op = VirtualOperator(SCENARIO)
    with pytest.raises(RobotError, match="positions"):
        op.observe_remote(("ball",), np.zeros((2, 3)))
    with pytest.raises(RobotError, match="comfort_radius_m"):
        HandParameters(comfort_radius_m=(0.8, 0.3))


@pytest.mark.slow
def test_operator_completes_pick_and_place_through_the_locally_linear_mapping() -> None:
    """One process, no latency: local arm pushed by the operator and coupled to Φ⁻¹(remote),
    remote arm tracking Φ(local) (paper eq. 3). The remote gripper visits the remote cups
    in the operator's order and the ball ends on the goal cup."""
    s = SCENARIO
    L, R = SimulatedWorkspace(s.local), SimulatedWorkspace(s.remote)
    cl, cr = (
        ImpedanceController(PandaModel(s.local.base)),
        ImpedanceController(PandaModel(s.remote.base)),
    )
    phi = LocallyLinearMapping(s.local.positions_m, s.remote.positions_m)
    op = VirtualOperator(s, seed=0)
    monitor = TaskMonitor(s, R)
    local_monitor = TaskMonitor(s, L)
    for k in range(14000):
        el, er = cl.observe(L.read()), cr.observe(R.read())
        y, yd = phi.forward(el.position_m, el.linear_velocity)  # centre chosen locally
        x, xd = phi.backward(er.position_m, er.linear_velocity, center=phi.center)
        act = op.step(L.time_s, el)
        L.apply_external_wrench(act.wrench)
        L.set_gripper(act.gripper_closed)
        R.set_gripper(act.gripper_closed)
        L.write(
            cl.compute(CartesianTarget(x, xd, er.rotation, er.angular_velocity), ControlMode.TRACK)
        )
        R.write(
            cr.compute(CartesianTarget(y, yd, el.rotation, el.angular_velocity), ControlMode.TRACK)
        )
        L.step()
        R.step()
        if k % 20 == 0:
            st = monitor.update()
            local_monitor.update()
            if st.completed and act.done:
                break
    st = monitor.update()
    assert act.done
    assert st.completed, st
    assert st.visited == s.task.cups_in_order
    assert local_monitor.update().visited == s.task.cups_in_order
    assert st.completed_at_s is not None
    assert st.completed_at_s < 14.0


def test_hand_wrench_is_the_bounded_spring_damper_to_the_plan() -> None:
    """The scalar-maths wrench equals the formula written in numpy, bounded or not."""
    import pinocchio as pin

    from telemap.robot.rotations import matrix_from_quat
    from telemap.robot.types import CartesianState

    rng = np.random.default_rng(12)
    op = VirtualOperator(SCENARIO, seed=0)
    hp = op.hand
    for k in range(300):
        R = matrix_from_quat(rng.normal(size=4))
        ee = CartesianState.from_model(rng.normal(size=3), R, rng.normal(size=6), 0.0)
        op._R_ref = matrix_from_quat(rng.normal(size=4))
        op._plan_p[:] = ee.position_m + rng.normal(scale=[0.001, 0.05, 1.0][k % 3], size=3)
        op._plan_v[:] = rng.normal(size=3)
        op._plan_yaw, op._plan_yaw_rate = rng.uniform(-3, 3), rng.normal()
        f = hp.stiffness_npm * (op._plan_p - ee.position_m) + hp.damping_nspm * (
            op._plan_v - ee.linear_velocity
        )
        f *= min(1.0, hp.force_max_n / np.linalg.norm(f))
        e = pin.log3(pin.exp3(np.array([0.0, 0.0, op._plan_yaw])) @ op._R_ref @ R.T)
        w_plan = np.array([0.0, 0.0, op._plan_yaw_rate])
        m = hp.rot_stiffness_nmprad * e + hp.rot_damping_nmsprad * (w_plan - ee.angular_velocity)
        m *= min(1.0, hp.moment_max_nm / np.linalg.norm(m))
        np.testing.assert_allclose(op._wrench(ee), np.r_[f, m], rtol=1e-9, atol=1e-9)
