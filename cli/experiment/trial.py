"""One trial of a sweep: both sites as processes on loopback (and a router), and its row.

The processes are started with ``telemap demo``'s machinery (:mod:`telemap.cli.demo`):
the same command lines, environment and summary merge. The remote site runs with
``--stop-after-task SETTLE``, so a trial ends ``settle_s`` after its task completed, or at
the scenario's time limit (the sites' ``--duration``: a failure). With ``until = "rest"``
the local runs with ``--stop-after-plan`` instead (:func:`rest_after_plan_s`): the trial
ends once the arms were left alone long enough for the rest verdict, and the remote stops
after the local's farewell. Then the local site (or, after a real-time rest, the remote) is
stopped by SIGINT and the router too. The site processes run in their own sessions, so a
Ctrl-C reaches them only through this module (which stops them in ``finally``).

Run as ``python -m telemap.cli.experiment.trial OUT_DIR [--record]`` with the trial's
configuration as JSON on stdin, it prints the row as one JSON line (the local pool runs
each trial that way; a Ray task calls :func:`run_trial` directly).

With ``clock = "lockstep"`` (the default) the sites count control ticks in step
(:mod:`telemap.protocol.lockstep`): the row is the same in every run of the same
configuration, whatever the machine's load; ``"realtime"`` runs at wall-clock pace.

Topology: a real-time trial runs as the demo does, both sites Zenoh clients of a router
(the deployment's data path: its hop is part of the latency a user measures). A lockstep
trial, whose results do not depend on network timing, runs the two sites as Zenoh peers
on loopback, the remote listening on ``127.0.0.1`` and the local connecting to it, no
router (:func:`peer_to_peer`): at 0 ms the sites wait for each other's frame every tick,
and a router's hop and its process on the same cores made that trial about 30 % slower
(``benchmarks/bench_lockstep.py``). The two peers use Zenoh's low-latency transport
(``--low-latency``: a frame is written to the socket by the loop that sends it, no send
queue; about a third off the 0 ms tick's wait for the peer's frame).
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from telemap.errors import ConfigError

STARTUP_MARGIN_S = 60.0
"""Wall time [s] a trial may take beyond :data:`SLOWDOWN_ALLOWED` times its time limit
(process start-up) before it is stopped as hung."""
STOP_TIMEOUT_S = 30.0
"""Wall time [s] a process may take to exit after its SIGINT (a loaded machine slows a
site's teardown down to seconds) before it is killed."""
PEER_GRACE_S = 15.0
"""Wall time [s] the remote may still run after the local site exited."""
REST_GRACE_S = 1.0
"""A real-time ``until = "rest"`` trial: the local stopped after its rest window, and the
remote, which would wait for a new peer, is stopped this long after it [s]."""
LOCAL_EXTRA_S = 30.0
"""The local site runs this much longer [s] than the time limit: the remote ends a trial at
the latest, and the local is stopped in its loop, never in its own teardown."""
SLOWDOWN_ALLOWED = 4.0
"""On a loaded machine the sites' loops fall behind the wall clock (they re-anchor and
never burst): a real-time trial's time limit in sim time may take this many times as long
(a lockstep trial has no wall-clock deadline: :data:`telemap.cli.processes.LOCKSTEP_GRACE_S`)."""


def peer_to_peer(argv: list[str], endpoint: str, *, listen: bool) -> list[str]:
    """A site's client command line (``--connect ENDPOINT``) as a peer's on loopback.

    The listening peer binds ``endpoint`` (``tcp/127.0.0.1:PORT``) and nothing else; the
    other connects to it (Zenoh retries until it listens). Scouting stays off, as in
    every telemap session, so neither looks for anybody else. Both ask for the
    low-latency transport (the one key each way needs no priorities).
    """
    i = argv.index("--connect")
    if argv[i + 1] != endpoint:
        raise ValueError(f"peer_to_peer: expected --connect {endpoint}, got {argv[i + 1]!r}")
    role = ["--listen", endpoint] if listen else ["--connect", endpoint]
    return [*argv[:i], "--mode", "peer", *role, "--low-latency", *argv[i + 2 :]]


class TrialInterrupted(Exception):  # noqa: N818 (not an error: a stop)
    """The trial was stopped from outside (Ctrl-C); it has no row."""


def demo_args(config: dict[str, Any], record: bool) -> argparse.Namespace:
    """The trial as ``telemap demo`` options, parsed by the demo's own parser (so every
    option the demo has gets its default), for :func:`telemap.cli.demo.site_argv`."""
    from telemap.cli import demo

    argv = [
        "--scenario", config["scenario"],
        "--mapping", config["mapping"],
        "--duration", f"{config['time_limit_s']:g}s",
        "--seed", str(config["seed"]),
        "--watchdog", f"{config['watchdog_ms']:g}ms",
        "--jitter-dist", config["jitter_dist"],
        "--clock", config["clock"],
    ]  # fmt: skip
    for flag, value in (
        ("--latency-l2r", config["latency_l2r_ms"]),
        ("--latency-r2l", config["latency_r2l_ms"]),
        ("--jitter", config["jitter_ms"]),
    ):
        if value > 0:
            argv += [flag, f"{value:g}ms"]
    if config["loss"] > 0:
        argv += ["--loss", f"{config['loss'] * 100:g}%"]
    if not record:
        argv += ["--no-record"]
    if config.get("layer", "none") != "none":
        argv += ["--passivity", config["layer"]]
    parser = argparse.ArgumentParser(prog="telemap experiment (trial)")
    demo.add_arguments(parser)
    return parser.parse_args(argv)


def rest_after_plan_s(config: dict[str, Any]) -> float:
    """How long a trial with ``until = "rest"`` goes on after its operator's plan ended [s]:
    :func:`telemap.core.summary.rest_run_s` at the cell's nominal round trip (both one-way
    latencies and twice the jitter, the most it adds)."""
    from telemap.core.summary import rest_run_s

    rtt_ms = config["latency_l2r_ms"] + config["latency_r2l_ms"] + 2.0 * config["jitter_ms"]
    return rest_run_s(rtt_ms / 1e3)


def _default_signals() -> None:
    """In a child before exec: SIGINT/SIGTERM at their defaults and unblocked.

    A Ray worker ignores or blocks them, and a child inherits both; the router and the
    sites must see the SIGINT that stops them.
    """
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_DFL)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT, signal.SIGTERM})


def trial_dir(out_dir: Path, config: dict[str, Any], record: bool) -> Path:
    """Where a trial's site summaries (and recording) go: ``DIR/<cell>`` for the recorded
    first trial of a cell (so ``telemap view DIR/<cell>`` opens it), else
    ``DIR/trials/<key>``."""
    if record and config["trial"] == 0:
        return out_dir / config["cell"]
    return out_dir / "trials" / config["key"]


def run_trial(config: dict[str, Any], out_dir: str | Path, record: bool = False) -> dict[str, Any]:
    """Run one trial to its end and return its result row (see :func:`row_of`).

    Args:
        config: A trial configuration from :func:`telemap.cli.experiment.sweep.trial_config`.
        out_dir: The sweep's output directory.
        record: Record the first trial of the cell with Rerun.

    Raises:
        ConfigError: The router did not start.
        TrialInterrupted: Stopped from outside before its end.
    """
    from telemap.cli.demo import site_argv
    from telemap.cli.demo_summary import merge_summaries
    from telemap.cli.processes import (
        LOCKSTEP_GRACE_S,
        STARTUP_TIMEOUT_S,
        child_env,
        free_port,
        stop_process,
        wait_ready,
    )

    run_dir = trial_dir(Path(out_dir), config, record)
    run_dir.mkdir(parents=True, exist_ok=True)
    for stale in ("local.json", "remote.json"):
        (run_dir / stale).unlink(missing_ok=True)
    args = demo_args(config, record and config["trial"] == 0)
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    session = f"x{config['key']}"
    env = child_env()
    procs: dict[str, subprocess.Popen[bytes]] = {}
    codes: dict[str, int] = {}
    t0 = time.monotonic()
    with open(run_dir / "sites.log", "wb") as log:
        popen: dict[str, Any] = {
            "env": env,
            "stdout": log,
            "stderr": log,
            "start_new_session": True,
            "preexec_fn": _default_signals,
        }
        lockstep = config["clock"] == "lockstep"
        try:
            if not lockstep:  # lockstep: two peers, no router (see the module docstring)
                procs["router"] = subprocess.Popen(
                    [sys.executable, "-m", "telemap", "router", "--listen", endpoint], **popen
                )
                wait_ready(procs["router"], port, STARTUP_TIMEOUT_S)
            run_id = f"{config['cell']}-{config['key']}"
            remote = site_argv(args, "remote", endpoint, run_dir, run_id, session)
            longer = f"{config['time_limit_s'] + LOCAL_EXTRA_S:g}s"
            local_args = argparse.Namespace(**{**vars(args), "duration": longer})
            local = site_argv(local_args, "local", endpoint, run_dir, run_id, session)
            if config.get("until", "task") == "rest":  # the local ends it, the remote follows
                local += ["--stop-after-plan", f"{rest_after_plan_s(config):.3f}s"]
            else:
                remote += ["--stop-after-task", f"{config['settle_s']:g}s"]
            if lockstep:
                remote = peer_to_peer(remote, endpoint, listen=True)
                local = peer_to_peer(local, endpoint, listen=False)
            procs["remote"] = subprocess.Popen(remote, **popen)
            procs["local"] = subprocess.Popen(local, **popen)
            # Real time: SLOWDOWN_ALLOWED times the time limit. Lockstep: no wall-clock
            # deadline (a loaded machine only slows it down: the row must not depend on
            # that); a dead peer ends a site through its own --lockstep-timeout.
            deadline = (
                math.inf
                if lockstep
                else t0 + SLOWDOWN_ALLOWED * config["time_limit_s"] + STARTUP_MARGIN_S
            )
            grace_s = LOCKSTEP_GRACE_S if lockstep else PEER_GRACE_S
            if config.get("until", "task") == "rest" and not lockstep:
                grace_s = REST_GRACE_S  # the local ended it; in real time the remote waits on
            # The remote ends the trial (task done + settle, or its duration); a local that
            # ends first (its duration too, its rest, or a crash) leaves the remote a grace
            # to finish (in lockstep it stops after the local's last frame by itself).
            while procs["remote"].poll() is None and time.monotonic() < deadline:
                if procs["local"].poll() is not None:
                    deadline = min(deadline, time.monotonic() + grace_s)
                time.sleep(0.05)
            if config["clock"] == "lockstep":
                # the local stops by itself at a tick decided by the remote's last frame:
                # a SIGINT now would cut it at a moment the wall clock decides
                end = time.monotonic() + STOP_TIMEOUT_S
                while procs["local"].poll() is None and time.monotonic() < end:
                    time.sleep(0.05)
        except KeyboardInterrupt:
            raise TrialInterrupted(config["key"]) from None
        finally:
            for site in ("local", "remote", "router"):
                if site in procs:
                    codes[site] = stop_process(procs[site], STOP_TIMEOUT_S)
    wall_s = time.monotonic() - t0
    summary = merge_summaries(run_dir, args, codes)
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    why = wall_clock_failure(config, summary)
    if why is not None:
        raise TrialError(f"{why} (see {run_dir / 'sites.log'}); not kept: the next run retries it")
    return row_of(config, summary, wall_s)


class TrialError(Exception):
    """A trial that gives no result row: a lockstep run the wall clock ended."""


def wall_clock_failure(config: dict[str, Any], summary: dict[str, Any]) -> str | None:
    """Why a lockstep trial's result would depend on the wall clock, or None.

    A lockstep row is the same whatever the machine's load; a site that stopped on its
    ``--lockstep-timeout`` (its peer's frame, or at the start its subscriber, did not come
    in time: a peer that crashed, or one too slow to start on a loaded machine) ended the
    run at a moment the wall clock chose. Such a trial is an error, not a failed trial:
    its row would be kept and never run again."""
    if config.get("clock") != "lockstep":
        return None
    for site in ("local", "remote"):
        timing = summary.get("sites", {}).get(site, {}).get("timing", {})
        if timing.get("stopped_by") == "lockstep_timeout":
            events = summary["sites"][site].get("events") or []
            last = next((e for e in reversed(events) if "lockstep" in str(e)), None)
            return f"the {site} site stopped on its lockstep timeout" + (
                f": {last}" if last else ""
            )
    return None


def _num(value: Any) -> float:
    return float(value) if isinstance(value, (int, float)) and value is not None else math.nan


def _settle_of(rest: dict[str, Any]) -> float:
    """The larger of the two sites' ``settled_s`` in a rest verdict, NaN if either is None."""
    times = [(rest.get(site) or {}).get("settled_s") for site in ("local", "remote")]
    ok = [float(t) for t in times if isinstance(t, (int, float))]
    return max(ok) if rest and len(ok) == len(times) else math.nan


def row_of(config: dict[str, Any], summary: dict[str, Any], wall_s: float) -> dict[str, Any]:
    """A trial's result row: its configuration, then its metrics (see the README).

    Sim-time figures come from the site summaries; ``channel_energy_j`` is the work both
    coupling wrenches did on their arms while coupled (> 0: the channel generated energy);
    the coupling force is the local one (what the operator feels); the oscillation index
    is the remote end effector's (:func:`telemap.core.summary.oscillation_index`).
    """
    local = summary["sites"].get("local", {})
    remote = summary["sites"].get("remote", {})
    lm, rm = local.get("motion", {}), remote.get("motion", {})
    task = summary.get("task") or {}
    duration = _num(task.get("duration_s"))
    success = bool(task.get("completed")) and duration <= config["time_limit_s"]
    sim_s = _num(remote.get("duration_s"))
    osc = rm.get("oscillation", {})
    lat = summary.get("latency_ms", {})
    row = dict(config)
    row.update(
        success=success,
        task_duration_s=duration if success else math.nan,
        progress=_num(task.get("progress")),
        clutches=int(local.get("clutches", 0)),
        path_length_local_m=_num(lm.get("path_length_m")),
        path_length_remote_m=_num(rm.get("path_length_m")),
        tracking_error_rms_m=_num(summary.get("tracking_error_rms_m")),
        tracking_error_max_m=_num(summary.get("tracking_error_max_m")),
        # the remote's distance to the mapped local pose at its last engaged tick: after a
        # rest, the position drift the coupling and its layer leave
        drift_m=_num(remote.get("tracking_error_final_m")),
        coupling_force_peak_n=_num(lm.get("coupling_force_max_n")),
        coupling_force_rms_n=_num(lm.get("coupling_force_rms_n")),
        channel_energy_j=_num(lm.get("coupling_work_j")) + _num(rm.get("coupling_work_j")),
        oscillation_index=_num(osc.get("share_above_2hz")),
        oscillation_growth=_num(osc.get("envelope_growth")),
        latency_l2r_p50_ms=_num(lat.get("local_to_remote", {}).get("p50")),
        latency_r2l_p50_ms=_num(lat.get("remote_to_local", {}).get("p50")),
        round_trip_p50_ms=_num(summary.get("round_trip_ms", {}).get("p50")),
        drops=int(sum(summary.get("dropped", {}).values())),
        holds=int(sum(summary.get("holds", {}).values())),
        safety_limit_ticks=int(
            sum(local.get("safety_limit_ticks", {}).values())
            + sum(remote.get("safety_limit_ticks", {}).values())
        ),
        clean_exit=all(summary.get("exit_codes", {}).get(s) == 0 for s in ("local", "remote")),
        sim_time_s=sim_s,
        wall_time_s=wall_s,
        real_time_factor=sim_s / wall_s if wall_s > 0 else math.nan,
    )
    st = summary.get("stability") or {}
    index = st.get("oscillation_index", {})
    energy = st.get("energy", {})
    rest = st.get("rest") or {}
    at_rest = [_num((rest.get(site) or {}).get("last_m_s")) for site in ("local", "remote")]
    row.update(
        unstable=bool(st.get("unstable", False)),
        rest_verdict=bool(rest),  # the rest window decided, not the whole run
        rest_oscillation_m_s=max((v for v in at_rest if math.isfinite(v)), default=math.nan),
        # how long into the rest window the slower arm took to stop ringing (NaN: one never
        # did, or no window)
        rest_settle_s=_settle_of(rest),
        stability_index_local=_num(index.get("local")),
        stability_index_remote=_num(index.get("remote")),
        channel_generated_j=_num(st.get("channel_generated_j")),
        passivity=str(st.get("passivity", config.get("layer", "none"))),
        **{
            f"energy_{k}_{site}": _num(energy.get(site, {}).get(k))
            for site in ("local", "remote")
            for k in ("in_j", "out_j", "dissipated_j")
        },
    )
    return row


def main() -> int:
    """``python -m telemap.cli.experiment.trial OUT_DIR [--record]``, config on stdin."""
    parser = argparse.ArgumentParser(description="run one trial (config as JSON on stdin)")
    parser.add_argument("out_dir", type=Path)
    parser.add_argument("--record", action="store_true")
    ns = parser.parse_args()
    config = json.loads(sys.stdin.read())
    try:
        row = run_trial(config, ns.out_dir, ns.record)
    except TrialInterrupted:
        return 130
    except TrialError as exc:
        print(f"telemap experiment: error: {exc}", file=sys.stderr)
        return 1
    except ConfigError as exc:
        print(f"telemap experiment: error: {exc}", file=sys.stderr)
        return 2
    sys.stdout.write(json.dumps(row) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
