"""Direct position mapping with clutching (the paper's baseline [19], Conti & Khatib 2005).

    y = x + offset,   ẏ = ẋ,   x = y − offset,   ẋ = ẏ.

The relative motion of the local end effector is copied to the remote one. The objects do
not shape the mapping; when a remote object is out of comfortable reach the operator
*clutches*: :meth:`DirectMapping.clutch` disengages the coupling, the operator moves the
local arm freely, and :meth:`DirectMapping.engage` re-anchors the offset at the current
pair of positions so that the remote end effector does not jump.

While clutched (``m.clutched`` is True):

- ``forward`` returns the *held* remote position (the remote position at the moment of the
  clutch) with zero velocity, whatever x is: the remote robot holds still.
- ``backward`` keeps mapping with the frozen offset (x = y − offset). A local site must
  not couple the operator to that target while clutched — it asks ``m.clutched`` and
  applies no coupling force (the operator's arm is free).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from telemap.mapping.base import FloatArray, Mapping, object_pair, points, read_only_copy, vec3
from telemap.mapping.errors import MappingError

_EMPTY = np.empty((0, 3))
_EMPTY.setflags(write=False)


class DirectMapping(Mapping):
    """Direct position mapping y = x + offset, with clutching.

    Args:
        X: Optional local object positions (N,3) [m]; with Y, sets the initial offset to
            the difference of the centroids, mean(Y) − mean(X), when ``offset`` is None.
        Y: Optional remote object positions (N,3) [m].
        offset: Remote minus local position (3,) [m]; zero if neither it nor X, Y is given.

    Raises:
        MappingError: Invalid offset or object sets.
    """

    def __init__(
        self,
        X: ArrayLike | None = None,
        Y: ArrayLike | None = None,
        *,
        offset: ArrayLike | None = None,
    ) -> None:
        if (X is None) != (Y is None):
            raise MappingError("give both X and Y (local and remote objects) or neither")
        if X is not None and Y is not None:
            self._X, self._Y = object_pair(X, Y, 1)
        else:
            self._X, self._Y = _EMPTY, _EMPTY
        if offset is not None:
            o = vec3(offset, "offset")
        elif len(self._X):
            o = vec3(self._Y.mean(axis=0) - self._X.mean(axis=0), "offset")
        else:
            o = (0.0, 0.0, 0.0)
        self._offset = o
        self._clutched = False
        self._held: tuple[float, float, float] | None = None
        self._last_y: tuple[float, float, float] | None = None

    @property
    def offset(self) -> FloatArray:
        """Remote minus local position (3,) [m] of the current (or frozen) coupling."""
        return np.array(self._offset)

    @property
    def clutched(self) -> bool:
        """True between :meth:`clutch` and :meth:`engage`."""
        return self._clutched

    @property
    def held(self) -> FloatArray | None:
        """The remote position [m] held while clutched, or None when engaged."""
        return None if self._held is None else np.array(self._held)

    @property
    def center(self) -> None:
        """Always None: the direct mapping has no charts."""
        return None

    @property
    def X(self) -> FloatArray:  # noqa: N802
        """Read-only copy of the local objects (N,3) [m] ((0,3) if none were given)."""
        return read_only_copy(self._X)

    @property
    def Y(self) -> FloatArray:  # noqa: N802
        """Read-only copy of the remote objects (N,3) [m] ((0,3) if none were given)."""
        return read_only_copy(self._Y)

    def clutch(self, y_remote: ArrayLike | None = None) -> None:
        """Disengage: the remote holds ``y_remote`` [m] (default: the last forward output).

        Raises:
            MappingError: No hold position is known (no ``y_remote`` and no forward call yet).
        """
        if y_remote is not None:
            held = vec3(y_remote, "y_remote")
        elif self._last_y is not None:
            held = self._last_y
        else:
            raise MappingError(
                "clutch(): no remote position to hold; pass y_remote or call forward first"
            )
        self._held = held
        self._clutched = True

    def engage(
        self,
        x_local: ArrayLike | None = None,
        y_remote: ArrayLike | None = None,
        *,
        offset: ArrayLike | None = None,
    ) -> None:
        """Re-engage with offset = y_remote − x_local, so that Φ(x_local) = y_remote.

        Args:
            x_local: Current local position [m].
            y_remote: Remote position [m] to continue from; default: the held position.
            offset: Alternatively, the new offset [m] itself (e.g. received from the peer).

        Raises:
            MappingError: Neither an offset nor x_local given, or no remote position known.
        """
        if offset is not None:
            if x_local is not None or y_remote is not None:
                raise MappingError("engage(): give either offset or x_local/y_remote, not both")
            new = vec3(offset, "offset")
        else:
            if x_local is None:
                raise MappingError("engage(): give x_local (and y_remote) or offset")
            x = vec3(x_local, "x_local")
            if y_remote is not None:
                y = vec3(y_remote, "y_remote")
            elif self._held is not None:
                y = self._held
            else:
                raise MappingError("engage(): not clutched and no y_remote given")
            new = (y[0] - x[0], y[1] - x[1], y[2] - x[2])
        self._offset = new
        self._clutched = False
        self._held = None

    def forward(
        self, x: ArrayLike, xdot: ArrayLike | None = None, center: int | None = None
    ) -> tuple[FloatArray, FloatArray | None]:
        """y = x + offset, ẏ = ẋ; while clutched, the held position and zero velocity.

        ``center`` is accepted for the common interface and ignored.
        """
        x0, x1, x2 = vec3(x, "x")
        if self._clutched and self._held is not None:
            return np.array(self._held), (None if xdot is None else np.zeros(3))
        o = self._offset
        y = (x0 + o[0], x1 + o[1], x2 + o[2])
        self._last_y = y
        if xdot is None:
            return np.array(y), None
        return np.array(y), np.array(vec3(xdot, "xdot"))

    def backward(
        self, y: ArrayLike, ydot: ArrayLike | None = None, center: int | None = None
    ) -> tuple[FloatArray, FloatArray | None]:
        """x = y − offset, ẋ = ẏ (frozen offset while clutched; see the module docstring)."""
        y0, y1, y2 = vec3(y, "y")
        o = self._offset
        x = np.array((y0 - o[0], y1 - o[1], y2 - o[2]))
        return x, (None if ydot is None else np.array(vec3(ydot, "ydot")))

    def forward_batch(self, P: ArrayLike, center: int | ArrayLike | None = None) -> FloatArray:
        """P + offset for (M,3) local positions [m] (ignores the clutch: a pure function)."""
        return points(P, "P") + np.array(self._offset)

    def backward_batch(self, P: ArrayLike, center: int | ArrayLike | None = None) -> FloatArray:
        """P − offset for (M,3) remote positions [m]."""
        return points(P, "P") - np.array(self._offset)

    def update(self, X: ArrayLike | None = None, Y: ArrayLike | None = None) -> None:
        """Store new object sets (validated); the offset does not change (no adaptation).

        Raises:
            MappingError: Invalid sets; the previous ones are kept.
        """
        newX = self._X if X is None else X
        newY = self._Y if Y is None else Y
        if len(np.asarray(newX)) == 0 and len(np.asarray(newY)) == 0:
            return
        self._X, self._Y = object_pair(newX, newY, 1)
