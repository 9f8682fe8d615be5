"""The recording writer's memory alone: a real writer process fed a site's rows at real speed.

``benchmarks.bench_soak`` measures the writers inside the whole demo (10 minutes, a
router, two sites at 1 kHz). This drives one :class:`telemap.core.recording.Recorder` (its
writer process, the site's scalars and vectors, the remote's pick-and-place scene) with
synthetic rows: 200 a second (the sites record every 5th tick) handed over every 0.5 s,
as a site does, plus ``--objects-hz`` object sets a second (the remote logs its objects at
the perception's 30 Hz while a board moves) and ``--events-hz`` events; ``--pace`` feeds
that many simulated seconds per second (Rerun's batcher ticks in wall time: only pace 1 is
what a site does). It samples the writer's resident memory (``VmRSS``) every simulated
minute and prints the figures of ``bench_soak``: growth after the first minute, growth
above the first minute's peak, slope over the second half.

    python -m benchmarks.bench_writer [--minutes 10] [--objects-hz 30] [--events-hz 1]
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks._common import memory_figures, print_table, rss_mb, write_results

ROWS_PER_S = 200
HAND_OVER_S = 0.5
"""A site hands its rows to the writer every 0.5 s (``RecordingConfig.flush_period_s``)."""
SAMPLE_EVERY_ROWS = 5 * ROWS_PER_S


def run(minutes: float, objects_hz: float, events_hz: float, pace: float) -> dict[str, Any]:
    """One writer; returns its memory figures and how far the feed fell behind."""
    from telemap.core.recording import Recorder, RecordingConfig, SceneSpec
    from telemap.core.site_base import SCALARS, VECTORS
    from telemap.robot.scene import load_scenario

    ws = load_scenario("pick-and-place").workspace("remote")
    rng = np.random.default_rng(0)
    n_rows = round(minutes * 60 * ROWS_PER_S)
    obj_every = round(ROWS_PER_S / objects_hz) if objects_hz > 0 else 0
    ev_every = round(ROWS_PER_S / events_hz) if events_hz > 0 else 0
    labels = list(ws.object_ids)
    samples: list[tuple[float, float]] = []
    behind = 0
    with tempfile.TemporaryDirectory() as tmp:
        cfg = RecordingConfig(  # a block per 0.5 simulated s, at any pace
            run_id="bench-writer", path=Path(tmp) / "remote.rrd", flush_period_s=HAND_OVER_S / pace
        )
        rec = Recorder(cfg, "remote", SCALARS, VECTORS, scene=SceneSpec.of(ws))
        pid = rec.writer_pid
        quat = np.array([1.0, 0.0, 0.0, 0.0])
        t0 = time.monotonic()
        for i in range(n_rows):
            t = i / ROWS_PER_S
            rec.sample(t, rng.random(len(SCALARS)), rng.random((len(VECTORS), 3)), quat,
                       rng.random(7), 0.04)  # fmt: skip
            if obj_every and i % obj_every == 0:
                rec.objects(t, ws.positions_m + rng.normal(0, 1e-3, ws.positions_m.shape), labels)
            if ev_every and i % ev_every == 0:
                rec.event(t, f"event {i}")
            if i % SAMPLE_EVERY_ROWS == 0:
                samples.append((t, rss_mb(pid) or math.nan))
                behind = max(behind, rec.queued)
            lag = t / pace - (time.monotonic() - t0)
            if lag > 0:
                time.sleep(lag)
        samples.append((n_rows / ROWS_PER_S, rss_mb(pid) or math.nan))
        rec.close()
        wall_s = time.monotonic() - t0
    out = memory_figures(samples, 60.0)
    out.update(wall_s=wall_s, most_items_queued=behind, errors=rec.errors)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=10.0, help="simulated minutes")
    parser.add_argument("--objects-hz", type=float, default=30.0)
    parser.add_argument("--events-hz", type=float, default=1.0)
    parser.add_argument("--pace", type=float, default=1.0, help="simulated s per wall s")
    args = parser.parse_args()
    r = run(args.minutes, args.objects_hz, args.events_hz, args.pace)
    print_table(
        f"recording writer, {args.minutes:g} simulated min at pace {args.pace:g}, "
        f"{args.objects_hz:g} object sets/s, {args.events_hz:g} events/s: VmRSS [MB]",
        ["first", "at 60 s", "last", "growth", "above the peak before 60 s", "MB/min, 2nd half"],
        [[r["first"], r["settled"], r["last"], r["growth_after_settle"],
          r["above_warmup_peak"], r["slope_second_half_mb_per_min"]]],
    )  # fmt: skip
    print(
        "every simulated minute:", " ".join(f"{rss:.1f}" for t, rss in r["samples"] if t % 60 == 0)
    )
    write_results("bench_writer", {"args": vars(args), **r})


if __name__ == "__main__":
    main()
