"""The mapping's grid in the recording, drawn live without costing a tick: the paper's Fig. 3.

The grid's straight lines (at z = 0, then lifted to the objects' mean height) are built
once, at construction, from the local workspace box. The local site logs them as they are;
the remote site logs their image under Φ, which takes tens of ms for the whole grid, so
:meth:`LiveGrid.step` maps one line per tick (some 0.3 ms) until all are mapped.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from telemap.mapping import Mapping, MappingError
from telemap.mapping.grid import grid_lines, map_lines

FloatArray = npt.NDArray[np.float64]

GRID_SPACING_M = 0.05
"""Spacing of the grid's lines [m]."""
GRID_POINTS = 40
"""Points per grid line."""


class LiveGrid:
    """The grid of one site, and its image under Φ while it is being mapped.

    Args:
        box_local_m: (lo, hi) corners [m] of the local workspace box the grid covers.
    """

    def __init__(self, box_local_m: tuple[FloatArray, FloatArray]) -> None:
        lo, hi = box_local_m
        self.floor_z_m = float(lo[2])
        lines = grid_lines([lo[0], lo[1], 0.0], [hi[0], hi[1], 1e-3], GRID_SPACING_M, GRID_POINTS)
        self._template = lines[np.ptp(lines, axis=1).max(axis=1) > 0.01]  # no z stubs
        self._job: tuple[Mapping, FloatArray, list[FloatArray]] | None = None

    @property
    def busy(self) -> bool:
        """Whether an image under Φ is being mapped (call :meth:`step` every tick)."""
        return self._job is not None

    def begin(self, mapping: Mapping, z_m: float, *, mapped: bool) -> list[FloatArray] | None:
        """Start drawing the grid at height ``z_m`` [m].

        Args:
            mapping: The mapping whose image is drawn (with ``mapped``).
            z_m: Height of the grid in the local workspace [m].
            mapped: Draw the image under Φ (the remote site) rather than the straight lines.

        Returns:
            The straight lines, ready to log; None with ``mapped``: :meth:`step` maps them.
        """
        lines = self._template + np.array([0.0, 0.0, z_m])
        if not mapped:
            return list(lines)
        self._job = (mapping, lines, [])
        return None

    def step(self) -> list[FloatArray] | None:
        """Map the next line; the whole image once the last one is mapped, else None.

        Raises:
            MappingError: A line cannot be mapped; the job is dropped.
        """
        job = self._job
        if job is None:
            return None
        mapping, lines, done = job
        k = len(done)
        try:
            done.append(map_lines(mapping, lines[k : k + 1])[0])
        except MappingError:
            self._job = None
            raise
        if len(done) < len(lines):
            return None
        self._job = None
        return done
