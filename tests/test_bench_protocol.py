"""The latency benchmark's A/B bookkeeping splits blocks and skips their first messages."""

from __future__ import annotations

from benchmarks.bench_protocol import _blocks_pct_ms

MS = 1_000_000


def test_each_block_loses_its_first_messages_and_only_those() -> None:
    # two blocks of 10 messages 1 ms apart, the second 600 ms later (the other path's turn)
    samples = [[k * MS, 100] for k in range(10)] + [[(600 + k) * MS, 300] for k in range(10)]
    samples[0][1] = samples[10][1] = 10**9  # the cold first message of each block
    out = _blocks_pct_ms(samples, skip=1)
    assert out["count"] == 18
    assert out["max"] == 300 * 1e-6  # both cold messages skipped [ms]
    assert _blocks_pct_ms(samples, skip=0)["max"] == 1e3


def test_no_messages_gives_an_empty_summary() -> None:
    assert _blocks_pct_ms([], skip=20) == {"count": 0}
