"""Reading a site's ``.rrd`` back with Rerun's own reader (tests, tools, the benchmarks).

Entity paths and component names are those of :mod:`telemap.core.recording` (its module
docstring lists the layout).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from telemap.errors import ConfigError


def read_entities(path: str | Path) -> dict[str, int]:
    """Read a ``.rrd`` back with Rerun's own reader: rows per entity path (static included).

    Uses ``rerun.chunk.RrdReader`` (rerun 0.41 has no ``rerun.dataframe``).
    """
    from rerun.chunk import RrdReader

    rows: dict[str, int] = {}
    for chunk in RrdReader(str(path)).store().stream():
        entity = chunk.entity_path.lstrip("/")
        rows[entity] = rows.get(entity, 0) + chunk.num_rows
    return rows


def read_series(
    path: str | Path,
    entity: str,
    component: str,
    timeline: str = "sim_time",
    dtype: type = float,
) -> tuple[np.ndarray, np.ndarray]:
    """Read one component of an entity back: (time, values), sorted by time.

    Args:
        path: The ``.rrd`` file.
        entity: Entity path, e.g. ``plots/latency_ms/local`` or ``remote/world/target``.
        component: Column name or its end, e.g. ``Scalars:scalars``, ``Points3D:positions``,
            ``Transform3D:translation``.
        timeline: ``sim_time`` (returned in [s]) or ``wall_time`` (returned in [ns]).
        dtype: Type of the values (``str`` for labels, e.g. ``Points3D:labels``).

    Returns:
        Times (M,) and values (M, ...) with one row per logged instance.
    """
    from rerun.chunk import RrdReader

    times: list[np.ndarray] = []
    values: list[np.ndarray] = []
    for chunk in RrdReader(str(path)).store().stream():
        if chunk.entity_path.lstrip("/") != entity.lstrip("/"):
            continue
        batch = chunk.to_record_batch()
        names = batch.schema.names
        vcols = [n for n in names if n.endswith(component)]
        if timeline not in names or not vcols:
            continue
        t = batch.column(timeline).cast("int64").to_numpy(zero_copy_only=False)
        rows = batch.column(vcols[0]).to_pylist()
        for ti, row in zip(t, rows, strict=True):
            if row is None:
                continue
            for instance in row:
                times.append(np.asarray(ti))
                values.append(np.asarray(instance, dtype=dtype))
    if not times:
        raise ConfigError(f"recording {path}: no {component!r} of entity {entity!r}")
    t_all = np.array(times, dtype=np.int64)
    v_all = np.array(values)
    order = np.argsort(t_all, kind="stable")
    t_sorted = t_all[order]
    return (t_sorted * 1e-9 if timeline == "sim_time" else t_sorted), v_all[order]


def read_scalars(path: str | Path, entity: str) -> tuple[np.ndarray, np.ndarray]:
    """Read a scalar series back: (sim_time [s], values), sorted by time."""
    return read_series(path, entity, "Scalars:scalars")


def read_static(path: str | Path) -> dict[str, set[str]]:
    """The static data of a ``.rrd``: entity path -> the component columns logged static."""
    from rerun.chunk import RrdReader

    out: dict[str, set[str]] = {}
    for chunk in RrdReader(str(path)).store().stream():
        if chunk.is_static:
            names = {n for n in chunk.to_record_batch().schema.names if ":" in n}
            out.setdefault(chunk.entity_path.lstrip("/"), set()).update(names)
    return out
