"""Projections of one workspace's objects around a chart axis (convention 2), memoized per side.

For a chart (n1, n2) each workspace's other objects are projected on the plane normal to
the axis x_n2 − x_n1: a frame and one angle [rad] per object. They depend on one side's
objects only and are memoized per side (:class:`Side`). A side whose objects did not
change is shared by the next snapshot as is; when a few objects moved, the projections of
the axes they do not belong to keep their frame and recompute only the moved objects'
angles (:func:`reproject_axis`). The local side also memoizes its sectors (angular order,
widths, which are wider than π) with each projection, for the checks of
:mod:`telemap.mapping._checks`.

A sector width w [rad] is valid in (WIDTH_LO, WIDTH_MID_LO) ∪ (WIDTH_MID_HI, WIDTH_HI):
at least ``ANGLE_TOL_RAD`` away from 0, π and 2π.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from telemap.mapping._algebra3 import P3, Matrix3, basis3, det3, inv3

AXIS_TOL = 1e-3
"""A projected object closer to the axis than this fraction of its distance to x_n1 is on it."""
ANGLE_TOL_RAD = 1e-3
"""A sector whose width is within this [rad] of 0, π or 2π is degenerate."""
TWO_PI = 2.0 * math.pi
PI = math.pi
INF = math.inf
AXIS_TOL2 = AXIS_TOL * AXIS_TOL
WIDTH_LO = ANGLE_TOL_RAD
WIDTH_MID_LO = PI - ANGLE_TOL_RAD
WIDTH_MID_HI = PI + ANGLE_TOL_RAD
WIDTH_HI = TWO_PI - ANGLE_TOL_RAD
WINDING_MAX = 3.0 * math.pi
"""The remote widths of a chart add up to 2π·(turns around the axis); one turn is valid."""

Frame = tuple[float, float, float, float, float, float]
"""Rows n_x, n_y of a right-handed chart frame whose z is along the axis."""
Projection = tuple[Frame, list[float]] | int
"""A chart's frame and the angles [rad] of the other objects (in their order), or the
index of an object lying on the axis (no chart)."""
Sectors = list[tuple[int, float, bool]]
"""Per sector in local angular order: the position in ``rest`` of the object ending it, its
width [rad] and whether that is more than π; empty when a sector is degenerate."""
Key = tuple[int, int, int]
"""A chart's memo key (n1, n2, number of other objects)."""


def project_axis(P: list[P3], n1: int, n2: int, rest: Sequence[int]) -> Projection:
    """Chart frame (rows n_x, n_y) and angles [rad] of ``rest`` around n1→n2.

    The frame is right-handed with z along x_n2 − x_n1 and x from the coordinate axis least
    aligned with z (the choice only rotates every angle). Returns the index of an object
    lying on the axis instead, if there is one.
    """
    ox, oy, oz = P[n1]
    q = P[n2]
    zx, zy, zz = q[0] - ox, q[1] - oy, q[2] - oz
    r = 1.0 / math.sqrt(zx * zx + zy * zy + zz * zz)
    zx, zy, zz = zx * r, zy * r, zz * r
    ax, ay, az = abs(zx), abs(zy), abs(zz)
    if ax <= ay and ax <= az:
        ux, uy, uz = 1.0 - zx * zx, -zx * zy, -zx * zz
    elif ay <= az:
        ux, uy, uz = -zy * zx, 1.0 - zy * zy, -zy * zz
    else:
        ux, uy, uz = -zz * zx, -zz * zy, 1.0 - zz * zz
    r = 1.0 / math.sqrt(ux * ux + uy * uy + uz * uz)
    ux, uy, uz = ux * r, uy * r, uz * r
    vx, vy, vz = zy * uz - zz * uy, zz * ux - zx * uz, zx * uy - zy * ux
    angles = []
    atan2 = math.atan2
    for k in rest:
        p = P[k]
        px, py, pz = p[0] - ox, p[1] - oy, p[2] - oz
        u = ux * px + uy * py + uz * pz
        v = vx * px + vy * py + vz * pz
        if u * u + v * v < AXIS_TOL2 * (px * px + py * py + pz * pz):
            return k
        angles.append(atan2(v, u))
    return (ux, uy, uz, vx, vy, vz), angles


def reproject_axis(
    P: list[P3],
    n1: int,
    n2: int,
    old: tuple[Frame, list[float]],
    rest: list[int],
    changed: set[int],
) -> Projection:
    """``project_axis`` when only the objects in ``changed`` moved (neither n1 nor n2): the
    frame is kept and only the moved objects' angles are recomputed (the same arithmetic)."""
    frame, angles = old
    ux, uy, uz, vx, vy, vz = frame
    ox, oy, oz = P[n1]
    angles = angles.copy()
    for k in changed:  # usually one object
        if k in rest:
            p = P[k]
            px, py, pz = p[0] - ox, p[1] - oy, p[2] - oz
            u = ux * px + uy * py + uz * pz
            v = vx * px + vy * py + vz * pz
            if u * u + v * v < AXIS_TOL2 * (px * px + py * py + pz * pz):
                return project_axis(P, n1, n2, rest)  # it names the first object on the axis
            angles[rest.index(k)] = math.atan2(v, u)
    return frame, angles


class Side:
    """One workspace's objects and what derives from them alone, memoized per chart.

    Projections (and, for the local side, sectors) are keyed by (n1, n2, number of other
    objects), which determines the projected objects while the neighbourhoods are unchanged
    (a snapshot with new local objects and ``neighbors`` starts both sides afresh); sector
    bases by (n1, n2, c, d). A side whose objects did not change is reused as is by the
    next snapshot; a side where a few objects moved derives its projections from the
    previous side's, recomputing only what involves a moved object.

    Attributes:
        objects: The objects' positions [m].
        changed: Indices of the objects that differ from ``previous`` (empty without one).
        previous: The side this one derives from, while its snapshot is being built.
    """

    __slots__ = (
        "bases",
        "cache",
        "changed",
        "charts",
        "inverses",
        "objects",
        "previous",
        "sectors",
    )

    def __init__(self, objects: list[P3], previous: Side | None = None) -> None:
        self.objects = objects
        self.cache: dict[Key, Projection] = {}
        self.sectors: dict[Key, Sectors] = {}
        self.charts: dict[Key, tuple[Frame, list[int], list[float], list[int]]] = {}
        self.bases: dict[tuple[int, int, int, int], tuple[Matrix3, float]] = {}
        self.inverses: dict[tuple[int, int, int, int], Matrix3] = {}
        self.previous = previous
        changed: set[int] = set()
        if previous is not None:
            old = previous.objects
            for i in range(len(objects)):
                if objects[i] != old[i]:
                    changed.add(i)
        self.changed = changed

    def successor(self, objects: list[P3]) -> Side:
        """This side if ``objects`` are unchanged, else a new side derived from this one."""
        if objects == self.objects:
            return self
        return Side(objects, self)

    def project(self, n1: int, n2: int, rest: list[int], key: Key | None = None) -> Projection:
        """Frame and angles of ``rest`` around axis n1→n2 (memoized), or an on-axis object.

        ``key`` is the memo key ``(n1, n2, len(rest))``, if the caller has it at hand.
        """
        if key is None:
            key = (n1, n2, len(rest))
        res = self.cache.get(key)
        if res is None:
            prev = self.previous
            old = None if prev is None else prev.cache.get(key)
            changed = self.changed
            if type(old) is tuple and n1 not in changed and n2 not in changed:
                res = reproject_axis(self.objects, n1, n2, old, rest, changed)
            else:
                res = project_axis(self.objects, n1, n2, rest)
            self.cache[key] = res
        return res

    def local_sectors(self, n1: int, n2: int, rest: list[int], key: Key) -> Sectors:
        """This side's sectors as the local side of chart (n1, n2) (memoized; empty if a
        projected object is on the axis or a sector is degenerate).

        Sector i runs from the object before ``order[i]`` to ``order[i]`` (cyclically, the
        wrap-around sector first); its width is computed exactly as in :func:`evaluate`.
        """
        res = self.sectors.get(key)
        if res is None:
            proj = self.project(n1, n2, rest, key)
            res = []
            if type(proj) is tuple:
                th = proj[1]
                order = sorted(range(len(th)), key=th.__getitem__)
                prev = th[order[-1]] - TWO_PI
                for k in order:
                    t = th[k]
                    w = t - prev
                    if not (WIDTH_LO < w < WIDTH_MID_LO or WIDTH_MID_HI < w < WIDTH_HI):
                        res = []
                        break
                    res.append((k, w, w > PI))
                    prev = t
            self.sectors[key] = res
        return res

    def local_chart(
        self, key: Key, rest: list[int]
    ) -> tuple[Frame, list[int], list[float], list[int]]:
        """The local half of a valid chart: frame, positions in ``rest`` in angular order,
        sorted angles [rad] and objects in that order (memoized)."""
        res = self.charts.get(key)
        if res is None:
            frame, th = self.cache[key]  # type: ignore[misc]  # valid: projected
            order = [k for k, _, _ in self.sectors[key]]  # sector k = [θ_order[k], θ_order[k+1])
            res = (frame, order, [th[k] for k in order], [rest[k] for k in order])
            self.charts[key] = res
        return res

    def basis(self, key: tuple[int, int, int, int]) -> tuple[Matrix3, float]:
        """The basis [p_n2 − p_n1, p_c − p_n1, p_d − p_n1] of key (n1, n2, c, d) and its
        determinant (memoized)."""
        res = self.bases.get(key)
        if res is None:
            m = basis3(self.objects, *key)
            res = (m, det3(m))
            self.bases[key] = res
        return res

    def inverse(self, key: tuple[int, int, int, int]) -> Matrix3:
        """The inverse of :meth:`basis` (memoized)."""
        res = self.inverses.get(key)
        if res is None:
            res = inv3(self.basis(key)[0])[0]
            self.inverses[key] = res
        return res
