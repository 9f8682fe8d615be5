"""The machine's own floor under the soak: a fixed computation paced at 1 kHz, nothing else.

``benchmarks/bench_soak.py`` holds the sites to ≤ 0.1 % late ticks (issue 11). This
measures what the machine allows any loop of the same shape: two processes, as ``telemap
demo --realtime`` runs the sites (each pinned to its own CPU, SCHED_FIFO 80, memory
locked, the CPUs' wake-up latency held at 0 µs, timer slack 1 µs, paced by the sites'
:class:`telemap.rate.RateLimiter`), each doing a fixed amount of work a tick — ``mj_step``
of the bare Panda model, repeated as many times as takes ``--work-ms`` (the sites' tick
work) at start — and no Python between the steps, no Zenoh, no other thread, no GIL to
share. A late tick here is the machine's: its timer, its scheduler or its host. Each is
counted under its cause (:mod:`telemap.core.late_ticks`), beside the host's steal time
over the run.

    python -m benchmarks.bench_machine [--duration 600] [--work-ms 0.45]
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import time
from typing import Any

from benchmarks._common import host_steal_s, print_table, write_results

WARMUP_S = 3.0
"""As the sites' loop: the first seconds are left out of the late-tick count."""


def _worker(cpu: int, duration_s: float, work_ms: float) -> dict[str, Any]:
    import mujoco

    from telemap.core.late_ticks import LateTickCauses
    from telemap.rate import RateLimiter, tighten_timer_slack
    from telemap.realtime import enter_realtime, leave_realtime, pin_to_cpu
    from telemap.robot.mjcf import panda_spec

    pin_to_cpu(cpu)
    model = panda_spec().compile()
    data = mujoco.MjData(model)
    status = enter_realtime()  # before sizing the work: nothing else runs on this CPU then
    batches = []
    for _ in range(10):
        t0 = time.perf_counter_ns()
        for _ in range(100):
            mujoco.mj_step(model, data)
        batches.append((time.perf_counter_ns() - t0) / 100 * 1e-6)
    step_ms = min(batches)  # the undisturbed cost
    steps = max(1, round(work_ms / step_ms))
    tighten_timer_slack()
    rate, causes = RateLimiter(1000.0), LateTickCauses()
    n = round(duration_s * 1000)
    warmup = round(WARMUP_S * 1000)
    late = streak = longest = 0
    work_max_ms = 0.0
    for k in range(n):
        start = time.monotonic_ns()
        causes.tick_started(start)
        for _ in range(steps):
            mujoco.mj_step(model, data)
        work_max_ms = max(work_max_ms, (time.monotonic_ns() - start) * 1e-6)
        causes.tick_ended()
        timing = rate.sleep()
        if timing.slack_ns < 0:
            streak += 1
            if k >= warmup:
                late += 1
                longest = max(longest, streak)
                causes.late(time.monotonic_ns(), rate.period_ns)
        else:
            streak = 0
    leave_realtime()
    return {
        "cpu": cpu,
        "realtime": status.as_dict(),
        "mj_step_ms": step_ms,
        "steps_per_tick": steps,
        "ticks_after_warmup": n - warmup,
        "late_after_warmup": late,
        "late_fraction": late / max(n - warmup, 1),
        "longest_streak_after_warmup": longest,
        "work_max_ms": work_max_ms,
        "causes": dict(causes.counts),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=600.0, help="seconds")
    parser.add_argument("--work-ms", type=float, default=0.45, help="work per tick [ms]")
    args = parser.parse_args()
    cpus = sorted(os.sched_getaffinity(0))[:2]
    steal0 = host_steal_s()
    ctx = mp.get_context("spawn")
    with ctx.Pool(len(cpus)) as pool:
        jobs = [pool.apply_async(_worker, (c, args.duration, args.work_ms)) for c in cpus]
        rows = [j.get() for j in jobs]
    steal = host_steal_s() - steal0
    print_table(
        f"the machine alone: {len(rows)} paced loops, {args.work_ms} ms of mj_step a tick at "
        f"1 kHz, {args.duration:.0f} s (the soak's targets: <= 0.1 % late, streak <= 5)",
        ["cpu", "mj_step ms", "steps", "late after 3 s", "fraction", "longest streak",
         "work max ms", "late ticks by cause"],
        [[r["cpu"], r["mj_step_ms"], r["steps_per_tick"],
          f"{r['late_after_warmup']}/{r['ticks_after_warmup']}",
          f"{100 * r['late_fraction']:.3f} %", r["longest_streak_after_warmup"],
          r["work_max_ms"], " ".join(f"{k} {v}" for k, v in r["causes"].items() if v)]
         for r in rows],
    )  # fmt: skip
    print(f"host steal during the run: {steal:.2f} s of CPU")
    for r in rows:
        if r["realtime"]["problems"]:
            print(f"cpu {r['cpu']}: realtime refused: {r['realtime']['problems']}")
    name = "bench_machine" if args.duration >= 600 else "bench_machine_short"
    write_results(
        name,
        {"duration_s": args.duration, "work_ms": args.work_ms, "host_steal_s": steal,
         "loops": rows},
    )  # fmt: skip


if __name__ == "__main__":
    main()
