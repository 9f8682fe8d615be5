"""Does rerun-sdk alone grow in memory while it logs? The recording writer's growth, isolated.

The soak (``benchmarks.bench_soak``) sees each recording writer grow by about 6 MB a
minute. This script takes telemap out of it: one ``RecordingStream`` with a file sink,
twelve scalar time series sent with ``send_columns`` in blocks of 100 rows (what a writer
sends for a site at 1 kHz every 0.1 s), as fast as Rerun takes them, and prints the
process's resident memory every simulated minute. ``--segment S`` starts a new stream
(and file) every S simulated seconds, the workaround tried.

    python tools/rerun_memory.py [--minutes 10] [--segment 120]

Measured with rerun-sdk 0.41.0 on the 2-core VM: 109 → 122 MB from the first to the
ninth simulated minute without segments, 109 → 116 MB with a new stream every 120 s; so
the growth is Rerun's own (upstream: rerun-io/rerun#12623, open), and segmenting only
halves it.
"""

from __future__ import annotations

import argparse
import gc
import tempfile
from pathlib import Path

import numpy as np


def _rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS"):
            return int(line.split()[1]) / 1024
    return float("nan")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--minutes", type=float, default=10.0)
    p.add_argument("--segment", type=float, default=None, metavar="S")
    args = p.parse_args(argv)
    import rerun as rr

    rows = 100
    blocks = round(args.minutes * 60_000 / rows)
    per_segment = None if args.segment is None else max(1, round(args.segment * 1000 / rows))
    with tempfile.TemporaryDirectory() as tmp:

        def stream(i: int) -> rr.RecordingStream:
            s = rr.RecordingStream("rerun-memory", recording_id="rerun-memory")
            s.set_sinks(rr.FileSink(str(Path(tmp) / f"part{i}.rrd")))
            return s

        seg, rec = 0, stream(0)
        rng = np.random.default_rng(0)
        for b in range(blocks):
            if per_segment is not None and b and b % per_segment == 0:
                rec.flush()
                rec.disconnect()
                del rec
                gc.collect()
                seg += 1
                rec = stream(seg)
            t = (b * rows + np.arange(rows)) * 1e-3
            for k in range(12):
                rec.send_columns(
                    f"plots/s{k}/local",
                    indexes=[rr.TimeColumn("sim_time", duration=t)],
                    columns=rr.Scalars.columns(scalars=rng.random(rows)),
                )
            if b % 600 == 0:
                minute = b * rows / 60_000
                print(f"{minute:5.1f} simulated min  RSS {_rss_mb():7.1f} MB", flush=True)
        rec.flush()
        print(f"end                 RSS {_rss_mb():7.1f} MB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
