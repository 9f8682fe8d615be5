"""The results of a sweep: ``DIR/trials.parquet`` and ``DIR/trials.csv``, one row a trial.

Rows are keyed by the hash of their trial's full configuration and seed
(:func:`telemap.cli.experiment.sweep.trial_config`): a finished trial is skipped when the
same sweep runs again. Each finished trial is appended at once; both files are rewritten
whole through a temporary file and an atomic rename, so a kill never leaves half a file
(a few thousand rows take milliseconds).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq


class TrialStore:
    """The finished trials of a sweep directory.

    Args:
        out_dir: The sweep's output directory (created if missing).
    """

    def __init__(self, out_dir: Path) -> None:
        self.out_dir = Path(out_dir)
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self.parquet = self.out_dir / "trials.parquet"
        self.csv = self.out_dir / "trials.csv"
        self.rows: list[dict[str, Any]] = []
        if self.parquet.exists():
            self.rows = pq.read_table(self.parquet).to_pylist()
        self.keys = {r["key"] for r in self.rows}

    def __contains__(self, key: str) -> bool:
        return key in self.keys

    def append(self, row: dict[str, Any]) -> None:
        """Add a finished trial's row and write both files."""
        if row["key"] in self.keys:
            return
        self.rows.append(row)
        self.keys.add(row["key"])
        self._write()

    def _write(self) -> None:
        columns: dict[str, None] = {}
        for r in self.rows:
            columns.update(dict.fromkeys(r))
        table = pa.Table.from_pylist([{c: r.get(c) for c in columns} for r in self.rows])
        for path, write in (
            (self.parquet, lambda p: pq.write_table(table, p)),
            (self.csv, lambda p: pacsv.write_csv(table, p)),
        ):
            tmp = path.with_name(path.name + ".tmp")
            write(tmp)
            os.replace(tmp, path)
