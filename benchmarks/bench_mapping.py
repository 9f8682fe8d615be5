"""Mapping benchmark: the paper's Table 1, scaling with N, and the ``neighbors`` experiment.

Run ``python -m benchmarks.bench_mapping`` (about two minutes on two cores; ``--quick`` for
short rounds). Prints tables and a MET/MISSED line per target, and writes
``benchmarks/results/bench_mapping.json`` (the verdicts under ``"targets"``).

Targets (issue 2): locally linear forward and backward <= 10 µs per call with cached
charts and <= 100 µs including a rebuild after an object moved (N = 5); batch >= 1 M
points/s; diffeomorphic learning <= 100 ms, forward <= 50 µs, backward <= 500 µs, mean
error <= 2.7 mm. The paper's Table 1: locally linear 0 / 1 ms / 1 ms / 0; diffeomorphic
558 ms / 3 ms / 25 ms / 2.7 mm.
"""

from __future__ import annotations

import argparse
import os
import time
from typing import Any

import numpy as np

from benchmarks._common import print_table, time_per_call_s, write_results
from telemap.mapping import (
    DiffeomorphicMapping,
    DirectMapping,
    LocallyLinearMapping,
    Mapping,
    MappingError,
)
from telemap.mapping.base import FloatArray
from telemap.mapping.examples import paper_objects, random_objects

US = 1e6


def _mean_error(m: Mapping, X: np.ndarray, Y: np.ndarray) -> float:
    return float(np.linalg.norm(m.forward_batch(X) - Y, axis=1).mean())


def _build_time_s(make: Any, repeat: int = 5) -> float:
    """Best wall time [s] of ``repeat`` calls of ``make``."""
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter_ns()
        make()
        best = min(best, (time.perf_counter_ns() - t0) * 1e-9)
    return float(best)


def _valid_config(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A seeded random configuration the global locally linear mapping accepts."""
    rng = np.random.default_rng(seed)
    for _ in range(10_000):
        X, Y = random_objects(n, rng, 0.01)
        try:
            LocallyLinearMapping(X, Y)
        except MappingError:
            continue
        return X, Y
    raise RuntimeError(f"no valid configuration with N={n}")


def _timings(
    name: str, m: Mapping, X: np.ndarray, Y: np.ndarray, learn_s: float, min_time_s: float
) -> dict[str, Any]:
    rng = np.random.default_rng(0)
    x = X.mean(axis=0) + rng.normal(0.0, 0.05, 3)
    xd = rng.normal(0.0, 0.1, 3)
    y, yd = m.forward(x, xd, center=0)
    # Table 1 times Φ(x) and Φ⁻¹(y) on positions; the sites also map velocities
    fwd = time_per_call_s(lambda: m.forward(x, None, 0), min_time_s=min_time_s)
    bwd = time_per_call_s(lambda: m.backward(y, None, 0), min_time_s=min_time_s)
    fwd_v = time_per_call_s(lambda: m.forward(x, xd, 0), min_time_s=min_time_s)
    bwd_v = time_per_call_s(lambda: m.backward(y, yd, 0), min_time_s=min_time_s)
    return {
        "mapping": name,
        "n": len(X),
        "learning_ms": learn_s * 1e3,
        "forward_us": fwd * US,
        "backward_us": bwd * US,
        "forward_with_velocity_us": fwd_v * US,
        "backward_with_velocity_us": bwd_v * US,
        "mean_error_mm": _mean_error(m, X, Y) * 1e3,
    }


def table1(min_time_s: float) -> list[dict[str, Any]]:
    """The paper's Table 1 on its setup (five objects per side), plus N = 10 and 20."""
    rows = []
    for n in (5, 10, 20):
        X, Y = paper_objects() if n == 5 else _valid_config(n, seed=n)
        ll = LocallyLinearMapping(X, Y)
        rows.append(
            _timings(
                "locally linear",
                ll,
                X,
                Y,
                _build_time_s(lambda X=X, Y=Y: LocallyLinearMapping(X, Y).forward(X[0], None, 0)),
                min_time_s,
            )
        )
        dm = DiffeomorphicMapping(X, Y)
        row = _timings("diffeomorphic", dm, X, Y, dm.learning_time_s, min_time_s / 2)
        row["kernels"] = dm.n_kernels
        row["residual_mm"] = dm.residual_error_m * 1e3
        rows.append(row)
        rows.append(
            _timings(
                "direct",
                DirectMapping(X, Y),
                X,
                Y,
                _build_time_s(lambda X=X, Y=Y: DirectMapping(X, Y)),
                min_time_s,
            )
        )
    return rows


def _ll_row(n: int, min_time_s: float) -> dict[str, Any]:
    X, Y = paper_objects() if n == 5 else _valid_config(n, seed=n)
    m = LocallyLinearMapping(X, Y)
    x = X[1] + 0.02
    m.forward(x)
    y, _ = m.forward(x, center=1)
    # one remote object moves a little before every update (tracked objects)
    moved = [Y.copy() for _ in range(64)]
    for k, Yk in enumerate(moved):
        Yk[n - 1] += 1e-3 * np.array([np.cos(k), np.sin(k), 0.0])

    def forward_center() -> None:
        m.forward(x, None, 1)

    def forward_hysteresis() -> None:
        m.forward(x)

    def backward_center() -> None:
        m.backward(y, None, 1)

    P = np.random.default_rng(1).uniform(X.min(0) - 0.1, X.max(0) + 0.1, (100_000, 3))
    Q = m.forward_batch(P, 1)
    batch_fwd_s = _build_time_s(lambda: m.forward_batch(P, 1), repeat=3)
    batch_bwd_s = _build_time_s(lambda: m.backward_batch(Q, 1), repeat=3)
    batch_nearest_s = _build_time_s(lambda: m.forward_batch(P), repeat=3)
    return {
        "n": n,
        "forward_center_us": time_per_call_s(forward_center, min_time_s=min_time_s) * US,
        "forward_hysteresis_us": time_per_call_s(forward_hysteresis, min_time_s=min_time_s) * US,
        "backward_center_us": time_per_call_s(backward_center, min_time_s=min_time_s) * US,
        "update_and_forward_us": _rebuild_time_s(X, Y, x, "Y", moved, min_time_s) * US,
        "batch_forward_Mpts_s": len(P) / batch_fwd_s / 1e6,
        "batch_backward_Mpts_s": len(P) / batch_bwd_s / 1e6,
        "batch_nearest_centre_Mpts_s": len(P) / batch_nearest_s / 1e6,
    }


def _rebuild_time_s(
    X: FloatArray,
    Y: FloatArray,
    x: FloatArray,
    side: str,
    sets: list[FloatArray],
    min_time_s: float,
) -> float:
    """Time of ``update`` (cycling through ``sets`` on ``side``) + ``forward`` [s]."""
    m = LocallyLinearMapping(X, Y)
    m.forward(x, None, 1)
    counter = iter(range(1 << 62))

    def rebuild() -> None:
        new = sets[next(counter) % len(sets)]
        if side == "X":
            m.update(X=new)
        else:
            m.update(Y=new)
        m.forward(x, None, 1)

    return time_per_call_s(rebuild, min_time_s=min_time_s)


def rebuild_cases(min_time_s: float, tracked_us: float) -> list[dict[str, Any]]:
    """update + forward at N = 5 for several kinds of object motion: ``tracked_us``, the
    target's case (one object moving 1 mm per update, measured by :func:`_ll_row`), first,
    then the others, which show the range.

    Small moves reuse projections and chart certificates (``mapping/_charts.py``); a jump,
    or noise on every object (the centre and axis objects move too), falls back to the
    exact check, and a fresh construction shares nothing.
    """
    X, Y = paper_objects()
    x = X[1] + 0.02
    rng = np.random.default_rng(3)
    ring = np.array([[np.cos(k), np.sin(k), 0.0] for k in range(64)])

    jumps = [Y.copy() for _ in range(64)]
    for k, Yk in enumerate(jumps):
        Yk[-1] += 3e-2 * ring[k]
    noisy_y = [Y + rng.normal(0, 1e-3, Y.shape) for _ in range(64)]
    noisy_x = [X + rng.normal(0, 1e-3, X.shape) for _ in range(64)]
    cases = [
        ("one remote object jumps 3 cm", "Y", jumps),
        ("every remote object moves (1 mm noise)", "Y", noisy_y),
        ("every local object moves (1 mm noise)", "X", noisy_x),
    ]
    rows = [{"case": "one remote object moves 1 mm", "us": tracked_us}]
    rows += [
        {"case": label, "us": _rebuild_time_s(X, Y, x, side, sets, min_time_s) * US}
        for label, side, sets in cases
    ]
    fresh = time_per_call_s(
        lambda: LocallyLinearMapping(X, Y).forward(x, None, 1), min_time_s=min_time_s
    )
    rows.append({"case": "fresh construction + forward", "us": fresh * US})
    return rows


def locally_linear_details(min_time_s: float) -> list[dict[str, Any]]:
    """Per-call costs of the locally linear mapping: centre modes, rebuilds, batch."""
    return [_ll_row(n, min_time_s) for n in (5, 10, 20)]


def target_verdicts(t1: list[dict[str, Any]], ll: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Each issue 2 target with the measured value (N = 5) and whether it is met."""
    ll5 = next(r for r in ll if r["n"] == 5)
    dm5 = next(r for r in t1 if r["mapping"] == "diffeomorphic" and r["n"] == 5)
    checks = [  # (what, value, limit, unit, met when value <= limit)
        ("locally linear forward, cached charts", ll5["forward_center_us"], 10.0, "µs", True),
        ("locally linear backward, cached charts", ll5["backward_center_us"], 10.0, "µs", True),
        (
            "locally linear update + forward (rebuild)",
            ll5["update_and_forward_us"],
            100.0,
            "µs",
            True,
        ),
        ("locally linear batch forward", ll5["batch_forward_Mpts_s"], 1.0, "M points/s", False),
        ("locally linear batch backward", ll5["batch_backward_Mpts_s"], 1.0, "M points/s", False),
        ("diffeomorphic learning", dm5["learning_ms"], 100.0, "ms", True),
        ("diffeomorphic forward", dm5["forward_us"], 50.0, "µs", True),
        ("diffeomorphic backward", dm5["backward_us"], 500.0, "µs", True),
        ("diffeomorphic mean error", dm5["mean_error_mm"], 2.7, "mm", True),
    ]
    return [
        {
            "target": what,
            "value": value,
            "limit": limit,
            "unit": unit,
            "at_most": at_most,
            "met": bool(value <= limit if at_most else value >= limit),
        }
        for what, value, limit, unit, at_most in checks
    ]


def neighbors_experiment(configs: int, ks: tuple[int, ...]) -> list[dict[str, Any]]:
    """Fraction of random configurations that map, globally and with ``neighbors=K``.

    Local objects uniform in a 0.6 m cube; remote = local + Gaussian noise of σ = 1, 2, 3,
    4, 5 cm per coordinate; ``configs`` configurations per (N, σ).
    """
    rows = []
    for n in (5, 6, 8, 10, 12, 15, 20, 25, 30):
        counts = {"global": 0, **{f"K={k}": 0 for k in ks}}
        total = 0
        for noise_cm in (1, 2, 3, 4, 5):
            rng = np.random.default_rng(1000 * n + noise_cm)
            for _ in range(configs):
                X, Y = random_objects(n, rng, noise_cm / 100)
                total += 1
                for label, k in (("global", None), *((f"K={k}", k) for k in ks)):
                    try:
                        LocallyLinearMapping(X, Y, neighbors=k)
                    except MappingError:
                        continue
                    counts[label] += 1
        rows.append({"n": n, "configs": total, **{k: v / total for k, v in counts.items()}})
    return rows


def main() -> int:
    """Run every part, print the tables, write the JSON."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="short timing rounds, few configs")
    args = parser.parse_args()
    min_time_s = 0.02 if args.quick else 0.1
    configs = 4 if args.quick else 40
    ks = (5, 8)

    t1 = table1(min_time_s)
    print_table(
        "Table 1 (paper: locally linear 0 / 1 ms / 1 ms / 0 mm; "
        "diffeomorphic 558 ms / 3 ms / 25 ms / 2.7 mm)",
        [
            "mapping",
            "N",
            "learning [ms]",
            "forward [µs]",
            "backward [µs]",
            "fwd+vel [µs]",
            "bwd+vel [µs]",
            "mean error [mm]",
        ],
        [
            [
                r["mapping"],
                r["n"],
                r["learning_ms"],
                r["forward_us"],
                r["backward_us"],
                r["forward_with_velocity_us"],
                r["backward_with_velocity_us"],
                r["mean_error_mm"],
            ]
            for r in t1
        ],
    )
    ll = locally_linear_details(min_time_s)
    print_table(
        "Locally linear per call (targets N=5: <= 10 µs cached, <= 100 µs with rebuild, "
        ">= 1 M points/s batch)",
        [
            "N",
            "fwd centre [µs]",
            "fwd hysteresis [µs]",
            "bwd centre [µs]",
            "update+fwd [µs]",
            "batch fwd [M/s]",
            "batch bwd [M/s]",
            "batch nearest [M/s]",
        ],
        [
            [
                r["n"],
                r["forward_center_us"],
                r["forward_hysteresis_us"],
                r["backward_center_us"],
                r["update_and_forward_us"],
                r["batch_forward_Mpts_s"],
                r["batch_backward_Mpts_s"],
                r["batch_nearest_centre_Mpts_s"],
            ]
            for r in ll
        ],
    )
    ll5 = next(r for r in ll if r["n"] == 5)
    cases = rebuild_cases(min_time_s, ll5["update_and_forward_us"])
    print_table(
        "Locally linear rebuild + forward, N = 5, by kind of motion",
        ["case", "update+fwd [µs]"],
        [[r["case"], r["us"]] for r in cases],
    )
    verdicts = target_verdicts(t1, ll)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"\nIssue 2 targets, N = 5 (1-minute load average {load:.2f} on {os.cpu_count()} CPUs)")
    for v in verdicts:
        sign = "<=" if v["at_most"] else ">="
        print(
            f"  {'MET   ' if v['met'] else 'MISSED'} {v['target']}: {v['value']:.4g} {v['unit']} "
            f"(target {sign} {v['limit']:g} {v['unit']})"
        )
    nb = neighbors_experiment(configs, ks)
    print_table(
        "Fraction of random configurations that map (remote = local + 1-5 cm noise)",
        ["N", "configs", "global", *(f"neighbors={k}" for k in ks)],
        [[r["n"], r["configs"], r["global"], *(r[f"K={k}"] for k in ks)] for r in nb],
    )
    write_results(
        "bench_mapping",
        {
            "table1": t1,
            "locally_linear": ll,
            "rebuild_cases_n5": cases,
            "targets": verdicts,
            "load_average_1min": load,
            "neighbors": nb,
        },
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
