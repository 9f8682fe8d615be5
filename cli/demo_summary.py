"""The demo's ``summary.json`` (both sites' summaries merged, the stability object, how
the run was secured) and the summary it prints."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

from telemap.units import parse_duration_s

__all__ = ["direction_value", "merge_summaries", "print_summary"]


def direction_value(args: argparse.Namespace, name: str, direction: str) -> str | None:
    """The value of option ``name`` for one direction (``l2r``/``r2l``), else the both-ways one."""
    value: str | None = getattr(args, f"{name}_{direction}")
    return value if value is not None else getattr(args, name)


def _injected_ms(args: argparse.Namespace, direction: str) -> float:
    value = direction_value(args, "latency", direction)
    return 0.0 if value is None else parse_duration_s(value, default_unit="ms") * 1e3


def merge_summaries(
    run_dir: Path,
    args: argparse.Namespace,
    codes: dict[str, int],
    *,
    router: str | None = None,
    security: dict[str, Any] | None = None,
) -> Any:
    """Merge ``local.json`` and ``remote.json`` (written by the sites) into one summary.

    Args:
        run_dir: Where the sites wrote them.
        args: The demo's options.
        codes: Each process's exit code.
        router: The router's endpoint.
        security: How the run was secured (None: plain TCP), see :func:`run`.
    """
    sites: dict[str, Any] = {}
    for site in ("local", "remote"):
        path = run_dir / f"{site}.json"
        sites[site] = json.loads(path.read_text()) if path.exists() else {}
    from telemap.core.summary import stability_object

    local, remote = sites["local"], sites["remote"]
    dropped: dict[str, int] = {}
    for s in (local, remote):
        for reason, n in s.get("dropped", {}).items():
            dropped[reason] = dropped.get(reason, 0) + int(n)
    return {
        "duration_s": max(local.get("duration_s", 0.0), remote.get("duration_s", 0.0)),
        "scenario": args.scenario,
        "mapping": args.mapping,
        "seed": args.seed,
        "tracking_error_rms_m": remote.get("tracking_error_rms_m", math.nan),
        "tracking_error_max_m": remote.get("tracking_error_max_m", math.nan),
        "latency_ms": {
            "local_to_remote": remote.get("latency_from_peer_ms", {}),
            "remote_to_local": local.get("latency_from_peer_ms", {}),
        },
        "round_trip_ms": local.get("round_trip_ms", {}),
        "injected_latency_ms": {
            "local_to_remote": _injected_ms(args, "l2r"),
            "remote_to_local": _injected_ms(args, "r2l"),
        },
        "dropped": dropped,
        "holds": {"local": local.get("holds", 0), "remote": remote.get("holds", 0)},
        "task": remote.get("task", {"completed": False, "progress": 0.0, "duration_s": None}),
        "exit_codes": codes,
        "router": router,
        "secure": security is not None,
        "security": security,
        "stability": stability_object(local, remote, getattr(args, "passivity", "none")),
        "sites": sites,
    }


def _fmt(value: Any, scale: float = 1.0, unit: str = "") -> str:
    if isinstance(value, (int, float)) and math.isfinite(value):
        return f"{value * scale:.2f}{unit}"
    return "n/a"


def print_summary(summary: Any, run_dir: Path, recordings: Path | None = None) -> None:
    """Print the run's summary in a few lines (``recordings``: the directory of the sites'
    ``.rrd`` files, None when the run recorded nothing)."""
    task = summary["task"]
    lat = summary["latency_ms"]
    inj = summary["injected_latency_ms"]
    print(f"\ntelemap demo: {summary['scenario']} with the {summary['mapping']} mapping")
    print(
        f"  task        completed={task.get('completed')} progress={_fmt(task.get('progress'))}"
        f" time={_fmt(task.get('duration_s'), unit=' s')}"
    )
    print(
        f"  tracking    rms={_fmt(summary['tracking_error_rms_m'], 1e3, ' mm')}"
        f" max={_fmt(summary['tracking_error_max_m'], 1e3, ' mm')}"
    )
    for key, label in (("local_to_remote", "local→remote"), ("remote_to_local", "remote→local")):
        d = lat.get(key, {})
        print(
            f"  latency     {label}: p50={_fmt(d.get('p50'), unit=' ms')}"
            f" p99={_fmt(d.get('p99'), unit=' ms')} (injected {_fmt(inj[key], unit=' ms')})"
        )
    rtt = summary.get("round_trip_ms", {})
    p50, p99 = _fmt(rtt.get("p50"), unit=" ms"), _fmt(rtt.get("p99"), unit=" ms")
    print(f"  round trip  p50={p50} p99={p99}")
    print(f"  dropped     {summary['dropped'] or 'none'}   holds {summary['holds']}")
    print(f"  exit codes  {summary['exit_codes']}")
    sec = summary.get("security")
    if sec:
        certs = (
            f"throw-away (removed) from {sec['certificates']}"
            if sec["removed"]
            else (f"{sec['certificates']} ({sec['origin']})")
        )
        print(
            f"  secured     {summary['router']}: TLS "
            f"{'with' if sec['mtls'] else 'without'} client certificates, passwords, "
            f"access control deny-by-default for session {sec['session']}; certificates {certs}"
        )
    elif summary.get("router"):
        print(f"  router      {summary['router']}, not secured (see --secure)")
    if recordings is None:
        print(f"  results     {run_dir}/ (summary.json; no recording)")
    elif recordings == run_dir:
        print(f"  results     {run_dir}/ (summary.json, *.rrd: telemap view {run_dir})")
    else:
        print(f"  results     {run_dir}/ (summary.json)")
        print(f"  recording   {recordings}/ (*.rrd: telemap view {recordings})")
