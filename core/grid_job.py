"""The mapping's grid in the recording, drawn live without costing a tick: the paper's Fig. 3.

The grid's straight lines (at z = 0, then lifted to the objects' mean height) are built
once, at construction, from the local workspace box. The local site logs them as they are;
the remote site logs their image under Φ, which takes tens of ms for the whole grid, so
:meth:`LiveGrid.step` maps one line per tick (some 0.3 ms) until all are mapped.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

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


class GridDrawing:
    """One site's grid in its recording: log it once the mapping is ready, then map one
    line per tick (:attr:`busy`) and log the image when all are mapped.

    Args:
        recorder: The site's :class:`telemap.core.recording.Recorder`.
        site: ``"local"`` (the straight grid) or ``"remote"`` (its image under Φ).
        box_local_m: (lo, hi) corners [m] of the local workspace box.
        on_event: ``on_event(text, level)``: a grid that cannot be drawn is an event.
    """

    def __init__(
        self,
        recorder: Any,
        site: str,
        box_local_m: tuple[FloatArray, FloatArray],
        on_event: Callable[[str, str], None],
    ) -> None:
        self._rec = recorder
        self._site = site
        self._grid = LiveGrid(box_local_m)
        self._on_event = on_event

    @property
    def busy(self) -> bool:
        """Lines of the image are still to be mapped (call :meth:`step`)."""
        return self._grid.busy

    def start(self, mapping: Mapping | None, local_objects: FloatArray | None) -> None:
        """The mapping is ready: lift the grid to the objects' mean height and log it (the
        local site at once; the remote one when its image is mapped)."""
        if mapping is None:
            return
        z = float(np.mean(local_objects[:, 2])) if local_objects is not None else None
        lines = self._grid.begin(
            mapping, self._grid.floor_z_m if z is None else z, mapped=self._site == "remote"
        )
        if lines is not None:
            self._rec.static_lines(f"{self._site}/world/grid", lines)

    def step(self) -> None:
        """Map the next line of the image; log the grid when all are mapped."""
        try:
            image = self._grid.step()
        except MappingError as exc:
            self._on_event(f"grid not drawn: {exc}", "WARN")
            return
        if image is not None:
            self._rec.static_lines(f"{self._site}/world/grid", image)
