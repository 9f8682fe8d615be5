"""Chart construction of the locally linear mapping (conventions 2, 4, 6, 7).

A rebuild has three parts, each done no more often than needed:

1. **Projections** (:mod:`telemap.mapping._projection`): each workspace's other objects
   around a chart axis, memoized per side and reused across snapshots.
2. **Checks** (:mod:`telemap.mapping._checks`): the fast decision of every rebuild, and the
   reference path that words a refusal.
3. **Validation and charts** (here). Every centre is validated on every rebuild, its
   previous axis first, stopping at the first valid one; a chart checked exactly gets a
   *certificate* (:mod:`telemap.mapping._certificates`), so that a later rebuild whose
   moves stay within its safe radii accepts the chart without recomputing it. The centre
   in use gets the full search for the smallest ρ and its chart (:class:`CentreChart`)
   now, any other centre on first use. A chart's sector maps β α⁻¹ and α β⁻¹ are computed
   on the first call that lands in the sector, from bases α (local) and β (remote) that
   each side memoizes with their inverses and determinants
   (:mod:`telemap.mapping._algebra3`; the chart checks guarantee det α · det β > 0; it is
   checked anyway).

Pure Python floats on purpose: a rebuild checks at most about 2N charts (N centres, plus
the N−1 axes of the centre in use) at a few µs each, fewer with certificates. A batched
numpy construction over all N (N − 1) charts was tried and measured on the 2-core
development machine at 100–110 µs for N = 5 (about 40 numpy calls of 1–3 µs each on arrays
of a few hundred elements), 290 µs for N = 10 and 2 ms for N = 20 (O(N³) angles);
restricted to the 2N charts a rebuild needs, it still took 100 µs for N = 5 and 280 µs for
N = 20.
"""

from __future__ import annotations

import numpy as np

from telemap.mapping._algebra3 import Matrix3, mul3
from telemap.mapping._certificates import Certificate, certificate, certified
from telemap.mapping._checks import Axis, best_axis, distortion, search_best
from telemap.mapping._projection import INF, P3, Frame, Side
from telemap.mapping.base import Chart, FloatArray
from telemap.mapping.errors import MappingError

__all__ = ["CentreChart", "ChartSet"]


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
        frame_x: Frame,
        frame_y: Frame,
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
            A = mul3(self._side_y.bases[key][0], self._side_x.inverse(key))
            self.A[k] = A
        return A

    def backward_map(self, k: int) -> Matrix3:
        """α β⁻¹ of sector k, row-major (computed on first use)."""
        Ainv = self.Ainv[k]
        if Ainv is None:
            key = self._key(k)
            Ainv = mul3(self._side_x.bases[key][0], self._side_y.inverse(key))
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
    axes: list[list[list[Axis]]]
    level: list[int]
    members: list[list[int]]
    valid: list[Axis]
    certificates: list[Certificate | None]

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
        self.best: list[tuple[float, Axis] | None] = [None] * n  # (ρ, axis) once searched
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
                    if cert is not None and certified(cert, sx, objects_y, n1, valid[n1][0]):
                        continue
                    n2, rest, key = valid[n1]
                    if distortion(sx, sy, n1, n2, rest, key) < INF:
                        # a certificate pays off if the axis objects stay put (no frame change)
                        certificates[n1] = (
                            None
                            if n1 in changed or n2 in changed
                            else certificate(sx, sy, rest, key)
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
            valid: Axis | None = None
            if search:
                best = search_best(sx, sy, n1, axes)
                if best is not None:
                    self.best[n1] = best
                    valid = best[1]
            else:
                ordered = sorted(axes, key=lambda a: a[0] != prefer)  # the previous axis first
                valid = next((a for a in ordered if distortion(sx, sy, n1, *a) < INF), None)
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
                best_axis(self.side_x, self.side_y, n1, members, first=not search, prefer=prefer)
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
            best = search_best(self.side_x, self.side_y, n1, self.axes[n1][self.level[n1]])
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
