"""The interface shared by every mapping, the chart report, and input validation helpers.

Frames and units: a *local* quantity (``x``, ``xdot``, ``X``) is expressed in the world
frame of the local workspace, a *remote* one (``y``, ``ydot``, ``Y``) in the world frame of
the remote workspace; positions in [m], velocities in [m/s].
"""

from __future__ import annotations

import abc
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from telemap.mapping.errors import MappingError

FloatArray = NDArray[np.float64]
Vec3 = tuple[float, float, float]

MIN_SEPARATION_M = 1e-6
"""Two objects of one workspace closer than this [m] are refused as duplicates."""

_F64 = np.dtype(np.float64)


@dataclass(frozen=True, slots=True)
class Chart:
    """The chart of the locally linear mapping used for one point (object indices).

    Attributes:
        n1: Centre object: origin of the chart.
        n2: Axis object: the chart's z axis points from object ``n1`` to object ``n2``.
        c: Object at the start angle θ_c of the sector holding the point.
        d: Object at the end angle θ_d of that sector; the point's angle is in [θ_c, θ_d).
    """

    n1: int
    n2: int
    c: int
    d: int

    def __post_init__(self) -> None:
        values = (self.n1, self.n2, self.c, self.d)
        if any(isinstance(v, bool) or not isinstance(v, int) or v < 0 for v in values):
            raise MappingError(f"chart indices must be non-negative integers, got {values}")
        if len(set(values)) != 4:
            raise MappingError(f"chart objects n1, n2, c, d must be distinct, got {values}")


class Mapping(abc.ABC):
    """A bijection Φ from the local workspace to the remote workspace.

    ``forward`` maps a local state to the remote workspace, ``backward`` a remote state to the
    local one (paper eq. 3: x_d^r = Φ(x^l), x_d^l = Φ⁻¹(x^r)). Velocities map through the
    Jacobian. ``center`` selects the chart of mappings that have charts (the locally linear
    one); the others accept and ignore it.
    """

    @abc.abstractmethod
    def forward(
        self, x: ArrayLike, xdot: ArrayLike | None = None, center: int | None = None
    ) -> tuple[FloatArray, FloatArray | None]:
        """Map a local position x [m] and velocity ẋ [m/s] to (y [m], ẏ [m/s])."""

    @abc.abstractmethod
    def backward(
        self, y: ArrayLike, ydot: ArrayLike | None = None, center: int | None = None
    ) -> tuple[FloatArray, FloatArray | None]:
        """Map a remote position y [m] and velocity ẏ [m/s] to (x [m], ẋ [m/s])."""

    @abc.abstractmethod
    def forward_batch(self, P: ArrayLike, center: int | ArrayLike | None = None) -> FloatArray:
        """Map local positions (M,3) [m] to remote positions (M,3) [m], vectorized."""

    @abc.abstractmethod
    def backward_batch(self, P: ArrayLike, center: int | ArrayLike | None = None) -> FloatArray:
        """Map remote positions (M,3) [m] to local positions (M,3) [m], vectorized."""

    @abc.abstractmethod
    def update(self, X: ArrayLike | None = None, Y: ArrayLike | None = None) -> None:
        """Replace the local and/or remote object positions (N,3) [m].

        Raises:
            MappingError: The new sets are invalid; the previous mapping stays in place.
        """

    @property
    @abc.abstractmethod
    def center(self) -> int | None:
        """The chart centre used by the last call, or None (no call yet / no charts)."""

    @property
    @abc.abstractmethod
    def X(self) -> FloatArray:  # noqa: N802
        """Read-only copy of the local object positions (N,3) [m]."""

    @property
    @abc.abstractmethod
    def Y(self) -> FloatArray:  # noqa: N802
        """Read-only copy of the remote object positions (N,3) [m]."""


def vec3(value: ArrayLike, name: str) -> Vec3:
    """Read a finite 3-vector as three Python floats.

    Fast paths for float64 arrays and for tuples of three floats (a decoded message's
    fields, what the sites map every tick): both give the floats the general path would.
    """
    if type(value) is np.ndarray and value.shape == (3,) and value.dtype is _F64:
        a, b, c = value.tolist()
    elif (
        type(value) is tuple
        and len(value) == 3
        and type(value[0]) is type(value[1]) is type(value[2]) is float
    ):
        a, b, c = value
    else:
        try:
            arr = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            raise MappingError(f"{name} must be a 3-vector of numbers, got {value!r}") from None
        if arr.shape != (3,):
            raise MappingError(f"{name} must have shape (3,), got shape {arr.shape}")
        a, b, c = arr.tolist()
    if not (math.isfinite(a) and math.isfinite(b) and math.isfinite(c)):
        raise MappingError(f"{name} must be finite, got [{a}, {b}, {c}]")
    return a, b, c


def points(value: ArrayLike, name: str) -> FloatArray:
    """Read an (M,3) array of finite points [m] as float64 (a new array)."""
    arr = _point_array(value, name)
    if not math.isfinite(arr.sum()):  # one reduction; NaN and ±inf propagate
        _refuse_non_finite(arr, name)
    return arr


def _point_array(value: ArrayLike, name: str) -> FloatArray:
    """``value`` as a new float64 array of shape (M,3) (not yet checked for finiteness)."""
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise MappingError(f"{name} must be an (M,3) array of numbers") from None
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise MappingError(f"{name} must have shape (M,3), got shape {arr.shape}")
    return arr


def _refuse_non_finite(arr: FloatArray, name: str) -> None:
    """Raise for the first non-finite row of ``arr``, or if its sum overflows."""
    finite = np.isfinite(arr).all(axis=1)
    if not finite.all():
        row = int(np.flatnonzero(~finite)[0])
        raise MappingError(f"{name}[{row}] is not finite: {arr[row].tolist()}")
    if not math.isfinite(arr.sum()):
        raise MappingError(f"{name} is too large to be positions in [m] (sum overflows)")


def object_set(value: ArrayLike, side: str) -> FloatArray:
    """Validate one workspace's object positions (N,3) [m]; return a read-only copy.

    The positions must be finite and no two closer than :data:`MIN_SEPARATION_M`. For a
    handful of objects (N <= 16) one pure Python pass checks both (finiteness through the
    sum of the coordinates), which is faster than numpy there.

    Args:
        value: The positions.
        side: ``"local"`` or ``"remote"``, for the messages.
    """
    name = "X (local objects)" if side == "local" else "Y (remote objects)"
    arr = _point_array(value, name)
    n = arr.shape[0]
    if n <= 16:
        rows = arr.tolist()
        total = 0.0
        best2 = math.inf
        for i in range(n):
            a0, a1, a2 = rows[i]
            total += a0 + a1 + a2
            for j in range(i + 1, n):
                b0, b1, b2 = rows[j]
                d0 = a0 - b0
                d1 = a1 - b1
                d2 = a2 - b2
                dd = d0 * d0 + d1 * d1 + d2 * d2
                if dd < best2:
                    best2 = dd
        if not math.isfinite(total):  # NaN and ±inf propagate; the numpy check words it
            _refuse_non_finite(arr, name)
        if best2 < MIN_SEPARATION_M * MIN_SEPARATION_M:
            _refuse_duplicates(arr, side)
    else:
        if not math.isfinite(arr.sum()):
            _refuse_non_finite(arr, name)
        _refuse_duplicates(arr, side)
    arr.setflags(write=False)
    return arr


def _refuse_duplicates(arr: FloatArray, side: str) -> None:
    """Raise if two objects are closer than :data:`MIN_SEPARATION_M`, naming the closest."""
    n = arr.shape[0]
    diff = arr[:, None, :] - arr[None, :, :]
    dist = np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))
    dist[np.arange(n), np.arange(n)] = np.inf
    flat = int(np.argmin(dist))
    a, b = sorted(divmod(flat, n))
    best = float(dist[a, b])
    if best < MIN_SEPARATION_M:
        raise MappingError(
            f"objects {a} and {b} are {best:.3g} m apart in the {side} workspace "
            f"(minimum {MIN_SEPARATION_M:g} m): duplicate objects"
        )


def object_pair(X: ArrayLike, Y: ArrayLike, min_objects: int) -> tuple[FloatArray, FloatArray]:
    """Validate corresponding local/remote object sets; return read-only copies."""
    Xv = object_set(X, "local")
    Yv = object_set(Y, "remote")
    check_pair(Xv, Yv, min_objects)
    return Xv, Yv


def check_pair(Xv: FloatArray, Yv: FloatArray, min_objects: int) -> None:
    """Check that validated local/remote sets correspond and are numerous enough."""
    if Xv.shape != Yv.shape:
        raise MappingError(
            f"X and Y must have the same shape (one remote object per local object), "
            f"got X {Xv.shape} and Y {Yv.shape}"
        )
    if Xv.shape[0] < min_objects:
        raise MappingError(f"needs at least {min_objects} objects per side, got {Xv.shape[0]}")


def read_only_copy(arr: FloatArray) -> FloatArray:
    """A read-only copy of ``arr``."""
    out = arr.copy()
    out.setflags(write=False)
    return out
