"""Why a tick was late (telemap.core.late_ticks): the classification, and this thread's
real resource usage for a tick that blocks and one that computes."""

from __future__ import annotations

import time
from types import SimpleNamespace

import pytest

from telemap.core.late_ticks import BURST_GAP_S, CAUSES, MAX_BURSTS, LateTickCauses

PERIOD_NS = 1_000_000


@pytest.mark.parametrize(
    ("work_s", "cpu_s", "voluntary", "involuntary", "cause"),
    [
        (0.0008, 0.0008, 0, 0, "woke_late"),  # the work fits: the tick started late
        (0.0030, 0.0005, 2, 0, "waited"),  # blocked during the work
        (0.0030, 0.0010, 0, 1, "preempted"),  # another task took the CPU
        (0.0030, 0.0029, 0, 0, "on_cpu"),  # the work itself was long
        (0.0030, 0.0005, 0, 0, "off_cpu_unseen"),  # off the CPU, and no switch: the host
        (0.0030, 0.0030, 1, 1, "waited"),  # a block is named before a preemption
    ],
)
def test_each_cause(
    work_s: float, cpu_s: float, voluntary: int, involuntary: int, cause: str
) -> None:
    assert LateTickCauses.classify(work_s, 1e-3, cpu_s, voluntary, involuntary) == cause


def test_a_late_start_is_the_wake_up_s_own_or_a_block_on_waking() -> None:
    # the sleep alone is one voluntary switch; more: waking, it waited (the GIL, a lock)
    assert LateTickCauses.classify(0.0005, 1e-3, 0.0005, 0, 0, wake_voluntary=1) == "woke_late"
    assert LateTickCauses.classify(0.0005, 1e-3, 0.0005, 0, 0, wake_voluntary=0) == "woke_late"
    assert LateTickCauses.classify(0.0005, 1e-3, 0.0005, 0, 0, wake_voluntary=3) == "woke_blocked"
    # a long work is classified by the work, whatever the wake-up did
    assert LateTickCauses.classify(0.003, 1e-3, 0.0029, 0, 0, wake_voluntary=3) == "on_cpu"


def test_the_wake_up_s_switches_are_those_between_the_end_of_a_tick_and_the_next_start() -> None:
    u = {"nvcsw": 5}

    def usage() -> SimpleNamespace:
        return SimpleNamespace(ru_utime=0.0, ru_stime=0.0, ru_nvcsw=u["nvcsw"], ru_nivcsw=0)

    causes = LateTickCauses(usage)
    causes.tick_started(0)
    causes.tick_ended()
    u["nvcsw"] = 8  # the sleep, then two blocks on waking
    causes.tick_started(1_500_000)
    assert causes.late(2_100_000, PERIOD_NS) == "woke_blocked"
    causes.tick_ended()
    u["nvcsw"] = 9  # the sleep alone
    causes.tick_started(3_500_000)
    assert causes.late(4_100_000, PERIOD_NS) == "woke_late"


def test_counts_come_from_the_usage_between_the_start_and_the_end_of_the_tick() -> None:
    usage = [SimpleNamespace(ru_utime=1.0, ru_stime=0.5, ru_nvcsw=10, ru_nivcsw=3)]
    causes = LateTickCauses(lambda: usage[0])
    causes.tick_started(0)
    # 4 ms of work, 3.9 ms of it on the CPU, no switch
    usage[0] = SimpleNamespace(ru_utime=1.0039, ru_stime=0.5, ru_nvcsw=10, ru_nivcsw=3)
    assert causes.late(4_000_000, PERIOD_NS) == "on_cpu"
    causes.tick_started(10_000_000)
    usage[0] = SimpleNamespace(ru_utime=1.0040, ru_stime=0.5, ru_nvcsw=11, ru_nivcsw=3)
    assert causes.late(14_000_000, PERIOD_NS) == "waited"
    assert causes.counts == {**dict.fromkeys(CAUSES, 0), "on_cpu": 1, "waited": 1}


def test_a_late_tick_before_any_start_is_a_late_wake_up() -> None:
    causes = LateTickCauses()
    assert causes.late(5_000_000, PERIOD_NS) == "woke_late"
    assert causes.counts["woke_late"] == 1  # counted all the same: one cause per late tick


def test_a_tick_that_sleeps_is_told_apart_from_one_that_computes() -> None:
    """Real getrusage of this thread: a sleep is a voluntary switch; a busy loop is not."""
    causes = LateTickCauses()
    causes.tick_started(time.monotonic_ns())
    time.sleep(0.005)
    assert causes.late(time.monotonic_ns(), PERIOD_NS) == "waited"
    causes.tick_started(time.monotonic_ns())
    end = time.perf_counter() + 0.005
    while time.perf_counter() < end:
        pass
    # on a busy machine the scheduler may take the CPU away meanwhile: never "waited"
    assert causes.late(time.monotonic_ns(), PERIOD_NS) in ("on_cpu", "preempted", "off_cpu_unseen")
    assert sum(causes.counts.values()) == 2


def test_late_ticks_close_together_are_one_burst_with_its_times_and_causes() -> None:
    usage = SimpleNamespace(ru_utime=0.0, ru_stime=0.0, ru_nvcsw=0, ru_nivcsw=0)
    causes = LateTickCauses(lambda: usage)
    ms = 1_000_000
    t0 = 7_000 * ms  # the monotonic clock's origin is not the loop's
    causes.tick_started(t0)  # the first tick: time 0 of the bursts
    for k in (2000, 2001, 2002, 2050):  # one burst at 2 s (gaps under BURST_GAP_S) ...
        causes.tick_started(t0 + k * ms)
        causes.late(t0 + k * ms + ms // 2, PERIOD_NS)
    causes.tick_started(t0 + 2050 * ms + round(BURST_GAP_S * 1e9) + ms)  # ... a second one
    causes.late(t0 + 2200 * ms, PERIOD_NS)
    assert [(b["start_s"], b["ticks"]) for b in causes.bursts] == [(2.0005, 4), (2.2, 1)]
    assert causes.bursts[0]["end_s"] == 2.0505
    assert causes.bursts[0]["causes"] == {"woke_late": 4}
    assert sum(b["ticks"] for b in causes.bursts) == sum(causes.counts.values())


def test_bursts_beyond_the_cap_are_counted_not_kept() -> None:
    causes = LateTickCauses(
        lambda: SimpleNamespace(ru_utime=0.0, ru_stime=0.0, ru_nvcsw=0, ru_nivcsw=0)
    )
    causes.tick_started(0)
    gap = round(2 * BURST_GAP_S * 1e9)
    for i in range(MAX_BURSTS + 5):
        causes.late((i + 1) * gap, PERIOD_NS)
    assert len(causes.bursts) == MAX_BURSTS
    assert causes.bursts_dropped == 5
    assert sum(b["ticks"] for b in causes.bursts) + causes.bursts_dropped == MAX_BURSTS + 5
