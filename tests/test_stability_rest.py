"""The rest verdict: once the operator stops driving, do the arms come to rest?

The whole-run index (share of velocity power above 1 Hz) also counts the ripple a delayed
coupling adds to the operator's own moves; the rest window after the operator's plan ended
is what tells a coupling that comes to rest from one that keeps oscillating
(:func:`telemap.core.summary.rest_verdict`). Synthetic signals here; real runs in
``test_stability_lockstep.py``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from telemap.core.summary import (
    REST_GROWTH_FLOOR_M_S,
    REST_MARGIN_S,
    REST_MIN_S,
    REST_ROUND_TRIPS,
    REST_SETTLED_M_S,
    REST_SKIP_S,
    REST_TREND_ROUND_TRIPS,
    REST_TREND_S,
    STABILITY_INDEX_MAX,
    MotionStats,
    rest_envelope,
    rest_run_s,
    rest_trend_s,
    rest_verdict,
    rest_window_s,
    stability_object,
    write_summary,
)

RATE = 100.0


def _oscillation(amp_m_s: float, t: np.ndarray, f_hz: float = 1.25, tau_s: float = math.inf):
    v = amp_m_s * math.sqrt(2.0) * np.sin(2 * np.pi * f_hz * t) * np.exp(-t / tau_s)
    return np.stack([v, 0.5 * v, np.zeros_like(v)], axis=1) / math.sqrt(1.25)


def test_the_envelope_keeps_an_oscillation_and_drops_a_slow_creep() -> None:
    t = np.arange(0.0, 10.0, 1.0 / RATE)
    env = rest_envelope(_oscillation(0.02, t), t, RATE)
    rms = np.asarray(env["rms_m_s"])
    assert env["bin_s"] == 0.5
    assert env["first_bin"] == 1
    assert rms[2:-2] == pytest.approx(0.02, rel=0.3)  # a 1.25 Hz oscillation is kept
    creep = np.stack([0.01 * np.ones_like(t), 0.004 * t, np.zeros_like(t)], axis=1)
    assert max(rest_envelope(creep, t, RATE)["rms_m_s"]) < 1e-9  # slow motion is not
    assert rest_envelope(creep[:50], t[:50], RATE)["rms_m_s"] == []  # less than a second


def test_a_gap_leaves_its_bins_empty() -> None:
    t = np.arange(0.0, 10.0, 1.0 / RATE)
    keep = (t < 4.0) | (t >= 6.0)  # a 2 s hold: no coupled samples
    rms = rest_envelope(_oscillation(0.02, t)[keep], t[keep], RATE)["rms_m_s"]
    assert sum(math.isnan(x) for x in rms) >= 3


def _env(v: np.ndarray, t: np.ndarray) -> dict[str, object]:
    return rest_envelope(v, t, RATE)


def test_the_verdict_on_decaying_sustained_growing_and_tiny_oscillations() -> None:
    t = np.arange(0.0, 12.0, 1.0 / RATE)
    decaying = _env(_oscillation(0.05, t, tau_s=1.0), t)
    sustained = _env(_oscillation(2 * REST_SETTLED_M_S, t, tau_s=60.0), t)
    growing = _env(_oscillation(0.8 * REST_GROWTH_FLOOR_M_S, t, tau_s=-16.0), t)
    tiny = _env(_oscillation(0.3 * REST_GROWTH_FLOOR_M_S, t, tau_s=-16.0), t)
    v = rest_verdict({"local": decaying, "remote": decaying}, 2.0, 10.0)
    assert v is not None
    assert not v["unstable"]
    assert v["local"]["last_m_s"] < v["local"]["first_m_s"]
    v = rest_verdict({"local": decaying, "remote": sustained}, 2.0, 10.0)
    assert v is not None
    assert v["unstable"]
    assert v["remote"]["unstable"]
    assert not v["local"]["unstable"]
    v = rest_verdict({"local": growing, "remote": decaying}, 2.0, 10.0)
    assert v is not None
    assert v["local"]["unstable"]
    assert v["local"]["last_m_s"] < REST_SETTLED_M_S
    v = rest_verdict({"local": tiny, "remote": decaying}, 2.0, 10.0)
    assert v is not None
    assert not v["unstable"]
    # how long each took to stop ringing: at once, within its decay, never
    assert v["local"]["settled_s"] == 0.0
    slower = _env(_oscillation(0.05, t, tau_s=2.0), t)  # above the bound until about 2.4 s
    v = rest_verdict({"local": tiny, "remote": slower}, 2.0, 10.0)
    assert v is not None
    assert 0.0 < v["remote"]["settled_s"] < 2.0
    v = rest_verdict({"local": decaying, "remote": sustained}, 2.0, 10.0)
    assert v is not None
    assert v["remote"]["settled_s"] is None
    # too short a window, or a site with no samples in it: no verdict of its own
    assert rest_verdict({"local": decaying, "remote": decaying}, 2.0, 2.0 + REST_MIN_S / 2) is None
    empty = {"bin_s": 0.5, "first_bin": 0, "rms_m_s": []}
    assert rest_verdict({"local": decaying, "remote": empty}, 2.0, 10.0) is None


def test_the_window_needs_several_round_trips_to_decide() -> None:
    """A long delay rings slowly and long before it dies out: the slow motion removed must
    not hide that ringing, and the window must span several round trips."""
    assert rest_window_s(0.0) == REST_MIN_S
    assert rest_window_s(1.2) == pytest.approx(REST_ROUND_TRIPS * 1.2)
    assert rest_run_s(1.2) == pytest.approx(REST_SKIP_S + 1.2 + rest_window_s(1.2) + REST_MARGIN_S)
    assert rest_trend_s(None) == REST_TREND_S
    assert rest_trend_s(0.04) == REST_TREND_S
    assert rest_trend_s(1.2) == pytest.approx(REST_TREND_ROUND_TRIPS * 1.2)
    rtt = 1.2  # 600 ms one way
    t = np.arange(0.0, 30.0, 1.0 / RATE)
    # 0.5 Hz at twice the settled bound for 8 s, then dying out within a few seconds
    amp = np.where(t < 8.0, 1.0, np.exp(-(t - 8.0) / 1.0))[:, None]
    v = _oscillation(2 * REST_SETTLED_M_S, t, f_hz=0.5) * amp
    one_second = np.asarray(rest_envelope(v, t, RATE)["rms_m_s"])
    env = rest_envelope(v, t, RATE, trend_s=rest_trend_s(rtt))
    rms = np.asarray(env["rms_m_s"])
    assert env["trend_s"] == pytest.approx(2.4)
    assert rms[4:10] == pytest.approx(2 * REST_SETTLED_M_S, rel=0.25)  # kept whole
    assert max(one_second[4:10]) < REST_SETTLED_M_S  # a 1 s average would hide it
    envs = {"local": env, "remote": env}
    span = max(1.0, rtt)
    short = rest_verdict(envs, 2.0, 2.0 + 4 * rtt, min_window_s=4 * rtt, span_s=span)
    assert short is not None
    assert short["unstable"]  # judged while it still rings
    assert rest_verdict(envs, 2.0, 2.0 + 4 * rtt, min_window_s=rest_window_s(rtt)) is None
    long = rest_verdict(
        envs, 2.0, 2.0 + rest_window_s(rtt), min_window_s=rest_window_s(rtt), span_s=span
    )
    assert long is not None
    assert not long["unstable"]
    assert 6.0 <= long["local"]["settled_s"] <= 9.0  # the price: it rang that long


def _site(motion: MotionStats, *, done_at_s: float | None, duration_s: float) -> dict:
    s: dict[str, object] = {
        "motion": motion.summary(),
        "duration_s": duration_s,
        "round_trip_ms": {"p50": 400.0},
        "passivity": {"in_j": 0.0, "out_j": 0.0, "dissipated_j": 0.0},
    }
    if done_at_s is not None:
        s["operator"] = {"phase": "done", "done": True, "done_at_s": done_at_s}
    return s


def _stats(v: np.ndarray, t: np.ndarray) -> MotionStats:
    """A site's MotionStats fed at 1 kHz with the velocity ``v`` (sampled at 100 Hz)."""
    m = MotionStats(0.001, capacity=len(t) + 1, decimate=10)
    zero, wrench = np.zeros(3), np.zeros(6)
    for k in range(len(t) * 10):
        m.add(zero, v[k // 10], zero, wrench, True, time_s=k * 0.001)
    return m


def test_the_rest_window_decides_over_the_whole_run_index(tmp_path: Path) -> None:
    t = np.arange(0.0, 12.0, 1.0 / RATE)
    # the operator's moves ring at 1.25 Hz until it stops at 4 s, then it dies out
    moving = _oscillation(0.1, t) * (t < 4.0)[:, None]
    ringing = moving + (t >= 4.0)[:, None] * _oscillation(0.1, t - 4.0, tau_s=0.5)
    m = _stats(ringing, t)
    assert m.summary()["stability"]["index"] > STABILITY_INDEX_MAX  # the whole run: flagged
    st = stability_object(
        _site(m, done_at_s=4.0, duration_s=12.0), _site(m, done_at_s=None, duration_s=12.0),
        "tdpa",
    )  # fmt: skip
    assert st["verdict"] == "rest"
    assert not st["unstable"]
    assert st["rest"]["start_s"] == pytest.approx(4.0 + 0.4 + REST_SKIP_S)
    # the same run without its operator's stop: the whole run decides
    st = stability_object(
        _site(m, done_at_s=None, duration_s=12.0), _site(m, done_at_s=None, duration_s=12.0),
        "tdpa",
    )  # fmt: skip
    assert st["verdict"] == "whole run"
    assert st["rest"] is None
    # an operator that stopped too late for a window: the whole run decides too
    st = stability_object(
        _site(m, done_at_s=10.0, duration_s=12.0), _site(m, done_at_s=None, duration_s=12.0),
        "tdpa",
    )  # fmt: skip
    assert st["verdict"] == "whole run"
    assert st["rest"] is None
    # and one that keeps oscillating at rest is unstable, read back from its summary file
    keeps = moving + (t >= 4.0)[:, None] * _oscillation(0.1, t - 4.0, tau_s=30.0)
    k = _stats(keeps, t)
    write_summary(tmp_path / "local.json", _site(k, done_at_s=4.0, duration_s=12.0))
    local = json.loads((tmp_path / "local.json").read_text())
    st = stability_object(local, _site(m, done_at_s=None, duration_s=12.0), "none")
    assert st["verdict"] == "rest"
    assert st["unstable"]
    assert st["rest"]["local"]["unstable"]
    assert not st["rest"]["remote"]["unstable"]


def test_a_long_run_thins_its_velocity_samples_and_keeps_constant_memory() -> None:
    """A run longer than the buffer keeps all of it at half the rate (then a quarter, ...):
    the same figures as a buffer that held every sample, in the same memory."""
    from telemap.core.summary import MOTION_RATE_MIN_HZ, MOTION_SAMPLES_MAX

    t = np.arange(0.0, 40.0, 1.0 / RATE)  # 4000 samples at 100 Hz ...
    ringing = _oscillation(0.05, t, f_hz=1.25) + _oscillation(0.01, t, f_hz=3.0)
    full = _stats(ringing, t)
    small = MotionStats(0.001, capacity=1001, decimate=10)  # ... into 1001: thinned twice
    buffers = (small._velocity, small._time)
    zero, wrench = np.zeros(3), np.zeros(6)
    for k in range(len(t) * 10):
        small.add(zero, ringing[k // 10], zero, wrench, True, time_s=k * 0.001)
    assert small._velocity is buffers[0]  # no new allocation: constant memory
    assert small._time is buffers[1]
    assert small._decimate == 40  # 25 Hz now
    times = small._time[: small._n_v]
    assert times[0] == 0.0
    assert times[-1] == pytest.approx(40.0 - 0.04)  # the whole run, not its first part
    assert np.allclose(np.diff(times), 0.04)  # on one grid
    a, b = full.summary()["oscillation"], small.summary()["oscillation"]
    assert b["share_above_2hz"] == pytest.approx(a["share_above_2hz"], rel=0.02)
    assert b["share_above_2hz"] > 0.01  # the 3 Hz part is seen at 25 Hz
    # never thinner than MOTION_RATE_MIN_HZ: then it keeps the first part
    tiny = MotionStats(0.001, capacity=10, decimate=10)
    for k in range(100_000):
        tiny.add(zero, zero, zero, wrench, True, time_s=k * 0.001)
    assert 1.0 / (0.001 * tiny._decimate) >= MOTION_RATE_MIN_HZ
    assert tiny._n_v == 10
    # a site's buffer: sized by its duration, at most MOTION_SAMPLES_MAX
    from types import SimpleNamespace

    assert (
        len(MotionStats.for_options(SimpleNamespace(rate_hz=1000.0, duration_s=20.0))._time) == 2001
    )
    for duration in (None, 7200.0):
        opts = SimpleNamespace(rate_hz=1000.0, duration_s=duration)
        assert len(MotionStats.for_options(opts)._time) == MOTION_SAMPLES_MAX
