"""Grid lines of a workspace and their images under a mapping (for figures and recordings)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from telemap.mapping.base import FloatArray, Mapping, vec3
from telemap.mapping.errors import MappingError

MAX_LINES = 20_000


def grid_lines(
    lo_m: ArrayLike, hi_m: ArrayLike, spacing_m: float, samples_per_line: int = 60
) -> FloatArray:
    """Straight grid lines filling the box [lo, hi] [m], parallel to the three axes.

    Args:
        lo_m: Lower corner (3,) [m].
        hi_m: Upper corner (3,) [m], > lo on every axis.
        spacing_m: Distance between neighbouring lines [m], > 0.
        samples_per_line: Points per line (>= 2), so that mapped lines can bend.

    Returns:
        (L, samples_per_line, 3) points [m].

    Raises:
        MappingError: Bad box, spacing or sample count, or more than 20 000 lines.
    """
    lo = np.array(vec3(lo_m, "lo_m"))
    hi = np.array(vec3(hi_m, "hi_m"))
    if not np.all(hi > lo):
        raise MappingError(f"grid box must have hi > lo on every axis, got {lo} and {hi}")
    if not (isinstance(spacing_m, (int, float)) and np.isfinite(spacing_m) and spacing_m > 0):
        raise MappingError(f"grid spacing must be a positive length [m], got {spacing_m!r}")
    if not (isinstance(samples_per_line, int) and samples_per_line >= 2):
        raise MappingError(f"samples_per_line must be an integer >= 2, got {samples_per_line!r}")
    ticks = [np.arange(lo[k], hi[k] + 1e-9, spacing_m) for k in range(3)]
    n_lines = sum(len(ticks[(k + 1) % 3]) * len(ticks[(k + 2) % 3]) for k in range(3))
    if n_lines > MAX_LINES:
        raise MappingError(
            f"grid spacing {spacing_m} m gives {n_lines} lines in the box (max {MAX_LINES}); "
            f"use a larger spacing"
        )
    s = np.linspace(0.0, 1.0, samples_per_line)
    lines = []
    for k in range(3):
        a, b = (k + 1) % 3, (k + 2) % 3
        for ta in ticks[a]:
            for tb in ticks[b]:
                line = np.empty((samples_per_line, 3))
                line[:, k] = lo[k] + s * (hi[k] - lo[k])
                line[:, a] = ta
                line[:, b] = tb
                lines.append(line)
    return np.array(lines)


def map_lines(
    m: Mapping, lines: ArrayLike, *, backward: bool = False, center: int | None = None
) -> FloatArray:
    """Images (L, S, 3) [m] of grid lines (L, S, 3) under ``m`` (or its inverse).

    ``center`` is passed to the batch form: None lets the locally linear mapping use each
    point's nearest object as centre.
    """
    arr = np.asarray(lines, dtype=np.float64)
    if arr.ndim != 3 or arr.shape[2] != 3:
        raise MappingError(f"lines must have shape (L, S, 3), got {arr.shape}")
    flat = arr.reshape(-1, 3)
    out = m.backward_batch(flat, center) if backward else m.forward_batch(flat, center)
    return out.reshape(arr.shape)
