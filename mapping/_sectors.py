"""Evaluation of the locally linear mapping in a centre's chart (conventions 3 and 5).

A point's sector is the one whose start angle is the last at or below the point's angle in
its side's chart frame (one projection, one atan2, one bisection); the wrap-around sector
takes the angles below the first start angle. The sector's map then gives the image:
β α⁻¹ (x − x_n1) + y_n1 for a local point, α β⁻¹ (y − y_n1) + x_n1 for a remote one, and
the same matrix without the offsets for a velocity. The maps come from
:class:`~telemap.mapping._charts.CentreChart`, computed on the first call that lands in
their sector.

One point in pure Python floats (the per-tick path: a numpy call on a 3-vector costs more
than the whole sum), many points vectorized with numpy (the batch path). Both follow the
same rule; the remote angles are sorted on their own and ``remote_sector`` maps a position
among them to the sector index, so a remote point below the first angle lands in the
wrap-around sector too.
"""

from __future__ import annotations

import math
import operator
from bisect import bisect_right

import numpy as np
from numpy.typing import ArrayLike

from telemap.mapping._algebra3 import Matrix3
from telemap.mapping._charts import CentreChart, ChartSet
from telemap.mapping.base import FloatArray
from telemap.mapping.errors import MappingError

__all__ = ["check_center", "map_batch", "map_point", "map_vector", "sector"]


def check_center(center: int, n: int) -> int:
    """``center`` as an object index in [0, n) (an int or an integer-like value, not a bool).

    Raises:
        MappingError: Not an index, or out of range.
    """
    if type(center) is not int:
        try:
            if isinstance(center, bool):
                raise TypeError
            center = operator.index(center)
        except TypeError:
            raise MappingError(
                f"center must be an object index in [0, {n}), got {center!r}"
            ) from None
    if not 0 <= center < n:
        raise MappingError(f"center must be an object index in [0, {n}), got {center}")
    return center


def sector(ch: CentreChart, p0: float, p1: float, p2: float, remote: bool) -> int:
    """Index of the sector of ``ch`` holding a local point, or a remote one if ``remote``."""
    if remote:
        o = ch.origin_y
        f = ch.frame_y
    else:
        o = ch.origin_x
        f = ch.frame_x
    d0 = p0 - o[0]
    d1 = p1 - o[1]
    d2 = p2 - o[2]
    phi = math.atan2(f[3] * d0 + f[4] * d1 + f[5] * d2, f[0] * d0 + f[1] * d1 + f[2] * d2)
    if remote:
        return ch.remote_sector[bisect_right(ch.vartheta, phi) - 1]  # -1: the wrap-around
    k = bisect_right(ch.theta, phi) - 1
    return k if k >= 0 else len(ch.theta) - 1


def map_point(
    ch: CentreChart, p0: float, p1: float, p2: float, remote: bool
) -> tuple[FloatArray, Matrix3, int]:
    """Image of a local point (of a remote one if ``remote``) in chart ``ch``.

    Returns:
        The image (3,) [m] in the other workspace, the sector's map (row-major, for
        :func:`map_vector`) and the sector index.
    """
    k = sector(ch, p0, p1, p2, remote)
    if remote:
        a = ch.Ainv[k]
        if a is None:
            a = ch.backward_map(k)
        o = ch.origin_y
        t = ch.origin_x
    else:
        a = ch.A[k]
        if a is None:
            a = ch.forward_map(k)
        o = ch.origin_x
        t = ch.origin_y
    d0 = p0 - o[0]
    d1 = p1 - o[1]
    d2 = p2 - o[2]
    image = np.array(
        (
            a[0] * d0 + a[1] * d1 + a[2] * d2 + t[0],
            a[3] * d0 + a[4] * d1 + a[5] * d2 + t[1],
            a[6] * d0 + a[7] * d1 + a[8] * d2 + t[2],
        )
    )
    return image, a, k


def map_vector(a: Matrix3, v: tuple[float, float, float]) -> FloatArray:
    """A velocity (3,) mapped by a sector's map ``a`` (from :func:`map_point`)."""
    v0, v1, v2 = v
    return np.array(
        (
            a[0] * v0 + a[1] * v1 + a[2] * v2,
            a[3] * v0 + a[4] * v1 + a[5] * v2,
            a[6] * v0 + a[7] * v1 + a[8] * v2,
        )
    )


def map_batch(
    s: ChartSet, pts: FloatArray, center: int | ArrayLike | None, remote: bool
) -> FloatArray:
    """Images of local points (M,3) [m] (of remote ones if ``remote``), vectorized.

    Args:
        s: The chart set.
        pts: Validated points (M,3) [m].
        center: One centre for every point, an (M,) array of centres, or None: each point
            uses its nearest object of its side (stateless; no hysteresis).
    """
    m = pts.shape[0]
    src = s.Y if remote else s.X
    if center is None:
        # ‖p − x_i‖² − ‖p‖² = ‖x_i‖² − 2 p·x_i: one (M,3)×(3,N) product
        centers = np.argmin(np.einsum("nk,nk->n", src, src) - 2.0 * (pts @ src.T), axis=1)
    elif isinstance(center, (int, np.integer)):
        centers = np.full(m, check_center(int(center), s.n))
    else:
        centers = np.asarray(center)
        if centers.shape != (m,) or centers.dtype.kind not in "iu":
            raise MappingError(
                f"center must be an int or an integer array of shape ({m},), "
                f"got {centers.dtype} array of shape {centers.shape}"
            )
        if m and (centers.min() < 0 or centers.max() >= s.n):
            raise MappingError(f"center values must be in [0, {s.n}), got {centers}")
    out = np.empty_like(pts)
    # The centres present, in order. Not np.unique: its first call imports numpy.ma
    # (some 30 ms), which a control loop mapping its first batch would pay in one tick.
    for n1 in np.flatnonzero(np.bincount(centers, minlength=s.n)).tolist():
        sel = centers == n1
        th, vth, rsec, fx, fy, A, Ainv, ox, oy = s.get(n1).arrays()
        if remote:
            d = pts[sel] - oy
            uv = d @ fy.T
            k = rsec[np.searchsorted(vth, np.arctan2(uv[:, 1], uv[:, 0]), "right") - 1]
            mats, origin = Ainv, ox
        else:
            d = pts[sel] - ox
            uv = d @ fx.T
            k = np.searchsorted(th, np.arctan2(uv[:, 1], uv[:, 0]), "right") - 1
            mats, origin = A, oy
        out[sel] = np.einsum("mij,mj->mi", mats[k], d) + origin
    return out
