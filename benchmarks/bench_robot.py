"""Robot benchmark: the cost of one 1 kHz control tick of a site.

Run ``python -m benchmarks.bench_robot`` (about half a minute). Prints a table and writes
``benchmarks/results/bench_robot.json``.

Target (issue 4): controller compute per tick (Pinocchio terms + impedance law) plus
mj_step of the arm <= 50 µs together. Also reported: the pieces (Pinocchio terms, the pure
law, observe, compute), a whole simulated tick (read, observe, compute, write, step) of
the bare arm and of each scenario's workspace, the virtual operator and the task monitor.
"""

from __future__ import annotations

import argparse
import os
from typing import Any

import mujoco
import numpy as np

from benchmarks._common import print_table, time_per_call_s, write_results
from robot.controller import ImpedanceController
from robot.law import ImpedanceGains, SafetyLimits, impedance_law
from robot.model import Q_HOME, PandaModel
from robot.monitor import TaskMonitor
from robot.operator import VirtualOperator
from robot.scene import SCENARIOS, load_scenario
from robot.sim import SimulatedArm
from robot.types import CartesianTarget, ControlMode
from robot.world import SimulatedWorkspace

US = 1e6
TARGET_US = 50.0


def _controller_rows(min_time_s: float) -> tuple[list[list[Any]], dict[str, float]]:
    sim = SimulatedArm()
    model = PandaModel()
    ctl = ImpedanceController(model)
    state = sim.read()
    ee = ctl.observe(state)
    target = CartesianTarget(
        ee.position_m + np.array([0.02, -0.01, 0.01]),
        np.array([0.05, 0.0, 0.0]),
        ee.rotation,
        np.zeros(3),
    )
    q, dq = Q_HOME + 0.05, np.full(7, 0.1)
    t = model.compute(q, dq)
    gains, limits = ImpedanceGains(), SafetyLimits()
    tau_prev = t.g.copy()

    def law() -> None:
        impedance_law(
            q, dq, t.position_m, t.rotation, t.J, t.g, t.c,
            target.position_m, target.linear_velocity, target.rotation, target.angular_velocity,
            gains, limits, q_null=Q_HOME, tau_prev=tau_prev, twist=t.twist,
        )  # fmt: skip

    def control() -> None:
        ctl.observe(state)
        ctl.compute(target, ControlMode.TRACK)

    def arm_tick() -> None:
        ctl.observe(sim.read())
        sim.write(ctl.compute(target, ControlMode.TRACK))
        sim.step()

    m_model, m_data = sim.model, sim.data
    res = {
        "pinocchio_terms_us": time_per_call_s(lambda: model.compute(q, dq), min_time_s=min_time_s),
        "impedance_law_us": time_per_call_s(law, min_time_s=min_time_s),
        "observe_us": time_per_call_s(lambda: ctl.observe(state), min_time_s=min_time_s),
        "controller_tick_us": time_per_call_s(control, min_time_s=min_time_s),
        "mj_step_arm_us": time_per_call_s(
            lambda: mujoco.mj_step(m_model, m_data), min_time_s=min_time_s
        ),
        "target_construction_us": time_per_call_s(
            lambda: CartesianTarget(target.position_m, target.linear_velocity, target.rotation),
            min_time_s=min_time_s,
        ),
        "sim_arm_tick_us": time_per_call_s(arm_tick, min_time_s=min_time_s),
    }
    res = {k: v * US for k, v in res.items()}
    res["controller_plus_mj_step_us"] = res["controller_tick_us"] + res["mj_step_arm_us"]
    rows = [
        ["Pinocchio FK + J + g + nle", res["pinocchio_terms_us"], ""],
        ["impedance_law (pure)", res["impedance_law_us"], ""],
        ["controller observe", res["observe_us"], ""],
        ["controller observe + compute", res["controller_tick_us"], ""],
        ["mj_step (arm)", res["mj_step_arm_us"], ""],
        [
            "controller + mj_step",
            res["controller_plus_mj_step_us"],
            f"<= {TARGET_US:g}: {'yes' if res['controller_plus_mj_step_us'] <= TARGET_US else 'NO'}",  # noqa: E501
        ],
        ["CartesianTarget(...) per tick", res["target_construction_us"], ""],
        ["whole arm tick (read..step)", res["sim_arm_tick_us"], ""],
    ]
    return rows, res


def _scenario_costs(name: str, min_time_s: float) -> tuple[float, float, float]:
    """[µs] of a remote workspace tick (HOLD), of operator.step and of monitor.update."""
    s = load_scenario(name)
    sim = SimulatedWorkspace(s.remote)
    ctl = ImpedanceController(PandaModel(s.remote.base))
    ee = ctl.observe(sim.read())
    target = CartesianTarget(ee.position_m, rotation=ee.rotation)
    op = VirtualOperator(s, seed=0)
    mon = TaskMonitor(s, sim)

    def tick() -> None:
        ctl.observe(sim.read())
        sim.write(ctl.compute(target, ControlMode.HOLD))
        sim.step()

    tick_us = time_per_call_s(tick, min_time_s=min_time_s) * US
    op_us = time_per_call_s(lambda: op.step(sim.time_s, ee), min_time_s=min_time_s) * US
    mon_us = time_per_call_s(mon.update, min_time_s=min_time_s) * US
    return tick_us, op_us, mon_us


def _scenario_rows(min_time_s: float) -> tuple[list[list[Any]], dict[str, float]]:
    rows: list[list[Any]] = []
    res: dict[str, float] = {}
    for name in SCENARIOS[:3]:
        tick_us, op_us, mon_us = _scenario_costs(name, min_time_s)
        res[f"{name}_remote_tick_us"] = tick_us
        res[f"{name}_operator_step_us"] = op_us
        res[f"{name}_monitor_update_us"] = mon_us
        rows.append([name, tick_us, op_us, mon_us])
    return rows, res


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; ``--quick`` shortens every timing round."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="shorter timing rounds")
    args = parser.parse_args(argv)
    min_time_s = 0.05 if args.quick else 0.2
    rows, res = _controller_rows(min_time_s)
    print_table("Per-tick cost [µs] (median of 7 rounds)", ["what", "µs", "target"], rows)
    srows, sres = _scenario_rows(min_time_s)
    print_table(
        "Scenario workspaces (remote side) [µs]",
        ["scenario", "tick (read..step)", "operator.step", "monitor.update"],
        srows,
    )
    res.update(sres)
    res["target_us"] = TARGET_US
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    res["load_average_1min"] = load
    print(f"\n1-minute load average during the run: {load:.2f} on {os.cpu_count()} CPUs")
    res["meets_target"] = float(res["controller_plus_mj_step_us"] <= TARGET_US)
    write_results("bench_robot", res)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
