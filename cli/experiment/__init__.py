"""``telemap experiment``: a sweep of trials, their rows, statistics, figures and report.

``telemap experiment SWEEP.toml --out DIR`` (or the grid given by flags, or ``--quick``)
runs every trial of the sweep that ``DIR`` does not hold yet — in a local pool of trial
processes, or as Ray tasks with ``--ray`` — appending each finished one to
``DIR/trials.parquet`` and ``.csv``; then writes ``DIR/summary.json`` (per cell: mean,
std, 95 % CI, success rate), the figures and ``DIR/report.md``/``report.html``.

Modules: :mod:`.sweep` (the grid, validated), :mod:`.trial` (one trial → one row),
:mod:`.executors` (pool, Ray), :mod:`.store` (resume), :mod:`.stats`, :mod:`.report`.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from telemap.errors import ConfigError
from telemap.signals import interrupt_on_signals


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``telemap experiment``."""
    parser.add_argument("sweep", nargs="?", type=Path, help="sweep file (experiments/*.toml)")
    parser.add_argument("--out", type=Path, default=None, help="output directory (resumable)")
    parser.add_argument("--quick", action="store_true", help="1 scenario, 2 latencies, 2 trials")
    parser.add_argument("--seed", type=int, default=None, help="base seed of the trials")
    parser.add_argument("--trials", type=int, default=None, help="trials (seeds) per cell")
    parser.add_argument(
        "--clock", default=None,
        help="lockstep (default: deterministic, rows independent of the load) or realtime",
    )  # fmt: skip
    g = parser.add_argument_group("grid without a sweep file (comma-separated lists)")
    g.add_argument("--scenario", default=None, help="e.g. pick-and-place,valves-c1")
    g.add_argument("--mapping", default=None, help="e.g. locally-linear,direct")
    g.add_argument("--latency", default=None, help="one-way, both directions, e.g. 0ms,50ms")
    g.add_argument("--latency-l2r", default=None, help="local to remote only, e.g. 20ms")
    g.add_argument("--latency-r2l", default=None, help="remote to local only, e.g. 80ms")
    g.add_argument("--jitter", default=None, help="e.g. 0ms,5ms")
    g.add_argument("--loss", default=None, help="e.g. 0%%,5%%")
    g.add_argument(
        "--layer", "--passivity", dest="layer", default=None,
        help="stability layer: none (the plain coupling), tdpa (time domain passivity), "
        "tdpa-damper (a damper at its remote too), or a list: none,tdpa",
    )  # fmt: skip
    g = parser.add_argument_group("execution")
    g.add_argument(
        "--workers",
        type=int,
        default=None,
        help="trials at once (default: the cores, or cores / 2 with --clock realtime)",
    )
    g.add_argument(
        "--ray", default=None, metavar="auto|ADDRESS|local",
        help="run each trial as a Ray task (pip install 'telemap[cluster]')",
    )  # fmt: skip
    g.add_argument("--record", action="store_true", help="record the first trial of each cell")
    g.add_argument("--no-report", action="store_true", help="no figures and report")


_AXIS_FLAGS = {
    "scenario": "scenarios", "mapping": "mappings", "latency": "latency",
    "latency_l2r": "latency_l2r", "latency_r2l": "latency_r2l", "jitter": "jitter",
    "loss": "loss", "layer": "layers",
}  # fmt: skip


def sweep_of(args: argparse.Namespace) -> Any:
    """The validated sweep the command line asks for.

    Each flag's values are checked first, so that a bad one is refused naming the flag
    (``--loss: '150%' is outside [0, 1]``), not the grid key it becomes.
    """
    from telemap.cli.experiment.sweep import (
        AXIS_VALUE,
        QUICK,
        SETTING_VALUE,
        build_sweep,
        load_sweep,
    )

    overrides: dict[str, Any] = {}
    for flag in ("seed", "trials", "clock"):
        if getattr(args, flag) is not None:
            overrides[flag] = SETTING_VALUE[flag](getattr(args, flag), f"--{flag}")
    grid: dict[str, list[str]] = {}
    for flag, axis in _AXIS_FLAGS.items():
        if getattr(args, flag) is not None:
            grid[axis] = [v.strip() for v in getattr(args, flag).split(",")]
            for value in grid[axis]:
                AXIS_VALUE[axis](value, "--" + flag.replace("_", "-"))
    if sum((args.sweep is not None, args.quick, bool(grid))) > 1:
        raise ConfigError("give a sweep file, --quick, or grid flags (--scenario, ...), not two")
    if args.sweep is not None:
        return load_sweep(args.sweep, overrides)
    if args.quick:
        return build_sweep({**QUICK, **overrides}, "--quick")
    return build_sweep({"name": "flags", "grid": [grid], **overrides}, "flags")


def _open_store(out: Path) -> Any:
    """The :class:`~.store.TrialStore` of ``--out``, creating the directory.

    Raises:
        ConfigError: The directory cannot be created, or its ``trials.parquet`` read.
    """
    from telemap.cli.experiment.store import TrialStore

    try:
        return TrialStore(out)
    except OSError as exc:
        raise ConfigError(
            f"--out {str(out)!r}: cannot create the directory or read its trials "
            f"({exc.strerror or exc})"
        ) from None
    except ValueError as exc:  # pyarrow's ArrowInvalid: not a Parquet file
        why = " ".join(str(exc).split())
        raise ConfigError(f"--out {str(out)!r}: cannot read its trials.parquet ({why})") from None


def run(args: argparse.Namespace) -> int:
    """Run the sweep; 0 when every trial has a row, 1 if some failed to run, 130 on Ctrl-C."""
    from tqdm import tqdm

    from telemap.cli.experiment.executors import (
        check_ray_address,
        default_workers,
        run_local,
        run_ray,
    )
    from telemap.cli.experiment.stats import write_summary

    if args.out is None:
        raise ConfigError("--out DIR is required (where the trials and the report go)")
    if args.out.exists() and not args.out.is_dir():
        raise ConfigError(f"--out {str(args.out)!r}: exists and is not a directory")
    if args.workers is not None and args.workers < 1:
        raise ConfigError(f"--workers {args.workers}: must be at least 1 (trials at once)")
    if args.ray is not None:
        check_ray_address(args.ray)
    sweep = sweep_of(args)
    store = _open_store(args.out)  # the first thing written: after every check
    todo = [t for t in sweep.trials if t["key"] not in store]
    done_before = len(sweep.trials) - len(todo)
    workers = args.workers or default_workers(sweep.clock)
    where = f"Ray ({args.ray})" if args.ray else f"{workers} local workers"
    print(
        f"telemap experiment: {sweep.name}: {len(sweep.cells)} cells, {len(sweep.trials)} "
        f"trials ({done_before} done, {len(todo)} to run on {where}; clock {sweep.clock})",
        file=sys.stderr,
    )
    bar = tqdm(total=len(todo), unit="trial", file=sys.stderr, mininterval=1.0, smoothing=0.1)
    counts = {"ok": 0, "done": 0, "errors": 0}

    def on_row(row: dict[str, Any]) -> None:
        store.append(row)
        counts["done"] += 1
        counts["ok"] += bool(row["success"])
        bar.set_postfix_str(f"success {counts['ok']}/{counts['done']}", refresh=False)
        bar.update(1)

    def on_error(config: dict[str, Any], why: str) -> None:
        counts["errors"] += 1
        bar.write(f"telemap experiment: trial {config['cell']} #{config['trial']} failed: {why}")

    t0 = time.monotonic()
    # SIGINT and SIGTERM (kill, a batch scheduler's time limit) stop the sweep alike, also
    # where SIGINT was inherited ignored (telemap.signals): the running trials are stopped,
    # the finished ones kept. SIGTERM's default killed this process alone, and each running
    # trial's processes, in sessions of their own, ran on.
    with interrupt_on_signals():
        try:
            if args.ray:
                run_ray(todo, args.out, args.record, args.ray, on_row, on_error)
            else:
                run_local(todo, args.out, args.record, workers, on_row, on_error)
        except KeyboardInterrupt:
            bar.close()
            print(
                f"telemap experiment: interrupted; {len(store.rows)} finished trials kept in "
                f"{store.parquet} (run the same command again to resume)",
                file=sys.stderr,
            )
            return 130
    bar.close()
    keys = {t["key"] for t in sweep.trials}
    rows = [r for r in store.rows if r["key"] in keys]
    path = write_summary(args.out, rows, sweep.name, sweep.base_seed)
    print(
        f"telemap experiment: {counts['done']} trials in {time.monotonic() - t0:.0f} s; "
        f"{len(rows)}/{len(sweep.trials)} rows; {path}",
        file=sys.stderr,
    )
    if not args.no_report:
        from telemap.cli.experiment.report import write_report

        print(f"telemap experiment: report {write_report(args.out, sweep, rows)}", file=sys.stderr)
    return 1 if counts["errors"] else 0
