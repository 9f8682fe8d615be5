"""``telemap experiment`` end to end: the quick sweep, resuming after Ctrl-C, Ray.

Every trial is a router and two site processes on loopback at real-time pace, so these
tests are slow; the sweeps are as small as the property allows.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from telemap.cli.experiment.sweep import build_sweep

pytestmark = pytest.mark.slow

ENV = dict(os.environ, PYTHONSAFEPATH="1", PYTHONUNBUFFERED="1")


def _experiment(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "telemap", "experiment", *args],
        capture_output=True, text=True, env=ENV, timeout=600,
    )  # fmt: skip


def _rows(out: Path) -> list[dict[str, object]]:
    return pq.read_table(out / "trials.parquet").to_pylist()


def test_the_quick_sweep_writes_rows_summary_figures_and_report_and_a_rerun_skips_it(
    tmp_path: Path,
) -> None:
    out = tmp_path / "quick"
    done = _experiment("--quick", "--out", str(out))
    assert done.returncode == 0, done.stderr[-2000:]
    rows = _rows(out)
    assert len(rows) == 4
    assert len({r["key"] for r in rows}) == 4
    assert {r["latency_l2r_ms"] for r in rows} == {0.0, 50.0}
    for r in rows:
        assert r["clean_exit"]
        assert r["sim_time_s"] > 0
        assert r["path_length_remote_m"] > 0  # the operator moved the arms
        # the remote's offset from the mapped local pose at its last engaged tick
        assert 0.0 <= r["drift_m"] <= r["tracking_error_max_m"]
    csv_lines = (out / "trials.csv").read_text().splitlines()
    assert len(csv_lines) == 5
    summary = json.loads((out / "summary.json").read_text())
    assert len(summary["cells"]) == 2
    assert "wall_time_s" not in (out / "summary.json").read_text()
    for png in ("fig7", "latency", "figure3_slice", "figure3_3d"):
        assert (out / "figures" / f"{png}.png").stat().st_size > 0
    report = (out / "report.md").read_text()
    assert "figures/fig7.png" in report
    assert "drift [mm]" in report
    assert "The paper's reading" in report
    assert "<table>" in (out / "report.html").read_text()

    again = _experiment("--quick", "--out", str(out), "--no-report")
    assert again.returncode == 0, again.stderr[-2000:]
    assert "4 done, 0 to run" in again.stderr
    assert [r["key"] for r in _rows(out)] == [r["key"] for r in rows]


def test_ctrl_c_keeps_the_finished_trials_and_a_rerun_runs_only_the_others(
    tmp_path: Path,
) -> None:
    sweep = tmp_path / "three.toml"
    sweep.write_text('trials = 3\n[time_limit]\npick-and-place = "6s"\n')
    out = tmp_path / "out"
    argv = [sys.executable, "-m", "telemap", "experiment", str(sweep), "--out", str(out),
            "--workers", "1", "--no-report"]  # fmt: skip
    _interrupted_when(argv, lambda: (out / "trials.parquet").exists(), signal.SIGINT)
    kept = _rows(out)
    assert 1 <= len(kept) < 3
    assert all(r["sim_time_s"] > 0 for r in kept)

    again = subprocess.run(argv, capture_output=True, text=True, env=ENV, timeout=600)
    assert again.returncode == 0, again.stderr[-2000:]
    assert f"{len(kept)} done, {3 - len(kept)} to run" in again.stderr
    rows = _rows(out)
    assert [r["key"] for r in rows[: len(kept)]] == [r["key"] for r in kept]
    assert len(rows) == 3
    assert len({r["key"] for r in rows}) == 3
    assert sorted(r["trial"] for r in rows) == [0, 1, 2]


def _interrupted_when(argv: list[str], ready: Callable[[], bool], sig: int) -> None:
    """Start the sweep ``argv``, send it ``sig`` once ``ready()``, check it stopped as
    interrupted (exit 130). A suite started in the background
    inherits SIGINT ignored: the sweep must stop on it all the same (telemap.signals)."""
    proc = subprocess.Popen(argv, stderr=subprocess.PIPE, text=True, env=ENV)
    deadline = time.monotonic() + 300
    while not ready():
        assert proc.poll() is None, proc.stderr.read() if proc.stderr else ""
        assert time.monotonic() < deadline
        time.sleep(0.2)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err[-2000:]
    assert "interrupted" in err


def _processes_naming(text: str) -> list[str]:
    """Command lines of the live processes that contain ``text``."""
    found = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit() and int(d.name) != os.getpid():
            try:
                cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode()
            except OSError:
                continue
            if text in cmd:
                found.append(cmd)
    return found


def test_sigterm_stops_the_sweep_and_its_running_trial_like_ctrl_c(tmp_path: Path) -> None:
    """kill (or a batch scheduler's time limit) killed the sweep alone: the running
    trial's three processes, in sessions of their own, ran on as orphans."""
    out = tmp_path / "out"
    argv = [sys.executable, "-m", "telemap", "experiment", "--quick", "--out", str(out),
            "--workers", "1", "--no-report"]  # fmt: skip
    both_sites = lambda: len(_processes_naming(f"--run-dir {out}")) >= 2  # noqa: E731
    _interrupted_when(argv, both_sites, signal.SIGTERM)  # during the first trial
    assert _processes_naming(str(out)) == []  # the trial and its sites were stopped first


def test_ray_tasks_return_the_rows_the_local_pool_returns(tmp_path: Path) -> None:
    ray = pytest.importorskip(
        "ray", reason="Ray is not installed (pip install 'telemap[cluster]'; ~250 MB)"
    )
    from telemap.cli.experiment.executors import run_local, run_ray

    trials = build_sweep({"trials": 2, "time_limit": {"pick-and-place": "5s"}}).trials
    errors: list[str] = []
    pool_rows: list[dict[str, object]] = []
    run_local(trials[:1], tmp_path / "pool", False, 1,
              lambda row: pool_rows.append({**row, "executor_dir": "pool"}),
              lambda c, why: errors.append(why))  # fmt: skip
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        ray_rows: list[dict[str, object]] = []
        run_ray(trials, tmp_path / "ray", False, "local",
                lambda row: ray_rows.append({**row, "executor_dir": "ray"}),
                lambda c, why: errors.append(why))  # fmt: skip
    finally:
        ray.shutdown()
    assert errors == []
    assert sorted(r["key"] for r in ray_rows) == sorted(t["key"] for t in trials)
    by_key = {r["key"]: r for r in ray_rows}
    p = pool_rows[0]
    r = by_key[p["key"]]
    assert list(r) == list(p)  # the same columns in the same order
    wall = {"wall_time_s", "real_time_factor", "executor_dir"}  # the only wall-clock fields
    same = [json.dumps({k: v for k, v in row.items() if k not in wall}) for row in (r, p)]
    assert same[0] == same[1]  # lockstep: the same results (NaN included), not only config
    unclean = [(row["key"], row["executor_dir"]) for row in (*ray_rows, p) if not row["clean_exit"]]
    assert not unclean, f"trials that did not exit cleanly: {unclean}"


@pytest.mark.parametrize(
    "grid",
    [
        'latency = ["20ms"]\njitter = ["5ms"]\nloss = [0.05]\n',
        # learnt on a worker thread: it came in at whichever tick the thread finished
        'mappings = ["diffeomorphic"]\nlatency = ["0ms"]\nloss = [0.05]\n',
    ],
    ids=["locally-linear-20ms", "diffeomorphic-0ms"],
)
def test_a_lockstep_trial_gives_the_same_row_with_a_cpu_hog_beside_it(
    tmp_path: Path, grid: str
) -> None:
    """Issue 12: same configuration and seed, same row, whatever the machine is doing."""
    sweep = tmp_path / "one.toml"
    sweep.write_text(
        'clock = "lockstep"\ntrials = 1\nseed = 5\n[time_limit]\npick-and-place = "6s"\n'
        f"[[grid]]\n{grid}"
    )
    rows = []
    for i, hogs in enumerate((0, os.cpu_count() or 2)):
        busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(hogs)]
        try:
            done = _experiment(str(sweep), "--out", str(tmp_path / f"run{i}"), "--no-report")
        finally:
            for b in busy:
                b.kill()
                b.wait()
        assert done.returncode == 0, done.stderr[-2000:]
        (row,) = _rows(tmp_path / f"run{i}")
        rows.append(row)
    wall = ("wall_time_s", "real_time_factor")
    same = [json.dumps({k: v for k, v in r.items() if k not in wall}, sort_keys=True) for r in rows]
    assert same[0] == same[1]  # as text: NaN (a failed task's duration) equals itself
    assert rows[0]["clock"] == "lockstep"
    assert rows[0]["clean_exit"]
    assert rows[0]["drops"] > 0  # the seeded 5 % loss, in ticks
    assert isinstance(rows[0]["safety_limit_ticks"], int)
    assert rows[0]["path_length_remote_m"] > 0
    assert (tmp_path / "run0" / "summary.json").read_text() == (
        tmp_path / "run1" / "summary.json"
    ).read_text()
    (trial,) = (tmp_path / "run0" / "trials").iterdir()
    exits = json.loads((trial / "summary.json").read_text())["exit_codes"]
    assert exits == {"local": 0, "remote": 0}  # two peers, no router process


def test_a_site_command_line_becomes_a_peer_pair_on_the_same_endpoint() -> None:
    from telemap.cli.experiment.trial import peer_to_peer

    ep = "tcp/127.0.0.1:7999"
    argv = ["python", "-m", "telemap", "remote", "--seed", "1", "--connect", ep, "--no-record"]
    assert peer_to_peer(argv, ep, listen=True) == [
        "python", "-m", "telemap", "remote", "--seed", "1",
        "--mode", "peer", "--listen", ep, "--low-latency", "--no-record",
    ]  # fmt: skip
    assert peer_to_peer(argv, ep, listen=False)[6:11] == [
        "--mode", "peer", "--connect", ep, "--low-latency",
    ]  # fmt: skip
    with pytest.raises(ValueError, match="expected --connect"):
        peer_to_peer(argv, "tcp/127.0.0.1:1", listen=True)


def test_a_lockstep_trial_is_never_stopped_for_being_slow(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """With no slowdown allowed and no start-up margin, a real-time trial's deadline
    (SLOWDOWN_ALLOWED x its time limit + STARTUP_MARGIN_S) passes at once; a lockstep trial
    has none, whatever the machine's load makes of its wall time."""
    from telemap.cli.experiment import trial as trial_mod

    monkeypatch.setattr(trial_mod, "SLOWDOWN_ALLOWED", 0.0)
    monkeypatch.setattr(trial_mod, "STARTUP_MARGIN_S", 0.0)
    config = build_sweep({"trials": 1, "time_limit": {"pick-and-place": "3s"}}).trials[0]
    assert config["clock"] == "lockstep"
    row = trial_mod.run_trial(config, tmp_path / "lockstep")
    assert row["clean_exit"], row
    assert row["sim_time_s"] > 2.99  # ran to its time limit, not cut short
    realtime = trial_mod.run_trial({**config, "clock": "realtime"}, tmp_path / "realtime")
    assert not realtime["success"]  # stopped at once: the deadline applies in real time
    rt_dir = trial_mod.trial_dir(tmp_path / "realtime", config, False)
    exits = json.loads((rt_dir / "summary.json").read_text())["exit_codes"]
    assert set(exits) == {"local", "remote", "router"}  # real time: through the router
    assert realtime["sim_time_s"] < 2.99 or math.isnan(realtime["sim_time_s"])


def test_a_trial_until_rest_ends_once_the_arms_were_left_alone_long_enough(
    tmp_path: Path,
) -> None:
    """``until = "rest"``: the local stops ``rest_after_plan_s`` after its operator's plan,
    the remote after its farewell, and the rest window (8 round trips) decides."""
    from telemap.cli.experiment import trial as trial_mod
    from telemap.core.summary import REST_MARGIN_S, rest_window_s

    config = build_sweep(
        {"until": "rest", "time_limit": {"free-space": "30s"},
         "grid": [{"scenarios": ["free-space"], "latency": ["100ms"], "layers": ["tdpa"]}]}
    ).trials[0]  # fmt: skip
    rest_s = trial_mod.rest_after_plan_s(config)
    assert rest_s == pytest.approx(1.0 + 0.2 + rest_window_s(0.2) + REST_MARGIN_S)
    row = trial_mod.run_trial(config, tmp_path / "lockstep")
    assert row["clean_exit"], row
    summary = json.loads(
        (trial_mod.trial_dir(tmp_path / "lockstep", config, False) / "summary.json").read_text()
    )
    local = summary["sites"]["local"]
    done = local["operator"]["done_at_s"]
    assert local["duration_s"] == pytest.approx(done + rest_s, abs=0.15)  # not at 30 s
    assert summary["sites"]["remote"]["duration_s"] < done + rest_s + 1.0
    assert summary["stability"]["verdict"] == "rest"
    assert summary["stability"]["rest"]["window_s"] >= rest_window_s(0.2)
    assert row["rest_verdict"]
    assert 0.0 <= row["rest_settle_s"] < rest_window_s(0.2)  # the layer brings them to rest
    assert not row["unstable"]
    # in real time the remote, which would wait for a new peer, is stopped after the local
    rt = trial_mod.run_trial({**config, "clock": "realtime"}, tmp_path / "realtime")
    assert rt["clean_exit"], rt
    assert rt["sim_time_s"] < done + rest_s + 5.0


def test_lockstep_sweeps_run_a_trial_per_core_real_time_ones_a_trial_per_two(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A lockstep trial's sites wait for each other (about 1.7 of 2 cores busy), so a
    second trial fills the rest; a real-time trial's loops need their cores."""
    import os

    from telemap.cli.experiment.executors import default_workers

    for cores, lockstep, realtime in ((2, 2, 1), (8, 8, 4), (1, 1, 1), (None, 1, 1)):
        monkeypatch.setattr(os, "cpu_count", lambda n=cores: n)
        assert (default_workers("lockstep"), default_workers("realtime")) == (lockstep, realtime)
