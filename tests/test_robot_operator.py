"""The virtual operator: minimum-jerk plans, gripper timing, felt coupling, settling on the
delayed remote view (direct mapping), clutching, a single-process teleoperation of scenario
1 through the locally linear mapping, and a lockstep trial of the direct mapping that
clutches."""

from __future__ import annotations

import argparse
import json
from collections import deque
from collections.abc import Callable
from pathlib import Path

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
from telemap.robot.types import CartesianState, ControlMode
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


View = Callable[[float, CartesianState], tuple[np.ndarray, np.ndarray]]
"""What the operator is shown of the remote end effector at (time [s], local TCP state):
(position [m], velocity [m/s]) as the local site would receive it."""


def _drive_free(
    op: VirtualOperator,
    sim: SimulatedWorkspace,
    seconds: float,
    mode: ControlMode = ControlMode.FREE,
    view: View | None = None,
) -> list[OperatorAction]:
    ctl = ImpedanceController(PandaModel(sim.ws.base))
    ee0 = ctl.observe(sim.read())
    hold = CartesianTarget(ee0.position_m, rotation=ee0.rotation)
    actions = []
    for _ in range(int(seconds / sim.dt_s)):
        ee = ctl.observe(sim.read())
        if view is not None:
            op.observe_remote_ee(*view(sim.time_s, ee))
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


def _delayed_view(delay_s: float, bias_m: np.ndarray | None = None) -> View:
    """The remote TCP following the local one exactly (offset 0), seen ``delay_s`` late,
    displaced by ``bias_m`` (e.g. a remote arm that hangs low)."""
    past: deque[tuple[np.ndarray, np.ndarray]] = deque()
    bias = np.zeros(3) if bias_m is None else bias_m

    def view(time_s: float, ee: CartesianState) -> tuple[np.ndarray, np.ndarray]:
        past.append((ee.position_m + bias, ee.linear_velocity.copy()))
        while len(past) > round(delay_s / 1e-3) + 1:
            past.popleft()
        return past[0]

    return view


def _direct_operator() -> VirtualOperator:
    op = VirtualOperator(SCENARIO, seed=0, aim=Aim.REMOTE_VIEW)
    remote = SCENARIO.remote
    op.observe_remote(remote.object_ids, remote.positions_m, offset_m=np.zeros(3))
    return op


def _moving(actions: list[OperatorAction]) -> np.ndarray:
    """Per tick: the hand's plan moved since the tick before."""
    plan = np.array([a.plan_position_m for a in actions])
    return np.r_[False, np.linalg.norm(np.diff(plan, axis=0), axis=1) > 1e-9]


def test_the_direct_operator_settles_on_the_delayed_view_not_on_its_own_arm() -> None:
    """The remote hangs 12 mm low, seen 20 ms late: the hand grasps when the *seen* TCP is
    at the ball (its own arm 12 mm above), after a correction that waited a reaction time."""
    sim = SimulatedWorkspace(SCENARIO.local)
    op = _direct_operator()
    bias = np.array([0.0, 0.0, -0.012])
    seen: list[np.ndarray] = []
    base_view = _delayed_view(0.02, bias)

    def view(time_s: float, ee: CartesianState) -> tuple[np.ndarray, np.ndarray]:
        y, v = base_view(time_s, ee)
        seen.append(y)
        return y, v

    actions = _drive_free(op, sim, 8.0, view=view)
    phases = [a.phase for a in actions]
    k = phases.index("grasp:ball")  # the tick the gripper closes
    ball = SCENARIO.remote.object("ball").position_m
    hand = op.hand
    assert np.linalg.norm(seen[k] - ball) < hand.settle_tolerance_m + 0.003
    tcp = actions[k].plan_position_m  # the hand's plan: where its arm is held
    assert tcp[2] - ball[2] == pytest.approx(0.012, abs=0.004)
    # descend: a move to the ball, a wait (the arm seen short), then a correction
    moving = _moving(actions)
    descend = [i for i, p in enumerate(phases) if p == "descend:ball"]
    runs = np.flatnonzero(np.diff(moving[descend].astype(int)))  # where moving toggles
    starts, ends = runs[::2] + 1, runs[1::2] + 1  # first move: starts[0]..ends[0]
    assert len(starts) >= 2  # moved, waited, corrected
    waited_s = (starts[1] - ends[0]) * sim.dt_s
    assert waited_s >= 0.5 * hand.reaction_s  # the shortest reaction time it draws
    # the reach before it was within the loose view tolerance (12 mm < 20 mm): no correction
    reach = [i for i, p in enumerate(phases) if p == "reach:ball"]
    assert np.count_nonzero(np.diff(moving[reach].astype(int)) > 0) == 1


def test_the_direct_operator_does_not_finish_a_move_while_the_view_lags_far_behind() -> None:
    """Shown a remote that does not follow (stalled at the start), the hand keeps
    correcting toward the ball; shown one that follows 20 ms late, it goes on."""
    stalled: list[np.ndarray] = []

    def frozen(time_s: float, ee: CartesianState) -> tuple[np.ndarray, np.ndarray]:
        if not stalled:
            stalled.append(ee.position_m.copy())
        return stalled[0], np.zeros(3)

    after = {}
    for name, view in (("frozen", frozen), ("following", _delayed_view(0.02))):
        sim = SimulatedWorkspace(SCENARIO.local)
        op = _direct_operator()
        actions = _drive_free(op, sim, 3.0, view=view)
        after[name] = actions
    assert {a.phase for a in after["frozen"]} == {"reach:ball"}
    assert after["following"][-1].phase != "reach:ball"
    # the corrections pushed the hand beyond the ball, away from the stalled view
    aim = SCENARIO.remote.object("ball").position_m + np.array([0, 0, HandParameters().hover_m])
    away = aim - stalled[0]
    past = after["frozen"][-1].plan_position_m - aim
    assert float(past @ away) / np.linalg.norm(away) > 0.03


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
    # before the clutch it reached as far as was comfortable, coupled: the local task's
    # extent (the cups) grown by the comfort margin
    hand = HandParameters()
    reach = actions[start].plan_position_m
    x_far = SCENARIO.local.positions_m[:, 0].max() + hand.comfort_margin_m
    assert reach[0] == pytest.approx(x_far, abs=0.01)
    # after the clutch it pulled back, re-engaged with offset' = offset + (x_clutch − x_now),
    # and went on with the plan: the ball is now within comfortable reach
    assert actions[released].plan_position_m[0] < reach[0] - 0.1
    later = [a for a in actions[released:] if a.phase == "descend:ball"]
    assert later
    assert 0.3 <= np.linalg.norm(later[-1].plan_position_m[:2]) <= 0.78
    assert later[-1].plan_position_m[0] <= x_far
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
        f *= min(1.0, float(hp.force_max_n / np.linalg.norm(f)))
        e = pin.log3(pin.exp3(np.array([0.0, 0.0, op._plan_yaw])) @ op._R_ref @ R.T)
        w_plan = np.array([0.0, 0.0, op._plan_yaw_rate])
        m = hp.rot_stiffness_nmprad * e + hp.rot_damping_nmsprad * (w_plan - ee.angular_velocity)
        m *= min(1.0, float(hp.moment_max_nm / np.linalg.norm(m)))
        np.testing.assert_allclose(op._wrench(ee), np.r_[f, m], rtol=1e-9, atol=1e-9)


@pytest.mark.slow
def test_a_lockstep_trial_of_the_direct_mapping_clutches_and_completes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Real processes (router, both sites, lockstep, 20 ms each way), scene C3 cut to its
    second valve, which lies 5 cm beyond the operator's comfortable reach: the direct
    mapping's operator clutches, and turns the valve."""
    from telemap.cli.experiment import trial
    from telemap.cli.experiment.sweep import build_sweep

    c3 = (Path(__file__).parents[1] / "robot" / "scenes" / "valves-c3.toml").read_text()
    scene = tmp_path / "valve-2.toml"
    whole = 'valves = ["valve_1", "valve_2", "valve_3", "valve_4"]'
    assert whole in c3
    scene.write_text(c3.replace(whole, 'valves = ["valve_2"]'))
    parse = trial.demo_args
    monkeypatch.setattr(
        trial, "demo_args", lambda config, record: _with_scene(parse(config, record), scene)
    )
    sweep = build_sweep({
        "settle": "0.2s", "latency": ["20ms"], "time_limit": {"valves-c3": "30s"},
        "grid": [{"scenarios": ["valves-c3"], "mappings": ["direct"]}],
    })  # fmt: skip
    (config,) = sweep.trials
    row = trial.run_trial(config, tmp_path)
    assert row["success"], row
    assert row["clutches"] >= 1
    summary = json.loads((trial.trial_dir(tmp_path, config, False) / "summary.json").read_text())
    assert summary["task"]["visited"] == ["valve_2"]  # the cut scene ran


def _with_scene(args: argparse.Namespace, scene: Path) -> argparse.Namespace:
    return argparse.Namespace(**{**vars(args), "scenario": str(scene)})
