"""3×3 algebra on row-major tuples of 9 floats, for the charts' sector bases and maps.

Pure Python on purpose (see :mod:`telemap.mapping._charts`): a chart needs a few of these
products at a time, each far cheaper than a numpy call on arrays this small.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

P3 = Sequence[float]
"""A position [m] as three floats (a row of ``X.tolist()``)."""
Matrix3 = tuple[float, ...]
"""A 3×3 matrix as 9 floats, row-major."""


def basis3(P: list[P3], n1: int, i: int, j: int, k: int) -> Matrix3:
    """Row-major 3×3 matrix with columns P[i] − P[n1], P[j] − P[n1], P[k] − P[n1]."""
    a, b, c = P[i], P[j], P[k]
    o0, o1, o2 = P[n1]
    return (
        a[0] - o0,
        b[0] - o0,
        c[0] - o0,
        a[1] - o1,
        b[1] - o1,
        c[1] - o1,
        a[2] - o2,
        b[2] - o2,
        c[2] - o2,
    )


def det3(m: Matrix3) -> float:
    """Determinant of a 3×3 matrix, by cofactors (the same arithmetic as :func:`inv3`)."""
    a, b, c, d, e, f, g, h, i = m
    return a * (e * i - f * h) + b * (f * g - d * i) + c * (d * h - e * g)


def inv3(m: Matrix3) -> tuple[Matrix3, float]:
    """Inverse (row-major 9 floats) and determinant of a 3×3 matrix, by cofactors."""
    a, b, c, d, e, f, g, h, i = m
    c00 = e * i - f * h
    c01 = f * g - d * i
    c02 = d * h - e * g
    det = a * c00 + b * c01 + c * c02
    if det == 0.0:
        return (math.nan,) * 9, 0.0
    r = 1.0 / det
    return (
        c00 * r,
        (c * h - b * i) * r,
        (b * f - c * e) * r,
        c01 * r,
        (a * i - c * g) * r,
        (c * d - a * f) * r,
        c02 * r,
        (b * g - a * h) * r,
        (a * e - b * d) * r,
    ), det


def mul3(p: Matrix3, q: Matrix3) -> Matrix3:
    """Product of two row-major 3×3 matrices."""
    a, b, c, d, e, f, g, h, i = p
    j, k, l, m, n, o, r, s, t = q  # noqa: E741
    return (
        a * j + b * m + c * r,
        a * k + b * n + c * s,
        a * l + b * o + c * t,
        d * j + e * m + f * r,
        d * k + e * n + f * s,
        d * l + e * o + f * t,
        g * j + h * m + i * r,
        g * k + h * n + i * s,
        g * l + h * o + i * t,
    )
