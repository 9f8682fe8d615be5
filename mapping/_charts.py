"""Chart construction of the locally linear mapping (conventions 2, 4, 6, 7).

Pure Python floats on purpose: with N = 5 a chart has 3 sectors, and numpy's per-call
overhead would cost more than the arithmetic. Charts are built lazily per centre: the
constructor and ``update`` check that *every* centre has a valid chart (stopping at the
first valid axis), build the best chart of the centre in use, and build the others the
first time they are needed.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from mapping.base import Chart, FloatArray
from mapping.errors import MappingError

AXIS_TOL = 1e-3
"""A projected object closer to the axis than this fraction of its distance to x_n1 is on it."""
ANGLE_TOL_RAD = 1e-3
"""A sector whose width is within this [rad] of 0, π or 2π is degenerate."""
_TWO_PI = 2.0 * math.pi
_PI = math.pi
_MAX_REASONS = 6

P3 = tuple[float, float, float]


class CentreChart:
    """The chart of one centre, as plain Python floats and lists for the per-call path."""

    __slots__ = (
        "A",
        "Ainv",
        "_np",
        "c",
        "d",
        "frame_x",
        "frame_y",
        "n1",
        "n2",
        "origin_x",
        "origin_y",
        "remote_sector",
        "reports",
        "rho",
        "theta",
        "vartheta",
    )

    def __init__(
        self,
        n1: int,
        n2: int,
        rho: float,
        origin_x: P3,
        origin_y: P3,
        frame_x: tuple[float, ...],
        frame_y: tuple[float, ...],
        theta: list[float],
        vartheta: list[float],
        remote_sector: list[int],
        c: list[int],
        d: list[int],
        A: list[tuple[float, ...]],
        Ainv: list[tuple[float, ...]],
    ) -> None:
        self.n1 = n1
        self.n2 = n2
        self.rho = rho
        self.origin_x = origin_x
        self.origin_y = origin_y
        self.frame_x = frame_x  # rows n_x, n_y of the local chart frame, 6 floats
        self.frame_y = frame_y  # rows n_x, n_y of the remote chart frame
        self.theta = theta  # sorted local sector start angles [rad]; sector k = [θ_k, θ_k+1)
        self.vartheta = vartheta  # sorted remote sector start angles [rad]
        self.remote_sector = remote_sector  # position in ``vartheta`` -> sector index
        self.c = c  # per sector: start object
        self.d = d  # per sector: end object
        self.A = A  # per sector β α⁻¹, row-major 9 floats
        self.Ainv = Ainv  # per sector α β⁻¹
        self._np: tuple[FloatArray, ...] | None = None
        self.reports: list[Chart | None] = [None] * len(c)  # per sector, made on demand

    def arrays(self) -> tuple[FloatArray, ...]:
        """numpy tables for the batch path: θ, ϑ, remote sector, frames (2,3), A, A⁻¹ (S,3,3)."""
        if self._np is None:
            self._np = (
                np.array(self.theta),
                np.array(self.vartheta),
                np.array(self.remote_sector, dtype=np.intp),
                np.array(self.frame_x).reshape(2, 3),
                np.array(self.frame_y).reshape(2, 3),
                np.array(self.A).reshape(-1, 3, 3),
                np.array(self.Ainv).reshape(-1, 3, 3),
                np.array(self.origin_x),
                np.array(self.origin_y),
            )
        return self._np


class Side:
    """One workspace's objects and a cache of their projections per chart (n1, n2).

    Projections depend on this side's objects only. A side whose objects did not change is
    reused as is by the next snapshot; a side where a few objects moved derives its
    projections from the previous ones, recomputing only what involves a moved object.
    """

    __slots__ = ("cache", "changed", "objects", "previous")

    def __init__(self, objects: list[P3], previous: Side | None = None) -> None:
        self.objects = objects
        # key (n1, n2, number of other objects): this determines the projected objects
        # while the neighbourhoods are unchanged (a snapshot with new local objects and
        # ``neighbors`` starts both sides afresh)
        self.cache: dict[tuple[int, int, int], _Projection] = {}
        self.previous = previous
        self.changed: set[int] = set()
        if previous is not None:
            self.changed = {
                i for i, (a, b) in enumerate(zip(objects, previous.objects, strict=True)) if a != b
            }

    def successor(self, objects: list[P3]) -> Side:
        """This side if ``objects`` are unchanged, else a new side derived from this one."""
        if objects == self.objects:
            return self
        return Side(objects, self)

    def project(self, n1: int, n2: int, rest: list[int]) -> _Projection:
        """Frame, angles and angular order of ``rest`` around axis n1→n2 (memoized)."""
        key = (n1, n2, len(rest))
        res = self.cache.get(key)
        if res is None:
            prev = self.previous
            old = None if prev is None else prev.cache.get(key)
            changed = self.changed
            if (
                old is not None
                and not isinstance(old, int)
                and n1 not in changed
                and n2 not in changed
            ):
                res = _reproject(self.objects, n1, old, rest, changed)
            else:
                res = _project(self.objects, n1, n2, rest)
            self.cache[key] = res
        return res


class ChartSet:
    """Objects of both sides and the lazily built chart of every centre (one snapshot)."""

    __slots__ = (
        "X",
        "Y",
        "charts",
        "hoods",
        "members",
        "n",
        "objects_x",
        "objects_y",
        "side_x",
        "side_y",
        "valid_axis",
    )

    side_x: Side
    side_y: Side
    members: list[list[int]]
    hoods: list[list[list[int]]]

    def __init__(
        self,
        X: FloatArray,
        Y: FloatArray,
        neighbors: int | None,
        eager: int | None,
        previous: ChartSet | None = None,
    ) -> None:
        """Validate that every centre has a valid chart; build the chart of ``eager``.

        Args:
            X: Local objects (N,3) [m], validated.
            Y: Remote objects (N,3) [m], validated.
            neighbors: Neighbourhood size K, or None.
            eager: Centre whose chart is built now (the others are built on first use).
            previous: The snapshot this one replaces (same N and options): the cached
                projections of a side whose objects are unchanged are reused, and each
                centre's previous axis is tried first.

        Raises:
            MappingError: Some centre has no valid chart (message names objects, reason).
        """
        self.X = X
        self.Y = Y
        n = X.shape[0]
        self.n = n
        objects_x: list[P3] = [(a, b, c) for a, b, c in X.tolist()]
        objects_y: list[P3] = [(a, b, c) for a, b, c in Y.tolist()]
        if previous is None:
            self.side_x = Side(objects_x)
            self.side_y = Side(objects_y)
        else:
            self.side_x = previous.side_x.successor(objects_x)
            if self.side_x is previous.side_x or neighbors is None:
                self.side_y = previous.side_y.successor(objects_y)
            else:  # the neighbourhoods may differ: no projection can be reused
                self.side_x = Side(objects_x)
                self.side_y = Side(objects_y)
        previous_side_y = self.side_y.previous
        self.objects_x = self.side_x.objects
        self.objects_y = self.side_y.objects
        self.charts: list[CentreChart | None] = [None] * n
        self.valid_axis: list[int] = [-1] * n
        self.members: list[list[int]] = []
        if previous is not None and self.side_x is previous.side_x:
            hoods = previous.hoods  # the neighbourhoods depend on the local objects only
        else:
            hoods = _neighbourhoods(objects_x, neighbors)
        self.hoods = hoods
        for n1 in range(n):
            prefer = None if previous is None else previous.valid_axis[n1]
            error: MappingError | None = None
            for members in hoods[n1]:
                try:
                    best = _best_axis(
                        self.side_x,
                        self.side_y,
                        n1,
                        members,
                        first=n1 != eager,
                        prefer=prefer,
                    )
                except MappingError as exc:
                    error = error or exc
                    continue
                self.members.append(members)
                self.valid_axis[n1] = best[1]
                if n1 == eager:
                    self.charts[n1] = self.build(n1, best)
                break
            else:
                if len(hoods[n1]) > 1:
                    raise MappingError(
                        f"{error} (with its {len(hoods[n1][0])} nearest objects; no smaller "
                        f"neighbourhood down to 3 objects has a valid chart either)"
                    )
                raise MappingError(str(error)) from None
        # the previous sides' caches are needed only while this snapshot is built
        self.side_x.previous = None
        if previous_side_y is not None:
            self.side_y.previous = None

    def get(self, n1: int) -> CentreChart:
        """The chart of centre ``n1`` (built on first use)."""
        ch = self.charts[n1]
        if ch is None:
            ch = self.build(n1)
            self.charts[n1] = ch
        return ch

    def build(self, n1: int, best: _Best | None = None) -> CentreChart:
        """Build the best chart (smallest ρ) of centre ``n1`` (or the given best axis)."""
        X, Y = self.objects_x, self.objects_y
        if best is None:
            best = _best_axis(self.side_x, self.side_y, n1, self.members[n1], first=False)
        rho, n2, (fx, thL, order), (fy, thR, _), rest = best
        srt = [rest[k] for k in order]
        th = [thL[k] for k in order]
        vth = [thR[k] for k in order]  # remote angles in local sector order
        m2 = len(srt)
        c = srt
        d = srt[1:] + srt[:1]
        ox, oy = X[n1], Y[n1]
        a2 = _sub(X[n2], ox)
        b2 = _sub(Y[n2], oy)
        A: list[tuple[float, ...]] = []
        Ainv: list[tuple[float, ...]] = []
        for k in range(m2):
            alpha = _columns(a2, _sub(X[c[k]], ox), _sub(X[d[k]], ox))
            beta = _columns(b2, _sub(Y[c[k]], oy), _sub(Y[d[k]], oy))
            ia, det_a = _inv3(alpha)
            ib, det_b = _inv3(beta)
            if not det_a * det_b > 0.0:
                raise MappingError(
                    f"the sector between objects {c[k]} and {d[k]} around axis {n1}→{n2} has "
                    f"a singular or orientation-reversing map (det α = {det_a:.3g}, det β = "
                    f"{det_b:.3g}); the objects are nearly degenerate"
                )
            A.append(_mul3(beta, ia))
            Ainv.append(_mul3(alpha, ib))
        rsec = sorted(range(m2), key=vth.__getitem__)
        return CentreChart(
            n1,
            n2,
            rho,
            ox,
            oy,
            fx,
            fy,
            th,
            [vth[k] for k in rsec],
            rsec,
            c,
            d,
            A,
            Ainv,
        )


def _neighbourhoods(objects: list[P3], neighbors: int | None) -> list[list[list[int]]]:
    """For each centre, the candidate sets of other objects its charts may use, in order.

    Without ``neighbors``: one candidate, all other objects. With ``neighbors=K``: its
    min(K, N−1) nearest objects (local distances), then one fewer, …, down to 3, so that a
    centre whose K nearest objects give no valid chart falls back to a smaller
    neighbourhood.
    """
    n = len(objects)
    if neighbors is None:
        return [[[j for j in range(n) if j != i]] for i in range(n)]
    top = min(neighbors, n - 1)
    out = []
    for a, b, c in objects:
        d2 = [
            ((p[0] - a) ** 2 + (p[1] - b) ** 2 + (p[2] - c) ** 2, j) for j, p in enumerate(objects)
        ]
        d2.sort()
        near = [j for _, j in d2[1:]]  # d2[0] is the centre itself
        out.append([sorted(near[:k]) for k in range(top, 2, -1)])
    return out


def _sub(p: P3, o: P3) -> P3:
    return (p[0] - o[0], p[1] - o[1], p[2] - o[2])


def _columns(a: P3, b: P3, c: P3) -> tuple[float, ...]:
    """Row-major 3×3 matrix with columns a, b, c."""
    return (a[0], b[0], c[0], a[1], b[1], c[1], a[2], b[2], c[2])


def _inv3(m: tuple[float, ...]) -> tuple[tuple[float, ...], float]:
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


def _mul3(p: tuple[float, ...], q: tuple[float, ...]) -> tuple[float, ...]:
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


_Projection = tuple[tuple[float, ...], list[float], list[int]] | int


def _project(P: list[P3], n1: int, n2: int, rest: Sequence[int]) -> _Projection:
    """Chart frame (rows n_x, n_y), angles [rad] and angular order of ``rest`` around n1→n2.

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
    tol2 = AXIS_TOL * AXIS_TOL
    angles = []
    atan2 = math.atan2
    for k in rest:
        p = P[k]
        px, py, pz = p[0] - ox, p[1] - oy, p[2] - oz
        u = ux * px + uy * py + uz * pz
        v = vx * px + vy * py + vz * pz
        if u * u + v * v < tol2 * (px * px + py * py + pz * pz):
            return k
        angles.append(atan2(v, u))
    return (ux, uy, uz, vx, vy, vz), angles, sorted(range(len(angles)), key=angles.__getitem__)


_Valid = tuple[tuple[float, ...], list[float], list[int]]
_Best = tuple[float, int, _Valid, _Valid, list[int]]  # ρ, n2, local and remote projection, rest

_LO = ANGLE_TOL_RAD
_MID_LO = _PI - ANGLE_TOL_RAD
_MID_HI = _PI + ANGLE_TOL_RAD
_HI = _TWO_PI - ANGLE_TOL_RAD


def _reproject(
    P: list[P3],
    n1: int,
    old: tuple[tuple[float, ...], list[float], list[int]],
    rest: list[int],
    changed: set[int],
) -> _Projection:
    """``_project`` when only the objects in ``changed`` moved (neither n1 nor n2): the
    frame is kept and only the moved objects' angles are recomputed."""
    frame, old_angles, _ = old
    ux, uy, uz, vx, vy, vz = frame
    ox, oy, oz = P[n1]
    angles = list(old_angles)
    tol2 = AXIS_TOL * AXIS_TOL
    for idx, k in enumerate(rest):
        if k in changed:
            p = P[k]
            px, py, pz = p[0] - ox, p[1] - oy, p[2] - oz
            u = ux * px + uy * py + uz * pz
            v = vx * px + vy * py + vz * pz
            if u * u + v * v < tol2 * (px * px + py * py + pz * pz):
                return k
            angles[idx] = math.atan2(v, u)
    return frame, angles, sorted(range(len(angles)), key=angles.__getitem__)


def _evaluate(sx: Side, sy: Side, n1: int, n2: int, rest: list[int]) -> _Best | str:
    """Check the chart (n1, n2): the chart data if valid, else the reason (convention 2)."""
    loc = sx.project(n1, n2, rest)
    if isinstance(loc, int):
        return f"object {loc} lies on the axis {n1}→{n2} in the local workspace"
    rem = sy.project(n1, n2, rest)
    if isinstance(rem, int):
        return f"object {rem} lies on the axis {n1}→{n2} in the remote workspace"
    _, thL, order = loc
    _, thR, order_r = rem
    m2 = len(rest)
    # same cyclic order: the remote order is a rotation of the local one
    s = order_r.index(order[0])
    if order_r[s:] + order_r[:s] != order:
        for th, srt, side in ((thL, order, "local"), (thR, order_r, "remote")):
            for i in range(m2):  # a degenerate side explains an ambiguous order best
                w = (th[srt[i]] - th[srt[i - 1]]) % _TWO_PI
                if not (_LO < w < _MID_LO or _MID_HI < w < _HI):
                    return (
                        f"the sector between objects {rest[srt[i - 1]]} and {rest[srt[i]]} "
                        f"around axis {n1}→{n2} is degenerate in the {side} workspace (width "
                        f"{w:.4g} rad; objects coplanar with the axis or aligned)"
                    )
        rank_r = [0] * m2
        for i, k in enumerate(order_r):
            rank_r[k] = i
        i = next(i for i in range(m2) if (rank_r[order[i - m2 + 1]] - rank_r[order[i]]) % m2 != 1)
        j = (i + 1) % m2
        return (
            f"objects {rest[order[i]]} and {rest[order[j]]} are in a different angular order "
            f"around axis {n1}→{n2} in the remote workspace"
        )
    rho = 0.0
    last = order[-1]
    prev_l = thL[last] - _TWO_PI
    prev_r = thR[last]
    prev_k = last
    for k in order:  # sector [θ_prev, θ_k) in local angular order
        tl = thL[k]
        tr = thR[k]
        wl = tl - prev_l
        wr = (tr - prev_r) % _TWO_PI
        if not (
            (_LO < wl < _MID_LO or _MID_HI < wl < _HI)
            and (_LO < wr < _MID_LO or _MID_HI < wr < _HI)
            and (wl > _PI) == (wr > _PI)
        ):
            return _sector_reason(n1, n2, rest[prev_k], rest[k], wl, wr)
        rho += wl / wr if wl > wr else wr / wl  # exp(|ln(Δθ/Δϑ)|)
        prev_l = tl
        prev_r = tr
        prev_k = k
    return rho, n2, loc, rem, rest


def _sector_reason(n1: int, n2: int, c: int, d: int, wl: float, wr: float) -> str:
    """Why the sector [θ_c, θ_d) of chart (n1, n2) is refused."""
    between = f"the sector between objects {c} and {d} around axis {n1}→{n2}"
    for w, side in ((wl, "local"), (wr, "remote")):
        if not (_LO < w < _MID_LO or _MID_HI < w < _HI):
            return (
                f"{between} is degenerate in the {side} workspace (width {w:.4g} rad; "
                f"objects coplanar with the axis or aligned)"
            )
    return (
        f"{between} is {wl:.4g} rad wide locally but {wr:.4g} rad remotely (one wider "
        f"than π, the other not: its map would fold space)"
    )


def _best_axis(
    sx: Side, sy: Side, n1: int, members: list[int], *, first: bool, prefer: int | None = None
) -> _Best:
    """The valid axis of centre n1 with the smallest ρ (or, with ``first``, any valid one,
    trying ``prefer`` first).

    Raises:
        MappingError: No axis of n1 gives a valid chart; every axis's reason is listed.
    """
    best: _Best | None = None
    reasons = []
    axes = members
    if first and prefer is not None and prefer in members:
        axes = [prefer] + [k for k in members if k != prefer]
    for n2 in axes:
        rest = [k for k in members if k != n2]
        res = _evaluate(sx, sy, n1, n2, rest)
        if isinstance(res, str):
            reasons.append(res)
            continue
        if first:
            return res
        if best is None or res[0] < best[0]:
            best = res
    if best is None:
        more = len(reasons) - _MAX_REASONS
        text = "; ".join(reasons[:_MAX_REASONS]) + (f"; and {more} more axes" if more > 0 else "")
        raise MappingError(f"no valid chart around object {n1}: {text}")
    return best
