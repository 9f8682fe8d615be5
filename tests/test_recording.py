"""Recorder: buffered samples reach the .rrd file, read back with Rerun's own reader."""

import os
import time
from pathlib import Path

import numpy as np
import pytest

from telemap import ConfigError
from telemap.core.recording import (
    Recorder,
    RecordingConfig,
    read_entities,
    read_scalars,
    read_series,
)
from telemap.core.recording.writer import WRITER_NICE


def test_samples_events_and_objects_are_read_back(tmp_path: Path) -> None:
    path = tmp_path / "local.rrd"
    cfg = RecordingConfig(run_id="run-1", path=path, flush_period_s=0.05, capacity=64)
    rng = np.random.default_rng(0)
    n = 300
    with Recorder(cfg, "local", scalars=("tracking_error_m", "latency_ms")) as rec:
        rec.objects(0.0, rng.normal(size=(5, 3)), [f"cup{i}" for i in range(5)])
        rec.event(0.0, "peer appeared")
        for i in range(n):
            vec = np.array([[i * 1e-3, 0.0, 0.5], [0.0, i * 1e-3, 0.5]])
            rec.sample(i * 1e-3, [i * 1e-4, 20.0], vec, np.array([1.0, 0, 0, 0]))
    rows = read_entities(path)
    for entity in (
        "local/world/ee/pose",
        "local/world/ee/trajectory",
        "local/world/target",
        "local/world/objects",
        "plots/tracking_error_m/local",
        "plots/latency_ms/local",
        "events/local",
    ):
        assert rows.get(entity, 0) > 0, f"{entity} missing from {sorted(rows)}"
    t, v = read_scalars(path, "plots/tracking_error_m/local")
    assert len(t) == n
    np.testing.assert_allclose(t, np.arange(n) * 1e-3, atol=1e-9)
    np.testing.assert_allclose(v, np.arange(n) * 1e-4)
    assert rec.errors == 0


def test_object_sets_of_a_file_recording_are_one_column_block(tmp_path: Path) -> None:
    """A file-only recording sends the object sets (30 Hz while a board moves) with the next
    block of columns, as one chunk (rerun's file sink keeps an index entry per chunk in
    memory); every set comes back with its time, positions and labels."""
    from rerun.chunk import RrdReader

    path = tmp_path / "remote.rrd"
    cfg = RecordingConfig(run_id="objects", path=path, flush_period_s=0.05, capacity=64)
    rng = np.random.default_rng(1)
    sets = [rng.normal(size=(4, 3)) for _ in range(8)]
    with Recorder(cfg, "remote", scalars=("age_ms",)) as rec:
        for k, objects in enumerate(sets):  # 1 s of simulated time per set
            rec.objects(float(k), objects, ["a", "b", "c", "d"])
            for i in range(100):
                rec.sample(k + i * 1e-2, [1.0], np.zeros((2, 3)), np.array([1.0, 0, 0, 0]))
            time.sleep(0.25)  # longer than Rerun's default batching tick (200 ms)
    assert rec.errors == 0
    t, pos = read_series(path, "remote/world/objects", "Points3D:positions")
    np.testing.assert_allclose(t, np.repeat(np.arange(len(sets)), 4), atol=1e-9)
    np.testing.assert_allclose(pos, np.concatenate(sets))
    _, labels = read_series(path, "remote/world/objects", "Points3D:labels", dtype=str)
    assert labels.tolist() == ["a", "b", "c", "d"] * len(sets)
    chunks = [
        c for c in RrdReader(str(path)).store().stream()
        if c.entity_path.lstrip("/") == "remote/world/objects"
    ]  # fmt: skip
    assert len(chunks) == 1


def test_two_sites_share_one_recording_id(tmp_path: Path) -> None:
    from rerun.chunk import RrdReader

    for site in ("local", "remote"):
        cfg = RecordingConfig(run_id="shared-run", path=tmp_path / f"{site}.rrd")
        with Recorder(cfg, site, scalars=("age_ms",)) as rec:
            rec.sample(0.0, [1.0], np.zeros((2, 3)), np.array([1.0, 0, 0, 0]))
    ids = {
        e.recording_id
        for site in ("local", "remote")
        for e in RrdReader(str(tmp_path / f"{site}.rrd")).recordings()
    }
    assert ids == {"shared-run"}


def test_bad_configs_are_refused() -> None:
    with pytest.raises(ConfigError, match="run_id"):
        RecordingConfig(run_id="")
    with pytest.raises(ConfigError, match="flush period"):
        RecordingConfig(run_id="x", flush_period_s=0.0)


def test_the_blueprint_opens_a_run_at_its_newest_tick_on_the_sim_time_timeline() -> None:
    """A finished run opens at its end (whole plots, the robots where they stopped), a live
    one follows the newest tick: not t = 0, where nothing has happened yet."""
    from telemap.core.recording.writer import blueprint

    panel = blueprint().time_panel
    assert panel is not None
    assert str(panel.timeline) == "sim_time"
    assert str(panel.play_state).lower() == "following"


def _environ(pid: int) -> dict[str, str]:
    raw = Path(f"/proc/{pid}/environ").read_bytes().split(b"\0")
    return dict(kv.decode().split("=", 1) for kv in raw if b"=" in kv)


def test_the_writer_starts_with_its_allocator_setting_unless_ours_has_one(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Rerun's mimalloc returns freed pages at once in the writer (WRITER_ENV); a value the
    user set is passed on unchanged."""
    from telemap.core.recording.recorder import WRITER_ENV

    assert WRITER_ENV == {"MIMALLOC_PURGE_DELAY": "0"}
    monkeypatch.delenv("MIMALLOC_PURGE_DELAY", raising=False)
    monkeypatch.setenv("TELEMAP_TEST_MARK", "kept")
    for ours, expected in ((None, "0"), ("25", "25")):
        if ours is not None:
            monkeypatch.setenv("MIMALLOC_PURGE_DELAY", ours)
        cfg = RecordingConfig(path=tmp_path / "e.rrd", run_id="e")
        with Recorder(cfg, "local", scalars=("age_ms",)) as rec:
            env = _environ(rec.writer_pid)
        assert env["MIMALLOC_PURGE_DELAY"] == expected
        assert env["TELEMAP_TEST_MARK"] == "kept"  # the rest of the environment as ours
        assert rec.errors == 0


@pytest.mark.skipif(not hasattr(os, "SCHED_BATCH"), reason="SCHED_BATCH is Linux's")
def test_the_writer_process_and_its_threads_run_as_batch_at_nice_10(tmp_path: Path) -> None:
    """The writer must not preempt a control loop when a column block wakes it up."""
    cfg = RecordingConfig(path=tmp_path / "w.rrd", run_id="w")
    with Recorder(cfg, "local", scalars=("age_ms",)) as rec:
        pid = rec.writer_pid
        tids = [int(t) for t in os.listdir(f"/proc/{pid}/task")]
        assert len(tids) > 1  # Rerun's threads have started
        for tid in tids:
            assert os.sched_getscheduler(tid) == os.SCHED_BATCH
            assert os.getpriority(os.PRIO_PROCESS, tid) == WRITER_NICE == 10
    assert rec.errors == 0


def test_a_file_only_recording_sends_few_large_chunks_and_keeps_every_row(
    tmp_path: Path,
) -> None:
    """The file sink holds an index entry per chunk until its footer: 0.5 s chunks grew the
    writer by ~6 MB a minute. To a file alone, blocks of FILE_BLOCK_S of simulated time."""
    from rerun.chunk import RrdReader

    from telemap.core.recording.writer import FILE_BLOCK_S

    path = tmp_path / "f.rrd"
    cfg = RecordingConfig(path=path, run_id="f", capacity=500, flush_period_s=10.0)
    assert FILE_BLOCK_S >= 10.0
    n = round(1.2 * FILE_BLOCK_S * 1e3)  # 1.2 blocks at 1 ms, handed over 500 rows at a time
    with Recorder(cfg, "local", scalars=("age_ms",)) as rec:
        for i in range(n):
            rec.sample(i * 1e-3, [float(i)], np.zeros((2, 3)), np.array([1.0, 0, 0, 0]))
    chunks = [
        c for c in RrdReader(str(path)).store().stream() if c.entity_path == "/plots/age_ms/local"
    ]
    assert len(chunks) == 2  # one block, then the rest at the end (a chunk per 500 rows without)
    _t, v = read_scalars(path, "plots/age_ms/local")
    np.testing.assert_allclose(v, np.arange(n, dtype=float))
    assert rec.errors == 0
    assert rec.rows_sent == n
