"""``--clock lockstep`` with real site processes: byte-identical results, and no hang.

The demo runs a router and both sites as processes over real Zenoh, as in real time; with
the lockstep clock the sites count control ticks in step and every delay, loss and
perception frame is decided in ticks, so the same options and seeds give the same
results, whatever else the machine is doing.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from site_procs import Router, run_demo, start_site, stop, wait_for_line

from telemap.core.summary import results_of
from telemap.robot.controller import LIMITS

ARGS = (
    "--clock", "lockstep", "--duration", "3s", "--latency", "20ms", "--jitter", "5ms",
    "--loss", "5%", "--no-record", "--seed", "3",
)  # fmt: skip


def _hogs() -> list[subprocess.Popen[bytes]]:
    """A busy process on every core."""
    code = "while True: pass"
    return [subprocess.Popen([sys.executable, "-c", code]) for _ in range(os.cpu_count() or 2)]


def _results(run: Path) -> dict[str, str]:
    return {
        site: json.dumps(results_of(json.loads((run / f"{site}.json").read_text())),
                         sort_keys=True)
        for site in ("local", "remote")
    }  # fmt: skip


@pytest.mark.slow
def test_lockstep_gives_byte_identical_results_with_a_cpu_hog_beside_it(tmp_path: Path) -> None:
    quiet, _ = run_demo(tmp_path, "quiet", *ARGS)
    hogs = _hogs()
    try:
        loaded, _ = run_demo(tmp_path, "loaded", *ARGS)
    finally:
        for h in hogs:
            h.kill()
            h.wait()
    assert _results(tmp_path / "quiet") == _results(tmp_path / "loaded")
    for summary in (quiet, loaded):
        for site in ("local", "remote"):
            s = summary["sites"][site]
            assert s["ticks"] == 3000
            assert s["timing"]["clock"] == "lockstep"
            assert s["timing"]["stopped_by"] == "duration"
            assert s["timing"]["lockstep"]["lookahead_ticks"] == 15  # 20 ms - 5 ms jitter
            assert s["holds"] == 0
            assert s["dropped"]["loss"] > 0  # 5 % of the states, decided in ticks
            assert 15.0 <= s["latency_from_peer_ms"]["p50"] <= 25.0
            assert set(s["safety_limit_ticks"]) == set(LIMITS)
    # a real run, not an empty one: both engaged, the operator moved the remote arm
    events = json.loads((tmp_path / "quiet" / "remote.json").read_text())["events"]
    assert any("-> engaged" in e for e in events)
    assert quiet["sites"]["remote"]["tracking_error_rms_m"] > 0.0


@pytest.mark.slow
def test_a_different_injection_seed_gives_different_results(tmp_path: Path) -> None:
    """The check above can fail: another seed changes the run's figures."""
    run_demo(tmp_path, "a", *ARGS)
    run_demo(tmp_path, "b", *ARGS[:-1], "4")
    assert _results(tmp_path / "a") != _results(tmp_path / "b")


@pytest.mark.slow
def test_a_killed_lockstep_peer_is_a_clear_error_after_the_timeout(tmp_path: Path) -> None:
    router = Router()
    session = f"lsk{os.getpid()}"
    common = ("--clock", "lockstep", "--lockstep-timeout", "1s", "--no-record")
    procs: list[subprocess.Popen[bytes]] = []
    try:
        procs.append(start_site("remote", router, tmp_path, session, *common))
        procs.append(start_site("local", router, tmp_path, session, *common))
        wait_for_line(tmp_path / "remote.log", "-> engaged", timeout_s=90)
        procs[0].send_signal(signal.SIGKILL)
        procs[0].wait(10)
        code = procs[1].wait(60)  # not a hang: the 1 s timeout ends it (60 s: teardown)
    finally:
        for p in procs:
            if p.poll() is None:
                stop(p)
        router.stop()
    assert code == 1
    local: dict[str, Any] = json.loads((tmp_path / "local.json").read_text())
    assert local["timing"]["stopped_by"] == "lockstep_timeout"
    assert any("waited 1 s for the peer's frame" in e for e in local["events"])
    log = (tmp_path / "local.log").read_text()
    assert "the lockstep peer stopped answering" in log


@pytest.mark.slow
def test_lockstep_and_real_time_track_alike(tmp_path: Path) -> None:
    """The lockstep clock changes who decides the timing, not the teleoperation: over the
    same 6 s of the same scenario at 20 ms, the remote's RMS tracking error of a lockstep
    run is within 40 % of a real-time run's (measured here: 21.6 vs 21.7 mm on a quiet
    machine)."""
    common = ("--duration", "6s", "--latency", "20ms", "--no-record", "--seed", "1")
    rt, _ = run_demo(tmp_path, "rt", "--clock", "realtime", *common)
    ls, _ = run_demo(tmp_path, "ls", "--clock", "lockstep", *common)
    assert ls["sites"]["remote"]["holds"] == 0
    for summary in (rt, ls):
        assert summary["sites"]["remote"]["tracking_error_rms_m"] > 0.005  # it moved
    a = rt["sites"]["remote"]["tracking_error_rms_m"]
    b = ls["sites"]["remote"]["tracking_error_rms_m"]
    # the real-time run is at the machine's mercy (a loaded one holds and lags): the bound
    # is loose enough for a busy CI machine, tight enough to catch a clock that changes
    # the teleoperation (a tick of delay more or less each way moves it by a few %)
    assert abs(a - b) <= 0.4 * a


class _FastWallClock:
    """``time`` for ``telemap.cli.demo``: every reading of the clock is 30 s later."""

    def __init__(self) -> None:
        self.t = 0.0

    def monotonic(self) -> float:
        self.t += 30.0
        return self.t

    @staticmethod
    def sleep(s: float) -> None:
        import time

        time.sleep(s)


@pytest.mark.parametrize("clock", ["lockstep", "realtime"])
def test_a_lockstep_demo_has_no_wall_clock_deadline_a_real_time_one_has(
    clock: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """A loaded machine only slows a lockstep run down: the demo must not stop it for that
    (with the wall clock running 30 s per reading, a 2 s real-time demo overruns at once)."""
    from telemap.cli import demo, main

    monkeypatch.setattr(demo, "time", _FastWallClock())
    rc = main([
        "demo", "--clock", clock, "--duration", "2s", "--no-record", "--quiet",
        "--runs-dir", str(tmp_path), "--name", clock,
    ])  # fmt: skip
    summary = json.loads((tmp_path / clock / "summary.json").read_text())
    err = capsys.readouterr().err
    if clock == "lockstep":
        assert rc == 0, err
        assert summary["exit_codes"] == {"local": 0, "remote": 0, "router": 0}
        assert "runs on although" not in err
    else:
        assert "a site runs on although it overran its duration; stopping" in err
        assert summary["exit_codes"]["local"] != 0 or summary["exit_codes"]["remote"] != 0


def _lockstep_through_router(run: Path, session: str, fault: str | None) -> dict[str, Any]:
    """Both lockstep sites as clients of a router; mid-run, ``fault`` ``"router"`` kills the
    router and starts it again on its port a second later, ``"sigstop"`` stops the remote
    for 3 s."""
    args = (
        "--clock", "lockstep", "--duration", "6s", "--latency", "20ms", "--no-record",
        "--seed", "3",
    )  # fmt: skip
    router = Router()
    sites = {s: start_site(s, router, run, session, *args) for s in ("remote", "local")}
    try:
        if fault is not None:
            for site in sites:
                wait_for_line(run / f"{site}.log", "operator starts" if site == "local"
                              else "engaging -> engaged", timeout_s=60)  # fmt: skip
        if fault == "router":
            router.proc.kill()  # no goodbye: the frames in flight are lost
            router.proc.wait()
            time.sleep(1.0)
            router = Router(port=router.port)
        elif fault == "sigstop":
            sites["remote"].send_signal(signal.SIGSTOP)
            time.sleep(3.0)
            sites["remote"].send_signal(signal.SIGCONT)
        codes = {s: p.wait(timeout=120) for s, p in sites.items()}
    finally:
        for p in sites.values():
            stop(p)
        router.stop()
    logs = {s: (run / f"{s}.log").read_text() for s in sites}
    assert codes == {"local": 0, "remote": 0}, logs
    return {s: json.loads((run / f"{s}.json").read_text()) for s in sites}


@pytest.mark.slow
def test_a_restarted_router_or_a_stopped_site_leaves_a_lockstep_run_s_results_unchanged(
    tmp_path: Path,
) -> None:
    """The frames lost while the router was down are sent again (go-back-N): the run goes
    on where it stopped, tick for tick the run without the restart; a site stopped for 3 s
    (SIGSTOP) only pauses both."""
    plain = _lockstep_through_router(tmp_path / "plain", "lsplain", None)
    restarted = _lockstep_through_router(tmp_path / "restarted", "lsrestart", "router")
    stopped = _lockstep_through_router(tmp_path / "stopped", "lsstop", "sigstop")
    for site in ("local", "remote"):
        for name, run in (("router restart", restarted), ("SIGSTOP", stopped)):
            lockstep = run[site]["timing"]["lockstep"]
            print(name, site, {k: lockstep[k] for k in ("resent_frames", "duplicate_frames")})
            assert run[site]["timing"]["stopped_by"] == "duration"
            a = json.dumps(results_of(plain[site]), sort_keys=True)
            assert json.dumps(results_of(run[site]), sort_keys=True) == a, name
        # frames were lost while the router was down, and sent again
        assert restarted[site]["timing"]["lockstep"]["resent_frames"] >= 1
    # the local waited 3 s for the stopped remote: it resent (nothing was lost, the remote
    # took each frame once and ignored the copies)
    assert stopped["local"]["timing"]["lockstep"]["resent_frames"] >= 1
