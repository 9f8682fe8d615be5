"""The real-time delay thread delivers every kept payload, in order, never early, then stops."""

from __future__ import annotations

import statistics
import sys
import threading
import time
from pathlib import Path

import pytest

from telemap.protocol import InjectionConfig
from telemap.protocol.scheduler import DelayedSender
from telemap.protocol.stats import Histogram


def test_payloads_arrive_in_order_not_before_their_schedule_and_near_it() -> None:
    arrivals: list[tuple[int, bytes]] = []
    lateness = Histogram(resolution_ns=1_000)
    sender = DelayedSender(InjectionConfig(delay_s=0.02), lateness=lateness)
    sent: dict[bytes, int] = {}
    try:
        for k in range(300):  # 1 kHz for 0.3 s
            payload = k.to_bytes(2, "big")
            now = time.monotonic_ns()
            due = sender.submit(
                lambda p: arrivals.append((time.monotonic_ns(), p)), payload, now_ns=now
            )
            assert due == now + 20_000_000
            sent[payload] = now
            time.sleep(0.001)
        deadline = time.monotonic() + 3.0
        while len(arrivals) < 300 and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        sender.close()
    assert [p for _, p in arrivals] == list(sent)
    delays_ms = [(t - sent[p]) / 1e6 for t, p in arrivals]
    assert min(delays_ms) >= 20.0  # never before the schedule
    # behaviour of the delay, on the host's monotonic clock: 20 ms +- 1 ms at the median
    assert abs(statistics.median(delays_ms) - 20.0) < 1.0
    assert lateness.count == 300
    assert sender.delivered == 300


def test_loss_is_applied_and_reported_by_reason() -> None:
    got: list[bytes] = []
    sender = DelayedSender(InjectionConfig(loss=1.0))
    try:
        assert sender.submit(got.append, b"x") is None
        assert sender.last_drop_reason == "loss"
        assert sender.submit(got.append, b"cmd", reliable=True) is not None
        deadline = time.monotonic() + 2.0
        while not got and time.monotonic() < deadline:
            time.sleep(0.005)
    finally:
        sender.close()
    assert got == [b"cmd"]
    assert sender.injector_dropped == {"loss": 1, "outage": 0}


def test_close_discards_pending_payloads_and_stops_the_thread() -> None:
    got: list[bytes] = []
    before = {t.name for t in threading.enumerate()}
    sender = DelayedSender(InjectionConfig(delay_s=10.0), name="telemap-delay-test")
    assert "telemap-delay-test" in {t.name for t in threading.enumerate()} - before
    for k in range(5):
        sender.submit(got.append, bytes([k]))
    assert sender.pending() == 5
    sender.close()
    assert "telemap-delay-test" not in {t.name for t in threading.enumerate()}
    assert sender.discarded == 5
    assert got == []
    assert sender.submit(got.append, b"late") is None  # closed


def test_a_failing_send_does_not_kill_the_thread() -> None:
    errors: list[BaseException] = []
    got: list[bytes] = []

    def send(p: bytes) -> None:
        if p == b"bad":
            raise RuntimeError("boom")
        got.append(p)

    sender = DelayedSender(InjectionConfig(delay_s=0.001), on_error=errors.append)
    try:
        sender.submit(send, b"bad")
        sender.submit(send, b"good")
        deadline = time.monotonic() + 2.0
        while not got and time.monotonic() < deadline:
            time.sleep(0.005)
    finally:
        sender.close()
    assert got == [b"good"]
    assert [str(e) for e in errors] == ["boom"]


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="timer slack is Linux's")
def test_the_delivery_thread_sleeps_with_a_fine_timer_slack() -> None:
    """One sleep then wakes close to its deadline (the default slack is 50 µs)."""
    sender = DelayedSender(InjectionConfig(delay_s=0.02))
    try:
        deadline = time.monotonic() + 5.0
        tid = sender._thread.native_id
        path = Path(f"/proc/{tid}/timerslack_ns")
        while path.read_text().strip() != "1000" and time.monotonic() < deadline:
            time.sleep(0.01)
        assert path.read_text().strip() == "1000"
        assert Path("/proc/self/timerslack_ns").read_text().strip() != "1000"  # only it
    finally:
        sender.close()
