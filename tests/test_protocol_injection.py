"""Injection is validated, seeded, and does what its model says in both clocks."""

from __future__ import annotations

import argparse
import itertools
import math
import statistics

import pytest

from telemap.protocol import (
    DelayLine,
    InjectionConfig,
    Injector,
    ProtocolError,
    add_injection_arguments,
    injection_config_from_args,
    parse_outage,
)

MS = 1_000_000  # [ns]


def _run(
    cfg: InjectionConfig, n: int, period_ns: int = MS, *, unit_ns: int = 1
) -> list[int | None]:
    inj = Injector(cfg, unit_ns=unit_ns)
    step = period_ns // unit_ns
    return [inj.schedule(k * step) for k in range(n)]


def test_identity_config_is_recognised() -> None:
    assert InjectionConfig().is_identity
    assert not InjectionConfig(delay_s=0.001).is_identity
    assert not InjectionConfig(loss=0.01).is_identity
    assert not InjectionConfig(outage_s=0.1, outage_period_s=1.0).is_identity


def test_constant_delay_is_exact_and_order_is_kept() -> None:
    due = _run(InjectionConfig(delay_s=0.02), 100)
    assert due == [k * MS + 20 * MS for k in range(100)]


def test_uniform_jitter_stays_within_its_bounds_and_is_centred() -> None:
    cfg = InjectionConfig(delay_s=0.02, jitter_s=0.002, keep_order=False, seed=3)
    delays = [d - k * MS for k, d in enumerate(_run(cfg, 20_000)) if d is not None]
    assert min(delays) >= 18 * MS
    assert max(delays) <= 22 * MS
    assert statistics.mean(delays) == pytest.approx(20 * MS, abs=0.05 * MS)
    # U(-a, a) has standard deviation a / sqrt(3)
    assert statistics.pstdev(delays) == pytest.approx(2 * MS / math.sqrt(3), rel=0.05)


def test_normal_jitter_has_the_configured_deviation_and_never_goes_negative() -> None:
    cfg = InjectionConfig(delay_s=0.01, jitter_s=0.002, jitter_dist="normal", keep_order=False)
    delays = [d - k * MS for k, d in enumerate(_run(cfg, 20_000)) if d is not None]
    assert statistics.pstdev(delays) == pytest.approx(2 * MS, rel=0.05)
    assert statistics.mean(delays) == pytest.approx(10 * MS, abs=0.1 * MS)
    wide = InjectionConfig(delay_s=0.001, jitter_s=0.01, jitter_dist="normal", keep_order=False)
    assert all(d >= k * MS for k, d in enumerate(_run(wide, 5_000)) if d is not None)


def test_keep_order_never_delivers_before_the_previous_message() -> None:
    cfg = InjectionConfig(delay_s=0.01, jitter_s=0.005, seed=1)
    due = [d for d in _run(cfg, 5_000) if d is not None]
    assert all(b >= a for a, b in itertools.pairwise(due))
    reordering = InjectionConfig(delay_s=0.01, jitter_s=0.005, seed=1, keep_order=False)
    due2 = [d for d in _run(reordering, 5_000) if d is not None]
    assert any(b < a for a, b in itertools.pairwise(due2))


@pytest.mark.parametrize("loss", [0.0, 0.1, 0.5, 1.0])
def test_loss_drops_the_configured_fraction(loss: float) -> None:
    n = 20_000
    inj = Injector(InjectionConfig(loss=loss, seed=7))
    kept = sum(inj.schedule(k) is not None for k in range(n))
    # binomial: 5 standard deviations
    assert abs((n - kept) - loss * n) <= 5 * math.sqrt(n * loss * (1 - loss)) + 1e-9
    assert inj.dropped["loss"] == n - kept
    assert inj.sent == n


def test_same_seed_same_decisions_other_seed_other_decisions() -> None:
    cfg = InjectionConfig(delay_s=0.01, jitter_s=0.003, loss=0.2, seed=42)
    assert _run(cfg, 2_000) == _run(cfg, 2_000)
    other = InjectionConfig(delay_s=0.01, jitter_s=0.003, loss=0.2, seed=43)
    assert _run(cfg, 2_000) != _run(other, 2_000)


def test_outages_drop_exactly_the_messages_inside_the_windows() -> None:
    cfg = InjectionConfig(outage_s=0.2, outage_period_s=1.0, delay_s=0.005)
    due = _run(cfg, 5_000)  # 5 s at 1 kHz; windows start at 1 s, 2 s, 3 s, 4 s
    for k, d in enumerate(due):
        in_window = k >= 1000 and (k - 1000) % 1000 < 200
        assert (d is None) == in_window, k
    assert sum(d is None for d in due) == 4 * 200


def test_outage_offset_moves_the_first_window() -> None:
    cfg = InjectionConfig(outage_s=0.1, outage_period_s=1.0, outage_offset_s=0.0)
    due = _run(cfg, 1_000)
    assert all(d is None for d in due[:100])
    assert all(d is not None for d in due[100:])


def test_reliable_messages_are_never_lost_and_wait_for_the_outage_to_end() -> None:
    cfg = InjectionConfig(loss=1.0, outage_s=0.2, outage_period_s=1.0, delay_s=0.01)
    inj = Injector(cfg)
    assert inj.schedule(0, reliable=True) == 10 * MS
    assert inj.schedule(1, reliable=False) is None  # loss 1.0
    # inside the first outage [1 s, 1.2 s): held to its end, then delayed
    assert inj.schedule(1_050 * MS, reliable=True) == 1_200 * MS + 10 * MS


def test_ticks_and_nanoseconds_give_the_same_schedule() -> None:
    cfg = InjectionConfig(
        delay_s=0.02, jitter_s=0.003, loss=0.1, seed=5, outage_s=0.05, outage_period_s=0.5
    )
    in_ns = _run(cfg, 3_000)
    in_ticks = _run(cfg, 3_000, unit_ns=MS)
    assert [d is None for d in in_ns] == [d is None for d in in_ticks]
    for ns, tick in zip(in_ns, in_ticks, strict=True):
        if ns is not None and tick is not None:
            assert abs(tick - ns / MS) <= 1.0  # rounded to whole ticks


def test_delay_line_releases_items_when_due_in_order() -> None:
    line: DelayLine[int] = DelayLine(InjectionConfig(delay_s=0.02), unit_ns=MS)  # 1 kHz ticks
    released: list[tuple[int, int]] = []
    tick = 0
    for k in range(100):
        line.push(k, tick)
        released.extend((tick, item) for item in line.pop_due(tick))
        tick += 1
    while len(line):
        released.extend((tick, item) for item in line.pop_due(tick))
        tick += 1
    assert [item for _, item in released] == list(range(100))
    assert all(t - item == 20 for t, item in released)
    assert line.next_due() is None


def test_delay_line_with_reordering_pops_by_delivery_time() -> None:
    line: DelayLine[int] = DelayLine(InjectionConfig(delay_s=0.01, jitter_s=0.01, keep_order=False))
    dues = {k: line.push(k, k * MS) for k in range(200)}
    out = line.pop_due_with_time(10**12)
    assert [t for t, _ in out] == sorted(t for t in dues.values() if t is not None)
    assert len(line) == 0
    assert line.clear() == 0


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [
        ({"delay_s": -0.001}, "delay_s"),
        ({"delay_s": math.nan}, "delay_s"),
        ({"delay_s": "20ms"}, "delay_s"),
        ({"jitter_s": math.inf}, "jitter_s"),
        ({"delay_s": 50.0, "jitter_s": 20.0}, "exceeds"),
        ({"jitter_dist": "cauchy"}, "jitter_dist"),
        ({"loss": 1.5}, "loss"),
        ({"loss": True}, "loss"),
        ({"outage_s": 0.2}, "period"),
        ({"outage_s": 0.2, "outage_period_s": 0.1}, "period"),
        ({"outage_offset_s": -1.0}, "offset"),
        ({"seed": 1.5}, "seed"),
    ],
)
def test_bad_injection_configs_are_refused(kwargs: dict[str, object], needle: str) -> None:
    with pytest.raises(ProtocolError, match=needle):
        InjectionConfig(**kwargs)  # type: ignore[arg-type]


def test_bad_clock_units_are_refused() -> None:
    with pytest.raises(ProtocolError, match="unit_ns"):
        Injector(InjectionConfig(), unit_ns=0)


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("200ms/5s", (0.2, 5.0)),
        ("200ms every 5s", (0.2, 5.0)),
        ("0.5/10", (0.5, 10.0)),
        ("none", (0.0, 0.0)),
        ("", (0.0, 0.0)),
    ],
)
def test_outage_strings(text: str, expected: tuple[float, float]) -> None:
    assert parse_outage(text) == pytest.approx(expected)


@pytest.mark.parametrize("text", ["200ms", "5s/200ms", "soon/5s", "200ms/later"])
def test_bad_outage_strings_name_the_value(text: str) -> None:
    with pytest.raises(ProtocolError, match="outage"):
        parse_outage(text)


def test_cli_options_build_the_config_and_round_trip() -> None:
    parser = argparse.ArgumentParser()
    add_injection_arguments(parser)
    args = parser.parse_args(
        [
            "--latency",
            "20ms",
            "--jitter",
            "2ms",
            "--jitter-dist",
            "normal",
            "--loss",
            "10%",
            "--outage",
            "200ms/5s",
            "--injection-seed",
            "9",
            "--reorder",
        ]
    )
    cfg = injection_config_from_args(args)
    assert cfg == InjectionConfig(
        delay_s=0.02,
        jitter_s=0.002,
        jitter_dist="normal",
        loss=0.1,
        outage_s=0.2,
        outage_period_s=5.0,
        seed=9,
        keep_order=False,
    )
    again = injection_config_from_args(parser.parse_args(cfg.to_cli_args()))
    assert again == cfg


def test_prefixed_cli_options_configure_one_direction() -> None:
    parser = argparse.ArgumentParser()
    add_injection_arguments(parser, prefix="l2r-", direction="local → remote")
    add_injection_arguments(parser, prefix="r2l-", direction="remote → local")
    args = parser.parse_args(["--l2r-latency", "20ms", "--r2l-latency", "35ms"])
    assert injection_config_from_args(args, prefix="l2r-").delay_s == pytest.approx(0.02)
    assert injection_config_from_args(args, prefix="r2l-").delay_s == pytest.approx(0.035)


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--latency", "fast"], "--latency"),
        (["--jitter=-2ms"], "--jitter"),
        (["--loss", "110%"], "--loss"),
        (["--outage", "1s/1s"], "outage"),
    ],
)
def test_bad_cli_values_get_a_clear_error(argv: list[str], needle: str) -> None:
    parser = argparse.ArgumentParser()
    add_injection_arguments(parser)
    with pytest.raises(ProtocolError, match=needle):
        injection_config_from_args(parser.parse_args(argv))
