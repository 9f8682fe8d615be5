"""Robot benchmark: the cost of one 1 kHz control tick of a site.

Run ``python -m benchmarks.bench_robot`` (about half a minute). Prints a table and writes
``benchmarks/results/bench_robot.json``.

Target (issue 4): controller compute per tick (Pinocchio terms + impedance law) plus
mj_step of the arm <= 50 µs together, judged on CPU time (the machine is shared: wall
time includes waiting for a core; both are reported, with the load average) as the sum of
the two, each measured in its own tight loop (as the issue's reference figures are). The
two run in sequence, as in a control loop, are reported beside it: there Pinocchio and
MuJoCo evict each other's code and data from the CPU caches, and the sequence costs about
40 % more than the sum (44-48 µs on a quiet host here, up to 57 µs when the host is busy).
The law runs in C when ``telemap.robot._native`` is built (``robot.native.BACKEND``, printed;
the C module is the law only: observe and the target constructors are Python/Pinocchio);
the pure-Python reference law is timed beside it. Also reported: the pieces (Pinocchio
terms, the law, observe, compute), a whole simulated tick (read, observe, compute, write,
step) of the bare arm and of each scenario's workspace, the virtual operator and the task
monitor.
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable
from typing import Any

import mujoco
import numpy as np

from benchmarks._common import print_table, time_per_call_s, write_results
from telemap.robot import native
from telemap.robot.controller import ImpedanceController
from telemap.robot.gains import ImpedanceGains, SafetyLimits
from telemap.robot.law import impedance_law, impedance_law_python
from telemap.robot.model import Q_HOME, PandaModel
from telemap.robot.monitor import TaskMonitor
from telemap.robot.operator import VirtualOperator
from telemap.robot.scene import SCENARIOS, load_scenario
from telemap.robot.sim import SimulatedArm
from telemap.robot.target import CartesianTarget
from telemap.robot.types import ControlMode
from telemap.robot.world import SimulatedWorkspace

US = 1e6
TARGET_US = 50.0


def cpu_time_per_call_s(
    fn: Callable[[], object], *, repeat: int = 7, min_time_s: float = 0.2
) -> float:
    """Best over ``repeat`` rounds of the process CPU time per call of ``fn`` in [s].

    On a shared machine the wall time includes waiting for a core; the CPU time of this
    process does not, so its best round is the closest to the cost on an idle machine.
    """
    n = 1
    while True:
        t0 = time.process_time()
        for _ in range(n):
            fn()
        dt = time.process_time() - t0
        if dt >= min_time_s / 4 or n >= 1 << 24:
            break
        n *= 4
    n = max(1, int(n * min_time_s / max(dt, 1e-9) / 4))
    best = float("inf")
    for _ in range(repeat):
        t0 = time.process_time()
        for _ in range(n):
            fn()
        best = min(best, (time.process_time() - t0) / n)
    return best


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

    def law_python() -> None:
        impedance_law_python(
            q, dq, t.position_m, t.rotation, t.J, t.g, t.c,
            target.position_m, target.linear_velocity, target.rotation, target.angular_velocity,
            gains, limits, q_null=Q_HOME, tau_prev=tau_prev, twist=t.twist,
        )  # fmt: skip

    def control() -> None:
        ctl.observe(state)
        ctl.compute(target, ControlMode.TRACK)

    def control_then_step() -> None:  # the two in sequence, as in a loop (shared caches)
        ctl.observe(state)
        ctl.compute(target, ControlMode.TRACK)
        mujoco.mj_step(m_model, m_data)

    def arm_tick() -> None:
        ctl.observe(sim.read())
        sim.write(ctl.compute(target, ControlMode.TRACK))
        sim.step()

    m_model, m_data = sim.model, sim.data
    cases: dict[str, Callable[[], object]] = {
        "pinocchio_terms": lambda: model.compute(q, dq),
        "impedance_law": law,
        "impedance_law_python": law_python,
        "observe": lambda: ctl.observe(state),
        "controller_tick": control,
        "mj_step_arm": lambda: mujoco.mj_step(m_model, m_data),
        "controller_then_mj_step": control_then_step,
        "target_construction": lambda: CartesianTarget(
            target.position_m, target.linear_velocity, target.rotation
        ),
        "target_build": lambda: CartesianTarget.build(
            target.position_m, target.linear_velocity, target.quat_wxyz, target.angular_velocity
        ),
        "sim_arm_tick": arm_tick,
    }
    res: dict[str, float] = {}
    for key, fn in cases.items():
        res[f"{key}_us"] = time_per_call_s(fn, min_time_s=min_time_s) * US
        res[f"{key}_cpu_us"] = cpu_time_per_call_s(fn, min_time_s=min_time_s) * US
    for suffix in ("_us", "_cpu_us"):
        res[f"controller_plus_mj_step{suffix}"] = (
            res[f"controller_tick{suffix}"] + res[f"mj_step_arm{suffix}"]
        )
    labels = [
        ("pinocchio_terms", "Pinocchio FK + J + nle"),
        ("impedance_law", f"impedance_law ({native.BACKEND}, public API)"),
        ("impedance_law_python", "impedance_law_python (reference)"),
        ("observe", "controller observe"),
        ("controller_tick", "controller observe + compute"),
        ("mj_step_arm", "mj_step (arm)"),
        ("controller_plus_mj_step", "controller + mj_step (sum)"),
        ("controller_then_mj_step", "controller then mj_step (in sequence)"),
        ("target_construction", "CartesianTarget(...) constructor"),
        ("target_build", "CartesianTarget.build(...) (sites)"),
        ("sim_arm_tick", "whole arm tick (read..step)"),
    ]
    rows: list[list[Any]] = []
    for key, label in labels:
        verdict = ""
        if key == "controller_plus_mj_step":
            ok = res[f"{key}_cpu_us"] <= TARGET_US
            verdict = f"<= {TARGET_US:g} (CPU): {'yes' if ok else 'NO'}"
        rows.append([label, res[f"{key}_us"], res[f"{key}_cpu_us"], verdict])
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
    print_table(
        "Per-tick cost [µs]: wall (median of 7 rounds) and CPU time (best of 7 rounds)",
        ["what", "wall µs", "CPU µs", "target"],
        rows,
    )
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
    print(f"law backend: {native.BACKEND}" + (f" ({native.REASON})" if native.REASON else ""))
    res["law_backend_c"] = float(native.BACKEND == "c")
    res["meets_target"] = float(res["controller_plus_mj_step_cpu_us"] <= TARGET_US)
    res["in_sequence_within_target"] = float(res["controller_then_mj_step_cpu_us"] <= TARGET_US)
    write_results("bench_robot", res)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
