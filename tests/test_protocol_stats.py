"""Link statistics: percentiles match exact ones within a bin; snapshots are plain data."""

from __future__ import annotations

import json
import random
import threading

import numpy as np
import pytest

from telemap.protocol import LinkStats
from telemap.protocol.stats import STATE_BATCH, DirectionStats, Histogram


def test_histogram_percentiles_match_numpy_within_one_bin() -> None:
    rng = random.Random(0)
    values = [int(rng.lognormvariate(16.5, 0.4)) for _ in range(20_000)]  # ~15 ms
    h = Histogram(resolution_ns=10_000)
    for v in values:
        h.add(v)
    for q in (0.01, 0.5, 0.9, 0.99):
        p = h.percentile_ns(q)
        assert p is not None
        assert abs(p - float(np.percentile(values, 100 * q))) <= 10_000
    assert h.count == len(values)
    assert h.min_ns == min(values)
    assert h.max_ns == max(values)


def test_histogram_edges_empty_negative_and_overflow() -> None:
    h = Histogram(resolution_ns=1_000, max_ns=1_000_000)
    assert h.percentile_ns(0.5) is None
    assert h.summary_ms()["p50"] is None
    h.add(-500)  # clocks disagreeing: counted as zero age, last value kept as seen
    h.add(5_000_000_000)  # overflow bin, max still exact
    assert h.min_ns == 0
    assert h.max_ns == 5_000_000_000
    assert h.last_ns == 5_000_000_000
    assert h.percentile_ns(1.0) == 5_000_000_000
    assert h.percentile_ns(0.0) == 0


def test_rate_follows_the_arrival_period() -> None:
    d = DirectionStats()
    assert d.rate_hz == 0.0
    for k in range(500):
        d.arrival(k * 2_000_000)  # 500 Hz
        d.received["state"] += 1
    assert d.rate_hz == pytest.approx(500.0)
    assert d.snapshot()["mean_rate_hz"] == pytest.approx(500.0)


def test_snapshot_is_json_ready_and_keyed_by_direction() -> None:
    s = LinkStats("local", "remote")
    s.incoming.received["state"] += 3
    s.incoming.dropped["duplicate"] += 2
    s.incoming.age.add(20_000_000)
    s.outgoing.dropped["loss"] += 1
    snap = json.loads(json.dumps(s.snapshot()))
    assert set(snap) == {"remote_to_local", "local_to_remote", "peer_appeared", "peer_disappeared"}
    inc = snap["remote_to_local"]
    assert inc["received"] == {"state": 3}
    assert inc["dropped"] == {"duplicate": 2}
    assert inc["dropped_total"] == 2
    assert inc["age_ms"]["p50"] == pytest.approx(20.0, abs=0.01)
    assert snap["local_to_remote"]["dropped"] == {"loss": 1}


def _sequential(records: list[tuple[int, int, int, int]]) -> DirectionStats:
    """The reference: every state added one by one with the per-value recorders."""
    d = DirectionStats()
    for now, stamp, echo, echo_age in records:
        d.received["state"] += 1
        d.age.add(now - stamp)
        if echo:
            rtt = now - echo - echo_age
            if rtt >= 0:
                d.rtt.add(rtt)
        d.arrival(now)
    return d


@pytest.mark.parametrize("n", [1, 2, 500])
def test_record_state_matches_the_per_value_recorders(n: int) -> None:
    rng = random.Random(n)
    records = []
    now = 10**12
    for k in range(n):
        now += rng.randrange(500_000, 1_500_000)
        stamp = now - rng.randrange(-50_000, 30_000_000)  # some ages negative
        echo = 0 if k % 3 == 0 else now - rng.randrange(-1_000_000, 60_000_000)
        records.append((now, stamp, echo, rng.randrange(0, 2_000_000)))
    d = DirectionStats()
    for r in records:
        d.record_state(*r)
    ref = _sequential(records)
    assert d.received == ref.received
    assert d.age.last_ns == ref.age.last_ns
    assert d.rtt.last_ns == ref.rtt.last_ns
    got, want = d.snapshot(), ref.snapshot()
    for key in ("age_ms", "rtt_ms"):
        assert got[key] == want[key]
    assert got["rate_hz"] == pytest.approx(want["rate_hz"], rel=1e-9)
    assert got["mean_rate_hz"] == pytest.approx(want["mean_rate_hz"], rel=1e-9)
    assert d.age.count == ref.age.count
    assert d.rtt.count == ref.rtt.count


def test_a_reader_sees_every_state_recorded_before_it_asks() -> None:
    """The callback folds every STATE_BATCH states; a reader in between folds the rest."""
    d = DirectionStats()
    n = STATE_BATCH + 5  # one fold by the recorder, five states left for the reader
    for k in range(n):
        d.record_state(10**9 + k * 1_000_000, 10**9 + k * 1_000_000 - 200_000, 0, 0)
    assert d.received["state"] == n
    assert d.age.count == n
    assert d.snapshot()["age_ms"]["count"] == n
    assert d.last_rtt_ns() is None  # no state carried an echo
    d.record_state(2 * 10**9, 2 * 10**9 - 1, 2 * 10**9 - 3_000_000, 1_000_000)
    assert d.last_rtt_ns() == 2_000_000  # read from the unfolded record
    assert d.rtt.count == 1
    assert d.rtt.last_ns == 2_000_000


def test_states_recorded_while_another_thread_reads_are_all_counted() -> None:
    """One callback thread recording, one reader folding all the while: none lost."""
    d = DirectionStats()
    n = 20_000
    done = threading.Event()

    def callback() -> None:
        for k in range(n):
            d.record_state(10**9 + k * 1000, 10**9 + k * 1000 - 500, 0, 0)
        done.set()

    reads = 0
    t = threading.Thread(target=callback)
    t.start()
    while not done.is_set():
        d.snapshot()
        reads += 1
    t.join()
    assert reads > 0
    assert d.received["state"] == n
    assert d.age.count == n
    assert d.snapshot()["age_ms"]["count"] == n
