"""The two site processes over loopback: tracking through the mapping, the task, safety, stop.

Every test runs real processes (router, local site, remote site) with real Zenoh sessions
on loopback (explicit endpoints, scouting off) and real MuJoCo, and judges them by what
they write: their summaries and their Rerun recordings, read back with Rerun's reader.
"""

from __future__ import annotations

import json
import re
import signal
import subprocess
import time
import uuid
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from telemap.core.late_ticks import CAUSES
from telemap.core.recording import read_entities, read_series
from telemap.core.site_base import TICK_PHASES
from telemap.mapping import LocallyLinearMapping
from telemap.robot.scene import load_scenario
from tests.site_procs import Router, env, run_demo, start_site, stop, telemap, wait_for_line

pytestmark = pytest.mark.slow

SUMMARY_KEYS = (
    "duration_s", "scenario", "mapping", "tracking_error_rms_m", "tracking_error_max_m",
    "latency_ms", "injected_latency_ms", "dropped", "holds", "task",
)  # fmt: skip


@pytest.fixture(scope="module")
def pick_and_place(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Any]:
    """One demo run: pick-and-place, locally linear mapping, 20 ms each way."""
    runs = tmp_path_factory.mktemp("runs")
    summary, _ = run_demo(
        runs, "pp", "--scenario", "pick-and-place", "--mapping", "locally-linear",
        "--latency", "20ms", "--duration", "16s", "--seed", "1", "--quiet",
    )  # fmt: skip
    return runs / "pp", summary


def _mapping() -> LocallyLinearMapping:
    sc = load_scenario("pick-and-place")
    return LocallyLinearMapping(sc.local.positions_m, sc.remote.positions_m)


def _ramps(run: Path, site: str) -> list[tuple[float, float]]:
    """The (start, end) sim times [s] of ``site``'s ENGAGING phases, from its events.

    While it ramps in, a site's target is a blend from its held pose toward Φ of the peer,
    by design; x_d = Φ(x_peer) holds once it is ENGAGED.
    """
    windows: list[tuple[float, float]] = []
    start: float | None = None
    for line in _events(run, site):
        m = re.match(r"\[t=\s*([0-9.]+)s\] (\w+) -> (\w+)", line)
        if m is None:
            continue
        t, before, after = float(m.group(1)), m.group(2), m.group(3)
        if after == "engaging":
            start = t
        elif before == "engaging" and start is not None:
            windows.append((start, t))
            start = None
    if start is not None:
        windows.append((start, float("inf")))
    return windows


def _engaged_samples(run: Path, site: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(wall ns, target, chart centre, message age ms) of the samples where ``site`` was engaged."""
    t, target = read_series(run / f"{site}.rrd", f"{site}/world/target", "Points3D:positions",
                            "wall_time")  # fmt: skip
    t_sim, _ = read_series(run / f"{site}.rrd", f"{site}/world/target", "Points3D:positions")
    tc, n1 = read_series(run / f"{site}.rrd", f"plots/chart_n1/{site}", "Scalars:scalars",
                         "wall_time")  # fmt: skip
    ta, age = read_series(run / f"{site}.rrd", f"plots/age_ms/{site}", "Scalars:scalars",
                          "wall_time")  # fmt: skip
    assert np.array_equal(t, tc)
    assert np.array_equal(t, ta)
    assert len(t_sim) == len(t)
    keep = n1 >= 0  # coupled: engaging or engaged
    for a, b in _ramps(run, site):
        keep &= ~((t_sim >= a) & (t_sim < b + 0.01))  # a sample period past the ramp's end
    return t[keep], target[keep], n1[keep].astype(int), age[keep]


def _peer_position_at(run: Path, peer: str, wall_ns: np.ndarray) -> np.ndarray:
    tp, pos = read_series(run / f"{peer}.rrd", f"{peer}/world/ee/pose",
                          "Transform3D:translation", "wall_time")  # fmt: skip
    return np.stack([np.interp(wall_ns, tp, pos[:, k]) for k in range(3)], axis=1)


@pytest.fixture(scope="module")
def pick_and_place_lockstep(tmp_path_factory: pytest.TempPathFactory) -> Any:
    """The same run in lockstep: the task's logic, whatever the machine's load (a real-time
    run on a machine with a busy process per core lags, holds and can drop the ball)."""
    runs = tmp_path_factory.mktemp("runs")
    summary, _ = run_demo(
        runs, "pp", "--scenario", "pick-and-place", "--mapping", "locally-linear",
        "--latency", "20ms", "--duration", "16s", "--seed", "1", "--quiet", "--no-record",
        "--clock", "lockstep",
    )  # fmt: skip
    return summary


def test_pick_and_place_completes_and_visits_the_cups_in_the_operators_order(
    pick_and_place_lockstep: Any,
) -> None:
    task = pick_and_place_lockstep["task"]
    assert task["completed"], task
    assert task["progress"] == pytest.approx(1.0)
    order = list(load_scenario("pick-and-place").task.cups_in_order)
    assert task["visited"] == order


def test_the_remote_tracks_the_mapped_local_state(pick_and_place: tuple[Path, Any]) -> None:
    """x_d^r = Φ(x^l) with the local's chart, x^l as it was when its message was sent."""
    run, summary = pick_and_place
    m = _mapping()
    t, target, n1, age_ms = _engaged_samples(run, "remote")
    assert len(t) > 1000
    x_local = _peer_position_at(run, "local", t - (age_ms * 1e6).astype(np.int64))
    expected = np.array([m.forward(x, center=int(c))[0] for x, c in zip(x_local, n1, strict=True)])
    sc = load_scenario("pick-and-place").remote
    inside = np.all((expected > sc.workspace_min_m) & (expected < sc.workspace_max_m), axis=1)
    err = np.linalg.norm(target[inside] - expected[inside], axis=1)
    # Interpolating 200 Hz samples of the local path: well under a millimetre.
    assert np.percentile(err, 95) < 1e-3, np.percentile(err, [50, 95, 100])
    # And the remote arm follows its target: steady tracking error bounded.
    # Position-position coupling with 40 ms round trip: the error is about speed × delay.
    assert summary["tracking_error_rms_m"] < 0.03
    assert summary["tracking_error_max_m"] < 0.08


def test_the_local_feels_the_remote(pick_and_place: tuple[Path, Any]) -> None:
    """x_d^l = Φ⁻¹(x^r) with the local's own centre; the coupling force is felt."""
    run, summary = pick_and_place
    m = _mapping()
    t, target, n1, age_ms = _engaged_samples(run, "local")
    y_remote = _peer_position_at(run, "remote", t - (age_ms * 1e6).astype(np.int64))
    expected = np.array(
        [m.backward(y, center=int(c))[0] for y, c in zip(y_remote, n1, strict=True)]
    )
    sc = load_scenario("pick-and-place").local
    inside = np.all((expected > sc.workspace_min_m) & (expected < sc.workspace_max_m), axis=1)
    err = np.linalg.norm(target[inside] - expected[inside], axis=1)
    assert np.percentile(err, 95) < 1e-3, np.percentile(err, [50, 95, 100])
    _, force = read_series(run / "local.rrd", "plots/coupling_force_n/local", "Scalars:scalars")
    assert np.nanmax(force) > 1.0  # the operator feels the lagging remote arm
    assert summary["sites"]["local"]["tracking_error_rms_m"] < 0.03


def test_measured_latency_matches_the_injected_delay(pick_and_place: tuple[Path, Any]) -> None:
    _, summary = pick_and_place
    for direction in ("local_to_remote", "remote_to_local"):
        measured = summary["latency_ms"][direction]
        assert summary["injected_latency_ms"][direction] == 20.0
        assert 19.9 <= measured["p50"] <= 25.0, measured
    assert 39.9 <= summary["round_trip_ms"]["p50"] <= 50.0


def test_the_summary_holds_every_field(pick_and_place: tuple[Path, Any]) -> None:
    _, summary = pick_and_place
    for key in SUMMARY_KEYS:
        assert key in summary, key
    assert summary["scenario"] == "pick-and-place"
    assert summary["mapping"] == "locally-linear"
    assert summary["duration_s"] == pytest.approx(16.0, abs=0.01)
    assert summary["exit_codes"] == {"local": 0, "remote": 0, "router": 0}
    for site in ("local", "remote"):
        s = summary["sites"][site]
        assert 0 < s["max_torque_nm"] <= 87.0
        assert 0 < s["max_torque_rate_nm_per_s"] <= 1000.0 + 1e-6
        assert 0 < s["max_ee_speed_m_per_s"] <= 1.5
        assert s["timing"]["period_ms"]["n"] == 16000
        assert s["law_backend"] == "c"  # the sites ran the compiled law
        # start-up's objects frozen: a full collection no longer walks them (core.loop)
        assert s["timing"]["gc_frozen_objects"] > 10_000
        # every late tick after the warm-up has one cause (core.late_ticks)
        causes = s["timing"]["overrun_causes_after_warmup"]
        assert set(causes) == set(CAUSES)
        assert sum(causes.values()) == s["timing"]["overruns_after_warmup"]
        _check_phases(s["timing"]["phases_ms"], lockstep=False)


def _check_phases(phases: dict[str, float], *, lockstep: bool) -> None:
    """Where the ticks' wall time went (core.loop): every part measured, none counted twice."""
    assert list(phases) == [*TICK_PHASES, "deliver", "wait", "rest", "loop"]
    for part in ("robot_in", "receive", "inputs", "engagement", "control", "publish",
                 "physics", "after", "wait"):  # fmt: skip
        assert phases[part] > 0.0, (part, phases)
    # a lockstep tick puts its frame itself, and its clock delivers the peer's messages;
    # in real time the puts are the messages' and the link's callbacks deliver
    assert (phases["send"] > 0.0) is lockstep, phases
    assert (phases["deliver"] > 0.0) is lockstep, phases
    measured = sum(phases[p] for p in (*TICK_PHASES, "deliver", "wait"))
    assert measured <= phases["loop"] * (1 + 1e-9), phases
    assert phases["rest"] == pytest.approx(phases["loop"] - measured, abs=1e-9)


def test_a_lockstep_summary_says_where_the_ticks_went(pick_and_place_lockstep: Any) -> None:
    for site in ("local", "remote"):
        _check_phases(pick_and_place_lockstep["sites"][site]["timing"]["phases_ms"], lockstep=True)


def test_the_recording_holds_both_trajectories_the_objects_and_latency(
    pick_and_place: tuple[Path, Any],
) -> None:
    run, _ = pick_and_place
    from rerun.chunk import RrdReader

    ids = {
        e.recording_id
        for s in ("local", "remote")
        for e in RrdReader(str(run / f"{s}.rrd")).recordings()
    }
    assert len(ids) == 1  # one recording, two files
    for site in ("local", "remote"):
        rows = read_entities(run / f"{site}.rrd")
        for entity in (
            f"{site}/world/ee/trajectory", f"{site}/world/ee/pose", f"{site}/world/target",
            f"{site}/world/objects", f"plots/latency_ms/{site}", f"plots/rtt_ms/{site}",
            f"plots/tracking_error_m/{site}", f"plots/slack_ms/{site}", f"events/{site}",
            f"plots/coupling_force_n/{site}", f"plots/gripper_closed/{site}",
            f"{site}/world/grid",
        ):  # fmt: skip
            assert rows.get(entity, 0) > 0, (entity, sorted(rows))
        _, lat = read_series(run / f"{site}.rrd", f"plots/latency_ms/{site}", "Scalars:scalars")
        assert np.nanmedian(lat) == pytest.approx(21.0, abs=4.0)


def test_demo_runs_end_to_end(tmp_path: Path) -> None:
    summary, out = run_demo(tmp_path, "quick", "--duration", "5", "--latency", "10ms")
    for key in SUMMARY_KEYS:
        assert key in summary
    assert summary["injected_latency_ms"]["local_to_remote"] == 10.0
    assert (tmp_path / "quick" / "local.rrd").stat().st_size > 10_000
    assert (tmp_path / "quick" / "remote.rrd").stat().st_size > 10_000
    assert "tracking" in out
    assert "latency" in out


def _events(run: Path, site: str) -> list[str]:
    return json.loads((run / f"{site}.json").read_text())["events"]


def test_silence_is_held_within_the_gap_and_resumed_without_a_jump(tmp_path: Path) -> None:
    """Cut the local's messages (a 300 ms outage every 2 s) while the operator moves."""
    router = Router()
    session = f"wd{uuid.uuid4().hex[:6]}"
    procs: list[subprocess.Popen[bytes]] = []
    try:
        # The remote outlives the local, so no hold is cut off by the remote's own end; the
        # outages fall where they fall relative to start-up, and 7 s hold three of them.
        procs.append(start_site("remote", router, tmp_path, session, "--duration", "10",
                                "--watchdog", "50ms"))  # fmt: skip
        procs.append(start_site("local", router, tmp_path, session, "--duration", "7",
                                "--outage", "300ms/2s", "--seed", "2"))  # fmt: skip
        assert procs[1].wait(timeout=90) == 0
        assert procs[0].wait(timeout=30) == 0
    finally:
        for proc in procs:
            stop(proc)
        router.stop()
    holds = [e for e in _events(tmp_path, "remote") if "engaged -> holding (peer stale" in e]
    assert holds, _events(tmp_path, "remote")
    for line in holds:
        gap, prev = map(
            float, re.findall(r"sample ([0-9.]+) ms ago, previous tick ([0-9.]+) ms", line)[0]
        )
        # The hold comes on the first tick past the gap: the tick before was still fresh.
        assert prev <= 50.0 < gap, line
    assert any("holding -> engaging" in e for e in _events(tmp_path, "remote"))
    _, target = read_series(tmp_path / "remote.rrd", "remote/world/target", "Points3D:positions")
    _, ee = read_series(tmp_path / "remote.rrd", "remote/world/ee/pose", "Transform3D:translation")
    _, n1 = read_series(tmp_path / "remote.rrd", "plots/chart_n1/remote", "Scalars:scalars")
    coupled = n1 >= 0
    first = int(np.argmax(coupled))
    held = ~coupled
    held[:first] = False  # before the first engagement: waiting, not holding
    hold_starts = np.flatnonzero(np.diff(held.astype(int)) == 1) + 1
    resumes = np.flatnonzero(np.diff(coupled.astype(int)) == 1) + 1
    resumes = resumes[resumes > first]
    assert len(hold_starts) >= 2
    assert len(resumes) >= 2
    for s in hold_starts:
        e = s + int(np.argmax(~held[s:])) if (~held[s:]).any() else len(held)
        # While holding, the remote does not go on toward the stale target: it brakes to
        # rest, travelling no further than its speed allows in 0.1 s, and stays there.
        speed = np.linalg.norm(ee[s] - ee[s - 1]) / 0.005
        drift = np.linalg.norm(ee[s:e] - ee[s], axis=1)
        assert drift.max() < 0.1 * speed + 0.005, (speed, drift.max())
        if e - s > 40:  # held for 200 ms or more: at rest by the end
            assert np.linalg.norm(ee[e - 1] - ee[e - 2]) / 0.005 < 0.02
    for r in resumes:
        # Re-engaging ramps from the held pose: no step in the target (recorded every
        # 5 ms, a 1 cm step would be 2 m/s), although the local moved meanwhile.
        window = target[r - 1 : r + 100]
        steps = np.linalg.norm(np.diff(window, axis=0), axis=1)
        assert steps.max() < 0.01, steps.max()
        assert np.linalg.norm(window[0] - window[-1]) > 0.0


def test_a_killed_peer_is_seen_and_a_restarted_one_resumes(tmp_path: Path) -> None:
    router = Router()
    session = f"kp{uuid.uuid4().hex[:6]}"
    log = tmp_path / "remote.log"
    procs: list[subprocess.Popen[bytes]] = []
    try:
        remote = start_site("remote", router, tmp_path, session, log=log)
        procs.append(remote)
        local = start_site("local", router, tmp_path / "first", session)
        procs.append(local)
        wait_for_line(log, "engaging -> engaged")
        local.send_signal(signal.SIGKILL)
        local.wait()
        wait_for_line(log, "peer local is gone (liveliness)")
        wait_for_line(log, "engaged -> holding")
        local2 = start_site("local", router, tmp_path / "second", session)
        procs.append(local2)
        wait_for_line(log, "holding -> engaging")
        time.sleep(1.0)
        local2.send_signal(signal.SIGTERM)  # SIGTERM stops a site as cleanly as SIGINT
        code_l = local2.wait(timeout=30)
        code_r, took_s = stop(remote)
        print(f"remote stopped {took_s:.2f} s after SIGINT")
        assert code_l == 0
        assert code_r == 0
    finally:
        for proc in procs:
            stop(proc)
        router.stop()
    summary = json.loads((tmp_path / "remote.json").read_text())
    assert summary["timing"]["stopped_by"] == "signal"
    second = json.loads((tmp_path / "second" / "local.json").read_text())
    assert second["timing"]["stopped_by"] == "signal"
    assert summary["holds"] >= 1
    assert read_entities(tmp_path / "remote.rrd").get("remote/world/ee/trajectory", 0) > 0


def test_sigint_stops_the_whole_demo_cleanly(tmp_path: Path) -> None:
    """Ctrl-C on the demo: every process exits 0, the summary and recordings are written."""
    log = tmp_path / "demo.log"
    cmd = telemap("demo", "--duration", "120", "--runs-dir", str(tmp_path), "--name", "int")
    with open(log, "wb") as out:
        proc = subprocess.Popen(cmd, env=env(), stdout=out, stderr=subprocess.STDOUT)
    try:
        wait_for_line(log, "operator starts", timeout_s=90)
        t0 = time.monotonic()
        proc.send_signal(signal.SIGINT)
        code = proc.wait(timeout=30)
        print(f"demo stopped {time.monotonic() - t0:.2f} s after SIGINT")
    finally:
        stop(proc)
    assert code == 130  # interrupted, as a shell expects
    summary = json.loads((tmp_path / "int" / "summary.json").read_text())
    assert summary["exit_codes"] == {"local": 0, "remote": 0, "router": 0}
    for site in ("local", "remote"):
        assert summary["sites"][site]["timing"]["stopped_by"] == "signal"
        assert read_entities(tmp_path / "int" / f"{site}.rrd").get(f"{site}/world/ee/pose", 0) > 0


def test_demo_children_import_the_telemap_the_demo_runs(tmp_path: Path) -> None:
    """From a checkout after ``pip install .`` the sites must not import the checkout."""
    import subprocess
    import sys

    import telemap
    from telemap.cli.processes import child_env

    fake = tmp_path / "telemap"
    fake.mkdir()
    (fake / "__init__.py").write_text("raise ImportError('the shadowing source tree')\n")
    probe = [sys.executable, "-c", "import telemap; print(telemap.__file__)"]
    shadowed = subprocess.run(probe, cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert "the shadowing source tree" in shadowed.stderr  # what plain python -m/-c does
    out = subprocess.run(
        probe, cwd=tmp_path, env=child_env(), capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 0, out.stderr
    assert Path(out.stdout.strip()) == Path(telemap.__file__).resolve()
