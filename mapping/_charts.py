"""Chart construction of the locally linear mapping (conventions 2, 4, 6, 7).

A rebuild has three parts, each done no more often than needed:

1. **Projections** (:meth:`Side.project`). For a chart (n1, n2) each workspace's other
   objects are projected on the plane normal to the axis x_n2 − x_n1: a frame and one angle
   [rad] per object. They depend on one side's objects only and are memoized per side. A
   side whose objects did not change is shared by the next snapshot as is; when a few
   objects moved, the projections of the axes they do not belong to keep their frame and
   recompute only the moved objects' angles.
2. **Checks** (:func:`_distortion`). The local side's sectors (angular order, widths, which
   are wider than π; none if one is degenerate) are computed once per local projection and
   memoized with it, so checking a chart against the remote angles is one pass over its
   sectors: each remote width (mod 2π) must lie on the same side of π as the local one and
   away from 0, π and 2π, and the remote widths must add up to 2π rather than 4π, 6π, …,
   which is the same cyclic order on both sides. This gives the same decisions as
   :func:`_evaluate` and bit for bit the same ρ, without building any message;
   :func:`_evaluate` is the reference path that also says *why* a chart is refused, and
   runs only when some centre has no valid chart, to word the error.
3. **Validation and charts.** Every centre is validated on every rebuild, its previous
   axis first, stopping at the first valid one. A chart checked exactly gets a
   *certificate* (:func:`_safe_radius2`): while the local objects and the remote centre and
   axis objects stay put, every other remote object may move within its safe radius of
   where it was without any sector width reaching a refused value, so a later rebuild
   whose moves stay within the radii accepts the chart without recomputing it (a move
   beyond, or of the centre or axis, falls back to the exact check). The centre in use
   gets the full search for the smallest ρ and its chart (:class:`CentreChart`) now, any
   other centre on first use. A chart's sector maps β α⁻¹ and α β⁻¹ are computed on the
   first call that lands in the sector, from bases α (local) and β (remote) that each side
   memoizes with their inverses and determinants (the chart checks guarantee
   det α · det β > 0; it is checked anyway).

Pure Python floats on purpose: a rebuild checks at most about 2N charts (N centres, plus
the N−1 axes of the centre in use) at a few µs each, fewer with certificates. A batched
numpy construction over all N (N − 1) charts was tried and measured on the 2-core
development machine at 100–110 µs for N = 5 (about 40 numpy calls of 1–3 µs each on arrays
of a few hundred elements), 290 µs for N = 10 and 2 ms for N = 20 (O(N³) angles);
restricted to the 2N charts a rebuild needs, it still took 100 µs for N = 5 and 280 µs for
N = 20.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from telemap.mapping.base import Chart, FloatArray
from telemap.mapping.errors import MappingError

AXIS_TOL = 1e-3
"""A projected object closer to the axis than this fraction of its distance to x_n1 is on it."""
ANGLE_TOL_RAD = 1e-3
"""A sector whose width is within this [rad] of 0, π or 2π is degenerate."""
_TWO_PI = 2.0 * math.pi
_PI = math.pi
_MAX_REASONS = 6
_INF = math.inf
_AXIS_TOL2 = AXIS_TOL * AXIS_TOL
_LO = ANGLE_TOL_RAD
_MID_LO = _PI - ANGLE_TOL_RAD
_MID_HI = _PI + ANGLE_TOL_RAD
_HI = _TWO_PI - ANGLE_TOL_RAD
_WINDING_MAX = 3.0 * math.pi
"""The remote widths of a chart add up to 2π·(turns around the axis); one turn is valid."""

P3 = Sequence[float]
"""A position [m] as three floats (a row of ``X.tolist()``)."""
Matrix3 = tuple[float, ...]
"""A 3×3 matrix as 9 floats, row-major."""
_Frame = tuple[float, float, float, float, float, float]
"""Rows n_x, n_y of a right-handed chart frame whose z is along the axis."""
_Projection = tuple[_Frame, list[float]] | int
"""A chart's frame and the angles [rad] of the other objects (in their order), or the
index of an object lying on the axis (no chart)."""
_Sectors = list[tuple[int, float, bool]]
"""Per sector in local angular order: the position in ``rest`` of the object ending it, its
width [rad] and whether that is more than π; empty when a sector is degenerate."""
_Key = tuple[int, int, int]
"""A chart's memo key (n1, n2, number of other objects)."""
_Axis = tuple[int, list[int], _Key]
"""A candidate chart of a centre: axis object n2, the other objects, memo key."""
_Best = tuple[float, int, _Projection, _Projection, list[int]]
"""ρ, n2, local and remote projection, the other objects."""


class CentreChart:
    """The chart of one centre, as plain Python floats and lists for the per-call path.

    The sector maps ``A[k]`` = β α⁻¹ and ``Ainv[k]`` = α β⁻¹ are None until
    :meth:`forward_map` and :meth:`backward_map` compute them (on the first call that
    needs sector k; filling them is idempotent, so concurrent callers are safe).
    """

    __slots__ = (
        "A",
        "Ainv",
        "_np",
        "_side_x",
        "_side_y",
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
        side_x: Side,
        side_y: Side,
        frame_x: _Frame,
        frame_y: _Frame,
        theta: list[float],
        vartheta: list[float],
        remote_sector: list[int],
        c: list[int],
    ) -> None:
        self.n1 = n1
        self.n2 = n2
        self.rho = rho
        self._side_x = side_x
        self._side_y = side_y
        self.origin_x = side_x.objects[n1]
        self.origin_y = side_y.objects[n1]
        self.frame_x = frame_x  # rows n_x, n_y of the local chart frame, 6 floats
        self.frame_y = frame_y  # rows n_x, n_y of the remote chart frame
        self.theta = theta  # sorted local sector start angles [rad]; sector k = [θ_k, θ_k+1)
        self.vartheta = vartheta  # sorted remote sector start angles [rad]
        self.remote_sector = remote_sector  # position in ``vartheta`` -> sector index
        self.c = c  # per sector: start object
        self.d = c[1:] + c[:1]  # per sector: end object
        m = len(c)
        self.A: list[Matrix3 | None] = [None] * m  # per sector β α⁻¹, row-major 9 floats
        self.Ainv: list[Matrix3 | None] = [None] * m  # per sector α β⁻¹
        self._np: tuple[FloatArray, ...] | None = None
        self.reports: list[Chart | None] = [None] * m  # per sector, made on demand

    def _key(self, k: int) -> tuple[int, int, int, int]:
        """The bases' memo key of sector k, after checking det α · det β > 0.

        α = [x_n2 − x_n1, x_c − x_n1, x_d − x_n1] and β the same with the remote objects
        (paper, step 8).

        Raises:
            MappingError: det α · det β <= 0 (excluded by the chart checks of convention 2).
        """
        n1, n2, c, d = key = (self.n1, self.n2, self.c[k], self.d[k])
        det_a = self._side_x.basis(key)[1]
        det_b = self._side_y.basis(key)[1]
        if not det_a * det_b > 0.0:
            raise MappingError(
                f"the sector between objects {c} and {d} around axis {n1}→{n2} has a "
                f"singular or orientation-reversing map (det α = {det_a:.3g}, det β = "
                f"{det_b:.3g}); the objects are nearly degenerate"
            )
        return key

    def forward_map(self, k: int) -> Matrix3:
        """β α⁻¹ of sector k, row-major (computed on first use)."""
        A = self.A[k]
        if A is None:
            key = self._key(k)
            A = _mul3(self._side_y.bases[key][0], self._side_x.inverse(key))
            self.A[k] = A
        return A

    def backward_map(self, k: int) -> Matrix3:
        """α β⁻¹ of sector k, row-major (computed on first use)."""
        Ainv = self.Ainv[k]
        if Ainv is None:
            key = self._key(k)
            Ainv = _mul3(self._side_x.bases[key][0], self._side_y.inverse(key))
            self.Ainv[k] = Ainv
        return Ainv

    def arrays(self) -> tuple[FloatArray, ...]:
        """numpy tables for the batch path: θ, ϑ, remote sector, frames (2,3), A, A⁻¹ (S,3,3)."""
        if self._np is None:
            sectors = range(len(self.c))
            self._np = (
                np.array(self.theta),
                np.array(self.vartheta),
                np.array(self.remote_sector, dtype=np.intp),
                np.array(self.frame_x).reshape(2, 3),
                np.array(self.frame_y).reshape(2, 3),
                np.array([self.forward_map(k) for k in sectors]).reshape(-1, 3, 3),
                np.array([self.backward_map(k) for k in sectors]).reshape(-1, 3, 3),
                np.array(self.origin_x),
                np.array(self.origin_y),
            )
        return self._np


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
        self.cache: dict[_Key, _Projection] = {}
        self.sectors: dict[_Key, _Sectors] = {}
        self.charts: dict[_Key, tuple[_Frame, list[int], list[float], list[int]]] = {}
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

    def project(self, n1: int, n2: int, rest: list[int], key: _Key | None = None) -> _Projection:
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
                res = _reproject(self.objects, n1, n2, old, rest, changed)
            else:
                res = _project(self.objects, n1, n2, rest)
            self.cache[key] = res
        return res

    def local_sectors(self, n1: int, n2: int, rest: list[int], key: _Key) -> _Sectors:
        """This side's sectors as the local side of chart (n1, n2) (memoized; empty if a
        projected object is on the axis or a sector is degenerate).

        Sector i runs from the object before ``order[i]`` to ``order[i]`` (cyclically, the
        wrap-around sector first); its width is computed exactly as in :func:`_evaluate`.
        """
        res = self.sectors.get(key)
        if res is None:
            proj = self.project(n1, n2, rest, key)
            res = []
            if type(proj) is tuple:
                th = proj[1]
                order = sorted(range(len(th)), key=th.__getitem__)
                prev = th[order[-1]] - _TWO_PI
                for k in order:
                    t = th[k]
                    w = t - prev
                    if not (_LO < w < _MID_LO or _MID_HI < w < _HI):
                        res = []
                        break
                    res.append((k, w, w > _PI))
                    prev = t
            self.sectors[key] = res
        return res

    def local_chart(
        self, key: _Key, rest: list[int]
    ) -> tuple[_Frame, list[int], list[float], list[int]]:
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
            m = _basis(self.objects, *key)
            res = (m, _det3(m))
            self.bases[key] = res
        return res

    def inverse(self, key: tuple[int, int, int, int]) -> Matrix3:
        """The inverse of :meth:`basis` (memoized)."""
        res = self.inverses.get(key)
        if res is None:
            res = _inv3(self.basis(key)[0])[0]
            self.inverses[key] = res
        return res


class ChartSet:
    """Objects of both sides and the lazily built chart of every centre (one snapshot)."""

    __slots__ = (
        "X",
        "Y",
        "axes",
        "best",
        "certificates",
        "charts",
        "hoods",
        "level",
        "members",
        "n",
        "objects_x",
        "objects_y",
        "side_x",
        "side_y",
        "valid",
    )

    side_x: Side
    side_y: Side
    hoods: list[list[list[int]]]
    axes: list[list[list[_Axis]]]
    level: list[int]
    members: list[list[int]]
    valid: list[_Axis]
    certificates: list[_Certificate | None]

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
            previous: The snapshot this one replaces (same N and options): the memoized
                projections of a side whose objects are unchanged are reused, and each
                centre's previous axis is tried first.

        Raises:
            MappingError: Some centre has no valid chart (message names objects, reason).
        """
        self.X = X
        self.Y = Y
        n = X.shape[0]
        self.n = n
        if previous is None:
            sx = Side(X.tolist())
            sy = Side(Y.tolist())
        else:
            # update(X=...) or update(Y=...) passes the other side's very same array
            sx = previous.side_x if X is previous.X else previous.side_x.successor(X.tolist())
            if sx is previous.side_x or neighbors is None:
                sy = previous.side_y if Y is previous.Y else previous.side_y.successor(Y.tolist())
            else:  # the neighbourhoods may differ: no projection can be reused
                sx = Side(sx.objects)
                sy = Side(Y.tolist())
        self.side_x = sx
        self.side_y = sy
        self.objects_x = sx.objects
        self.objects_y = sy.objects
        self.charts: list[CentreChart | None] = [None] * n
        self.best: list[tuple[float, _Axis] | None] = [None] * n  # (ρ, axis) once searched
        try:
            if previous is not None and (neighbors is None or sx is previous.side_x):
                # the neighbourhoods (so every candidate chart) depend on X only, if at all
                self.hoods = previous.hoods
                self.axes = previous.axes
                self.level = level = previous.level.copy()
                self.members = previous.members.copy()
                self.valid = valid = previous.valid.copy()
                self.certificates = certificates = previous.certificates.copy()
                objects_y = sy.objects
                changed = sy.changed
                for n1 in range(n):
                    if n1 == eager or level[n1]:
                        self._validate(n1, valid[n1][0], n1 == eager)
                        continue
                    # usual case: the previous axis of the largest neighbourhood still works
                    cert = certificates[n1]
                    if cert is not None and _certified(cert, sx, objects_y, n1, valid[n1][0]):
                        continue
                    n2, rest, key = valid[n1]
                    if _distortion(sx, sy, n1, n2, rest, key) < _INF:
                        # a certificate pays off if the axis objects stay put (no frame change)
                        certificates[n1] = (
                            None
                            if n1 in changed or n2 in changed
                            else _certificate(sx, sy, rest, key)
                        )
                    else:
                        self._validate(n1, n2, False)
            else:
                self.hoods = _neighbourhoods(self.objects_x, neighbors)
                self.axes = [
                    [[(n2, [k for k in m if k != n2], (n1, n2, len(m) - 1)) for n2 in m] for m in h]
                    for n1, h in enumerate(self.hoods)
                ]
                self.level = [0] * n  # per centre, its neighbourhood in ``hoods``
                self.members = [[]] * n  # per centre, the objects its charts use
                self.valid = [(-1, [], (-1, -1, -1))] * n  # per centre, a valid axis
                self.certificates = [None] * n
                for n1 in range(n):
                    prefer = -1 if previous is None else previous.valid[n1][0]
                    self._validate(n1, prefer, n1 == eager)
        finally:
            # the previous sides' memos are needed only while this snapshot is built
            sx.previous = None
            sy.previous = None

    def _validate(self, n1: int, prefer: int, search: bool) -> None:
        """Find a valid chart of centre n1 (the best one if ``search``) or raise the reason.

        Neighbourhoods are tried from the largest down; within one, ``prefer`` first.
        """
        sx, sy = self.side_x, self.side_y
        for level, axes in enumerate(self.axes[n1]):
            valid: _Axis | None = None
            if search:
                best = _search(sx, sy, n1, axes)
                if best is not None:
                    self.best[n1] = best
                    valid = best[1]
            else:
                ordered = sorted(axes, key=lambda a: a[0] != prefer)  # the previous axis first
                valid = next((a for a in ordered if _distortion(sx, sy, n1, *a) < _INF), None)
            if valid is None:
                continue
            self.level[n1] = level
            self.members[n1] = self.hoods[n1][level]
            self.valid[n1] = valid
            self.certificates[n1] = None
            if search:
                self.charts[n1] = self.build(n1)
            return
        raise self._refusal(n1, prefer, search)

    def _refusal(self, n1: int, prefer: int, search: bool) -> MappingError:
        """The error for a centre without a valid chart, with every axis's reason (slow)."""
        hoods = self.hoods[n1]
        error: MappingError | None = None
        for members in hoods:
            try:
                _best_axis(self.side_x, self.side_y, n1, members, first=not search, prefer=prefer)
            except MappingError as exc:
                error = error or exc
                continue
            break  # not expected: the fast checks found no valid chart
        message = str(error) if error is not None else f"no valid chart around object {n1}"
        if len(hoods) > 1:
            message = (
                f"{message} (with its {len(hoods[0])} nearest objects; no smaller "
                f"neighbourhood down to 3 objects has a valid chart either)"
            )
        return MappingError(message)

    def get(self, n1: int) -> CentreChart:
        """The chart of centre ``n1`` (built on first use)."""
        ch = self.charts[n1]
        if ch is None:
            ch = self.build(n1)
            self.charts[n1] = ch
        return ch

    def build(self, n1: int) -> CentreChart:
        """Build the best chart (smallest ρ) of centre ``n1``; sector maps come on demand."""
        best = self.best[n1]
        if best is None:
            best = _search(self.side_x, self.side_y, n1, self.axes[n1][self.level[n1]])
            if best is None:  # validated at construction
                raise MappingError(f"no valid chart around object {n1}")
            self.best[n1] = best
        rho, (n2, rest, key) = best
        sx, sy = self.side_x, self.side_y
        frame_x, order, theta, c = sx.local_chart(key, rest)
        frame_y, thR = sy.cache[key]  # type: ignore[misc]  # valid: projected
        vth = [thR[k] for k in order]  # remote angles in local sector order
        rsec = sorted(range(len(order)), key=vth.__getitem__)
        return CentreChart(
            n1, n2, rho, sx, sy, frame_x, frame_y, theta, [vth[k] for k in rsec], rsec, c
        )


_Certificate = tuple[Side, list[P3], _Frame, list[float], _Sectors, list[int], dict[int, float]]
"""Proof that a chart found valid stays valid (see :func:`_safe_radius2`): the local side and
remote objects it was checked with, the remote frame and angles then, the local sectors and
the other objects, and a memo of their squared safe radii [m²]."""


def _certificate(sx: Side, sy: Side, rest: list[int], key: _Key) -> _Certificate:
    """The certificate of a chart just found valid (its safe radii come on demand)."""
    frame, th = sy.cache[key]  # type: ignore[misc]  # just found valid
    return sx, sy.objects, frame, th, sx.sectors[key], rest, {}


def _safe_radius2(cert: _Certificate, n1: int, obj: int) -> float:
    """Square of how far [m] object ``obj`` may move alone with the chart staying valid.

    While the local objects and the remote centre and axis objects stay where they are, the
    frame is fixed, and an object moved by δ changes its angle by at most asin(δ / L) (L its
    distance to the axis) and cannot come within the axis tolerance while
    δ (1 + tol) < L − tol·D (D its distance to the centre). With α half the smaller margin
    (distance of the remote width to the nearest refused value) of the object's two
    sectors, δ < ½ min(L sin α, (L − tol·D) / (1 + tol)) keeps every width inside its
    interval along the whole move, even when each object moves by up to its own radius, so
    the cyclic order cannot change either: the chart is still valid, which the exact check
    would confirm. The factor ½ leaves room for rounding.
    """
    _, P, frame, th, sectors, rest, _ = cert
    pos = rest.index(obj)
    m = len(sectors)
    i = next(j for j in range(m) if sectors[j][0] == pos)  # sector i ends at obj
    alpha = _PI
    for j in (i, (i + 1) % m):
        k, _, wide = sectors[j]
        w = th[k] - th[sectors[j - 1][0]]
        if w < 0.0:
            w += _TWO_PI
        margin = min(w - _MID_HI, _HI - w) if wide else min(w - _LO, _MID_LO - w)
        alpha = min(alpha, 0.5 * margin)
    if not alpha > 1e-9:
        return 0.0
    ux, uy, uz, vx, vy, vz = frame
    o, p = P[n1], P[obj]
    px, py, pz = p[0] - o[0], p[1] - o[1], p[2] - o[2]
    u = ux * px + uy * py + uz * pz
    v = vx * px + vy * py + vz * pz
    dist_axis = math.sqrt(u * u + v * v)
    dist_centre = math.sqrt(px * px + py * py + pz * pz)
    r = 0.5 * min(
        dist_axis * math.sin(alpha), (dist_axis - AXIS_TOL * dist_centre) / (1.0 + AXIS_TOL)
    )
    return r * r if r > 0.0 else 0.0


def _certified(cert: _Certificate, sx: Side, P: list[P3], n1: int, n2: int) -> bool:
    """Whether ``cert`` proves chart (n1, n2) still valid for the remote objects ``P``."""
    side, ref, _, _, _, rest, radii = cert
    if side is not sx or P[n1] != ref[n1] or P[n2] != ref[n2]:
        return False
    for k in rest:
        p = P[k]
        q = ref[k]
        if p != q:
            r2 = radii.get(k)
            if r2 is None:
                r2 = _safe_radius2(cert, n1, k)
                radii[k] = r2  # idempotent: concurrent snapshots may share the memo
            d0 = p[0] - q[0]
            d1 = p[1] - q[1]
            d2 = p[2] - q[2]
            if not d0 * d0 + d1 * d1 + d2 * d2 < r2:
                return False
    return True


def _search(sx: Side, sy: Side, n1: int, axes: list[_Axis]) -> tuple[float, _Axis] | None:
    """(ρ, axis) of the valid axis with the smallest ρ (the first on ties), or None."""
    best_rho = _INF
    best: _Axis | None = None
    for axis in axes:
        rho = _distortion(sx, sy, n1, *axis)
        if rho < best_rho:
            best_rho, best = rho, axis
    return None if best is None else (best_rho, best)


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


def _basis(P: list[P3], n1: int, i: int, j: int, k: int) -> Matrix3:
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


def _det3(m: Matrix3) -> float:
    """Determinant of a 3×3 matrix, by cofactors (the same arithmetic as :func:`_inv3`)."""
    a, b, c, d, e, f, g, h, i = m
    return a * (e * i - f * h) + b * (f * g - d * i) + c * (d * h - e * g)


def _inv3(m: Matrix3) -> tuple[Matrix3, float]:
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


def _mul3(p: Matrix3, q: Matrix3) -> Matrix3:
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


def _project(P: list[P3], n1: int, n2: int, rest: Sequence[int]) -> _Projection:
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
        if u * u + v * v < _AXIS_TOL2 * (px * px + py * py + pz * pz):
            return k
        angles.append(atan2(v, u))
    return (ux, uy, uz, vx, vy, vz), angles


def _reproject(
    P: list[P3],
    n1: int,
    n2: int,
    old: tuple[_Frame, list[float]],
    rest: list[int],
    changed: set[int],
) -> _Projection:
    """``_project`` when only the objects in ``changed`` moved (neither n1 nor n2): the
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
            if u * u + v * v < _AXIS_TOL2 * (px * px + py * py + pz * pz):
                return _project(P, n1, n2, rest)  # it names the first object on the axis
            angles[rest.index(k)] = math.atan2(v, u)
    return frame, angles


def _distortion(sx: Side, sy: Side, n1: int, n2: int, rest: list[int], key: _Key) -> float:
    """ρ of the chart (n1, n2) if it is valid (conventions 2 and 4), else inf.

    The fast check of every rebuild: the same decisions and bit for bit the same ρ as
    :func:`_evaluate`, without the reasons. The local sectors are memoized; the remote
    angles are visited once, in local order: the remote width of each sector must be
    non-degenerate and on the same side of π as the local one, and the remote widths must
    add up to 2π rather than a multiple of it (every width being positive, that is the same
    cyclic order on both sides).
    """
    sectors = sx.sectors.get(key)
    if sectors is None:
        sectors = sx.local_sectors(n1, n2, rest, key)
    if not sectors:
        return _INF
    rem = sy.cache.get(key)
    if rem is None:  # Side.project, inlined: this is the hot path of a rebuild
        prev_side = sy.previous
        old = None if prev_side is None else prev_side.cache.get(key)
        changed = sy.changed
        if type(old) is tuple and n1 not in changed and n2 not in changed:
            rem = _reproject(sy.objects, n1, n2, old, rest, changed)
        else:
            rem = _project(sy.objects, n1, n2, rest)
        sy.cache[key] = rem
    if type(rem) is not tuple:
        return _INF
    th = rem[1]
    prev = th[sectors[-1][0]]
    rho = 0.0
    total = 0.0
    for k, wl, wide in sectors:
        t = th[k]
        w = t - prev  # the remote width mod 2π, as ``(t - prev) % 2π`` (|t − prev| <= 2π)
        if w < 0.0:
            w += _TWO_PI
        if wide:
            if not _MID_HI < w < _HI:
                return _INF
        elif not _LO < w < _MID_LO:
            return _INF
        rho += wl / w if wl > w else w / wl  # exp(|ln(Δθ/Δϑ)|)
        total += w
        prev = t
    return rho if total < _WINDING_MAX else _INF


def _evaluate(sx: Side, sy: Side, n1: int, n2: int, rest: list[int]) -> _Best | str:
    """Check the chart (n1, n2): the chart data if valid, else the reason (convention 2).

    The reference path, used to word errors: :func:`_distortion` decides the same faster.
    """
    loc = sx.project(n1, n2, rest)
    if isinstance(loc, int):
        return f"object {loc} lies on the axis {n1}→{n2} in the local workspace"
    rem = sy.project(n1, n2, rest)
    if isinstance(rem, int):
        return f"object {rem} lies on the axis {n1}→{n2} in the remote workspace"
    thL, thR = loc[1], rem[1]
    order = sorted(range(len(thL)), key=thL.__getitem__)
    order_r = sorted(range(len(thR)), key=thR.__getitem__)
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
    trying ``prefer`` first), by the reference path :func:`_evaluate`.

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
