"""``--realtime`` and ``--cpu``: SCHED_FIFO, locked memory, one CPU per site, real processes."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from telemap.errors import ConfigError
from telemap.realtime import allowed_cpus, check_cpu
from tests.site_procs import run_demo

linux_only = pytest.mark.skipif(
    not hasattr(os, "sched_setaffinity"), reason="CPU affinity is Linux's"
)

_PIN_PROBE = """
import json, os, sys, threading, time
from telemap.realtime import pin_to_cpu
stop = threading.Event()
before = [threading.Thread(target=stop.wait) for _ in range(3)]
for t in before:
    t.start()
pin_to_cpu(int(sys.argv[1]))
after = threading.Thread(target=stop.wait)
after.start()
time.sleep(0.05)
tasks = {t: sorted(os.sched_getaffinity(int(t))) for t in os.listdir("/proc/self/task")}
stop.set()
print(json.dumps({"tasks": tasks, "after": after.native_id}))
"""


@linux_only
def test_pinning_puts_every_thread_and_the_later_ones_on_the_cpu() -> None:
    cpu = max(allowed_cpus())
    out = subprocess.run(
        [sys.executable, "-c", _PIN_PROBE, str(cpu)],
        capture_output=True, text=True, timeout=60, check=True,
    )  # fmt: skip
    probe = json.loads(out.stdout)
    assert len(probe["tasks"]) >= 5  # main, three before, one after
    assert all(cpus == [cpu] for cpus in probe["tasks"].values()), probe
    assert str(probe["after"]) in probe["tasks"]


@linux_only
def test_a_cpu_the_process_may_not_use_is_refused_naming_the_allowed_ones() -> None:
    allowed = allowed_cpus()
    bad = max(allowed) + 1
    with pytest.raises(ConfigError, match=rf"--cpu {bad}: not a CPU .*one of {min(allowed)}"):
        check_cpu(bad)
    with pytest.raises(ConfigError, match="--cpu -1"):
        check_cpu(-1)


@linux_only
@pytest.mark.skipif(len(allowed_cpus()) < 2, reason="needs two CPUs")
def test_a_realtime_demo_runs_each_site_under_fifo_on_a_cpu_of_its_own(tmp_path: Path) -> None:
    summary, out = run_demo(
        tmp_path, "rt", "--duration", "2s", "--realtime", "--no-record", "--latency", "5ms"
    )
    timing = {site: summary["sites"][site]["timing"] for site in ("local", "remote")}
    first, second = sorted(allowed_cpus())[:2]
    assert timing["local"]["cpu"] == first
    assert timing["remote"]["cpu"] == second
    for site in ("local", "remote"):
        rt = timing[site]["realtime"]
        # root (as on the CI machine) gets SCHED_FIFO 80; elsewhere the refusal is named
        assert rt["fifo_priority"] == 80 or any("SCHED_FIFO" in p for p in rt["problems"]), rt
        assert rt["wakeup_latency_us"] == 0 or any("wake-up" in p for p in rt["problems"]), rt
    assert summary["exit_codes"] == {"local": 0, "remote": 0, "router": 0}, out


def test_freezing_the_start_up_objects_takes_them_out_of_a_full_collection() -> None:
    """What the loop does before its first tick (telemap.core.loop.freeze_startup_objects)."""
    import gc

    from telemap.core.loop import freeze_startup_objects

    try:
        frozen = freeze_startup_objects()
        assert frozen == gc.get_freeze_count() > 1_000  # this process's modules, at least
        tracked = len(gc.get_objects())
        assert tracked < frozen  # what a full collection still walks
    finally:
        gc.unfreeze()  # the rest of the test session collects as before


_BLAS_PROBE = """
import sys
import numpy as np

def vm_kb():
    for line in open("/proc/self/status"):
        if line.startswith("VmSize:"):
            return int(line.split()[1])

if sys.argv[1] == "warm":
    from telemap.core.loop import warm_up_blas
    warm_up_blas()
a = np.random.default_rng(0).random((3, 3))
before = vm_kb()
a.dot(a.T)  # the operator's hand does this every tick (robot.operator_hand)
print(vm_kb() - before)
"""


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="reads /proc")
def test_the_loop_sets_up_numpy_s_blas_before_its_first_tick() -> None:
    """A thread's first matrix product maps OpenBLAS's buffer, which ``mlockall`` then fills
    inside the tick that makes it (core.loop.warm_up_blas): after the loop's warm-up, the
    operator's 3x3 product maps nothing."""
    grown = {
        mode: int(subprocess.run(
            [sys.executable, "-c", _BLAS_PROBE, mode], capture_output=True, text=True,
            check=True,
        ).stdout)
        for mode in ("cold", "warm")
    }  # fmt: skip
    assert grown["cold"] >= 8 * 1024, grown  # what the warm-up is for (32 MB with OpenBLAS)
    assert grown["warm"] < 1024, grown


_LATENCY_DEVICE = Path("/dev/cpu_dma_latency")

_LATENCY_PROBE = """
import json, sys
from telemap.realtime import enter_realtime
status = enter_realtime(None, other_threads=None)
print(json.dumps(status.as_dict()), flush=True)
sys.stdin.read()  # held until the test kills this process
"""


def _cpu_latency_us() -> int:
    """The kernel's wake-up latency target now: the smallest open request [µs]."""
    import struct

    with _LATENCY_DEVICE.open("rb") as f:
        return int(struct.unpack("=i", f.read(4))[0])


@pytest.mark.skipif(
    not (_LATENCY_DEVICE.exists() and os.access(_LATENCY_DEVICE, os.R_OK | os.W_OK)),
    reason="needs Linux's PM QoS device /dev/cpu_dma_latency, and root",
)
def test_realtime_holds_the_cpus_awake_for_the_process_s_life_and_a_kill_releases_it() -> None:
    """``--realtime`` keeps idle CPUs polling (wake-up latency 0 µs) while the process runs;
    a kill -9 leaves no request behind (the kernel drops it with the process's files)."""
    import signal

    before = _cpu_latency_us()
    assert before > 0  # nothing else holds the machine at 0 µs now
    proc = subprocess.Popen(
        [sys.executable, "-c", _LATENCY_PROBE], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
        text=True,
    )  # fmt: skip
    try:
        assert proc.stdout is not None
        status = json.loads(proc.stdout.readline())
        assert status["wakeup_latency_us"] == 0, status
        assert not any("wake-up" in p for p in status["problems"]), status
        assert _cpu_latency_us() == 0
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    assert _cpu_latency_us() == before


def test_a_refused_wakeup_latency_request_is_one_reason_naming_the_device(
    tmp_path: Path,
) -> None:
    from telemap.realtime import hold_wakeup_latency

    missing = tmp_path / "no-such-device"
    reason = hold_wakeup_latency(0, device=str(missing))
    assert reason is not None
    assert str(missing) in reason
    assert "refused" in reason
    reason = hold_wakeup_latency(0, device=str(tmp_path))  # a directory: not writable
    assert reason is not None
    assert str(tmp_path) in reason
    with pytest.raises(ValueError, match="wake-up latency must be in"):
        hold_wakeup_latency(-1)
