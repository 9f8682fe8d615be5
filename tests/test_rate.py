"""RateLimiter: ticks follow the period on average and a late loop re-anchors (no burst)."""

import time

import pytest

from telemap import ConfigError
from telemap.rate import RateLimiter


def test_mean_period_matches_the_rate() -> None:
    rate = RateLimiter(500.0)
    t0 = time.perf_counter_ns()
    for _ in range(100):
        rate.sleep()
    elapsed_s = (time.perf_counter_ns() - t0) * 1e-9
    # 100 ticks at 500 Hz last 0.2 s; never less (the limiter cannot run early).
    assert elapsed_s >= 0.199
    assert rate.ticks == 100


def test_a_late_tick_is_counted_and_does_not_burst() -> None:
    rate = RateLimiter(1000.0)
    rate.sleep()
    time.sleep(0.02)  # 20 periods late
    late = rate.sleep()
    assert late.slack_ns < 0
    assert rate.overruns == 1
    # After re-anchoring, the next tick waits a full period instead of returning at once.
    t0 = time.perf_counter_ns()
    nxt = rate.sleep()
    assert time.perf_counter_ns() - t0 >= 0.9 * rate.period_ns
    assert nxt.slack_ns >= 0


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), 1e9])
def test_bad_rates_are_refused(bad: float) -> None:
    with pytest.raises(ConfigError, match="loop rate"):
        RateLimiter(bad)
