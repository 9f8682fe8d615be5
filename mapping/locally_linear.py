"""The locally linear mapping Φ of Gao et al. 2021 (Algorithm 1), with cached charts.

Given N >= 4 corresponding object positions X = {x_i} (local) and Y = {y_i} (remote), Φ is
piecewise linear: around a *centre* object n1 and an *axis* object n2, space is cut into
angular sectors by the half-planes through the axis x_n1→x_n2 and the other objects, and each
sector [θ_c, θ_d) gets the linear map with the ordered basis of the paper's step 8:

    α = [x_n2 − x_n1, x_c − x_n1, x_d − x_n1],   β = [y_n2 − y_n1, y_c − y_n1, y_d − y_n1],
    y = β α⁻¹ (x − x_n1) + y_n1,                 ẏ = β α⁻¹ ẋ.

The paper leaves some choices open. This implementation fixes them as follows.

1. **Centre n1.** Initially the object nearest to the point. Afterwards n1 switches to the
   nearest object only when the point comes within ``threshold`` [m] of it (hysteresis).
   With ``center=None`` the mapping is stateful: ``forward`` selects from x among X,
   ``backward`` from y among Y, ``select_center`` from either. With an explicit ``center``
   a call is stateless (the hysteresis state is neither read nor changed). ``center`` and
   ``chart`` report the centre and the chart (n1, n2, c, d) used by the last call.
2. **Valid charts.** For each n2 != n1 a frame is built with z along x_n2 − x_n1 and the
   other N−2 objects are projected on its xy plane, on both sides. The chart is valid when
   the angular orders of the projections are the same **cyclically** on both sides (so the
   result does not depend on the choice of n3, which only rotates every angle), no
   projected object lies on the axis (distance to the axis below 1e-3 of its distance to
   x_n1), no sector is degenerate (width within 1e-3 rad of 0 or π: the basis would be
   singular), and — a condition the paper does not state but bijectivity needs — no
   sector is wider than π on one side and narrower on the other (its linear map would have
   a negative determinant and fold space). Hence every sector map has det(β α⁻¹) > 0.
3. **Sectors** are cyclic, the wrap-around sector included; a point whose angle is θ
   belongs to the sector [θ_c, θ_d) with θ_c <= θ < θ_d (modulo 2π). Points on the axis
   (angle undefined) take angle 0; every sector map agrees there. The lookup and the
   sector maps, for one point and for a batch, are in ``telemap.mapping._sectors``.
4. **Distortion.** ρ = Σ over the N−2 sectors of exp(|ln(Δθ/Δϑ)|) (Δθ local, Δϑ remote
   sector widths); the valid n2 with the smallest ρ wins. ρ depends on the objects only,
   so each centre has exactly one chart (one n2), used for every point.
5. **Output.** y = β α⁻¹ (x − x_n1) + y_n1 and ẏ = β α⁻¹ ẋ; ``backward`` is the same
   construction with the roles of X and Y swapped (x = α β⁻¹ (y − y_n1) + x_n1), and the
   sector of y is looked up among the remote angles, so for the same centre
   ``backward(*forward(x, ẋ, center=c), center=c) == (x, ẋ)`` up to rounding.
6. **Validation** at construction and on every ``update``: N >= 4, X and Y of equal shape
   (N,3), finite, no two objects of one side closer than 1e-6 m, and at least one valid
   chart for every centre. Otherwise :class:`~mapping.MappingError` names the objects and
   the reason. A failed ``update`` leaves the previous mapping in place.
7. **Caching.** Charts depend only on the objects, so they are cached, and a rebuild
   (constructor or ``update``) redoes only what the moved objects affect (see
   ``telemap.mapping._charts``): projections are memoized per workspace, a workspace whose objects
   did not move is shared with the previous snapshot, and a moved object's angle is
   recomputed in the charts whose axis it does not belong to. Every centre is validated on
   every rebuild, trying its previous axis first and stopping at the first valid one; a
   centre whose previous chart comes with a *certificate* (every other remote object still
   within its safe radius of where it was when the chart was last checked exactly, and
   the local objects and the chart's centre and axis not moved) is valid without
   recomputing anything: the safe radius bounds how far an object can move before any
   sector width could reach a refused value. The centre in use gets the full search for
   the smallest ρ and its chart now; any other centre on first use. A chart's sector maps
   β α⁻¹ and α β⁻¹ are computed on the first call that lands in the sector. A call then
   costs a projection onto the chart's 2D frame, one atan2, one bisection and one 3×3
   product. ``update`` builds a new snapshot and swaps it in atomically (a concurrent call
   sees either the old or the new mapping, never a mix; lazily filled caches are
   idempotent). Outcomes do not depend on what was reused: an updated mapping equals one
   built afresh from the same objects, and a refused update gives the same reasons (the
   previous axis's first).

Beyond the paper: with ``neighbors=K`` the charts of centre n1 are built from n1 and its K
nearest objects in the local workspace only (K >= 3), so that a single object far away in a
different order no longer invalidates every chart; when those K give no valid chart, the
K−1, …, 3 nearest are tried in turn (the first that works is used; ``chart_objects``
reports it). Φ(x_i) = y_i then holds exactly for the objects of the centre's neighbourhood
(and always for x_i with centre i, which is where the hysteresis switches to).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from telemap.mapping._charts import ChartSet
from telemap.mapping._projection import P3
from telemap.mapping._sectors import check_center, map_batch, map_point, map_vector, sector
from telemap.mapping.base import (
    Chart,
    FloatArray,
    Mapping,
    check_pair,
    object_pair,
    object_set,
    points,
    read_only_copy,
    vec3,
)
from telemap.mapping.errors import MappingError


class LocallyLinearMapping(Mapping):
    """Locally linear mapping between two workspaces (Gao et al. 2021, Algorithm 1).

    See the module docstring for the exact conventions (centre hysteresis, chart validity,
    sectors, distortion, validation, caching).

    Args:
        X: Local object positions (N,3) [m], N >= 4.
        Y: Remote object positions (N,3) [m], in the same order as X.
        threshold: Hysteresis radius [m]: the centre switches to the nearest object only
            when the point is closer than this to it.
        neighbors: If given (K >= 3), each centre's charts use only its K nearest objects
            (local distances), or fewer (down to 3) when those give no valid chart; None
            uses all objects (the paper).

    Raises:
        MappingError: Invalid objects or options (message names objects and reason).
    """

    def __init__(
        self,
        X: ArrayLike,
        Y: ArrayLike,
        threshold: float = 0.05,
        neighbors: int | None = None,
    ) -> None:
        if isinstance(threshold, bool) or not isinstance(threshold, (int, float)):
            raise MappingError(f"threshold must be a number in [m], got {threshold!r}")
        if not (math.isfinite(threshold) and threshold >= 0.0):
            raise MappingError(f"threshold must be finite and >= 0 [m], got {threshold!r}")
        if neighbors is not None and (
            isinstance(neighbors, bool) or not isinstance(neighbors, int) or neighbors < 3
        ):
            raise MappingError(f"neighbors must be None or an integer >= 3, got {neighbors!r}")
        self._threshold = float(threshold)
        self._threshold2 = float(threshold) ** 2
        self._neighbors = neighbors
        Xv, Yv = object_pair(X, Y, 4)
        self._state = _chart_set(Xv, Yv, neighbors, None, None)
        self._held: int | None = None
        self._last_center: int | None = None
        self._last_sector = 0

    # ------------------------------------------------------------------ properties
    @property
    def threshold(self) -> float:
        """Hysteresis radius [m]."""
        return self._threshold

    @property
    def neighbors(self) -> int | None:
        """Neighbourhood size K of each centre's charts, or None (all objects)."""
        return self._neighbors

    @property
    def n_objects(self) -> int:
        """Number of objects per side N."""
        return self._state.n

    @property
    def X(self) -> FloatArray:  # noqa: N802
        """Read-only copy of the local object positions (N,3) [m]."""
        return read_only_copy(self._state.X)

    @property
    def Y(self) -> FloatArray:  # noqa: N802
        """Read-only copy of the remote object positions (N,3) [m]."""
        return read_only_copy(self._state.Y)

    @property
    def center(self) -> int | None:
        """Centre n1 used by the last call (None before the first call)."""
        return self._last_center

    @property
    def chart(self) -> Chart | None:
        """Chart (n1, n2, c, d) used by the last call (None before the first call)."""
        n1 = self._last_center
        if n1 is None:
            return None
        ch = self._state.get(n1)
        k = self._last_sector
        report = ch.reports[k]
        if report is None:
            report = Chart(n1, ch.n2, ch.c[k], ch.d[k])
            ch.reports[k] = report
        return report

    def axis_of(self, center: int) -> int:
        """Axis object n2 of the chart of ``center``."""
        return self._state.get(check_center(center, self._state.n)).n2

    def chart_objects(self, center: int) -> list[int]:
        """The other objects the chart of ``center`` is built from (all, or a neighbourhood).

        With ``neighbors=K`` these are the centre's K nearest objects, or fewer (down to 3)
        when those give no valid chart. Φ(x_j) = y_j holds exactly for them and the centre.
        """
        s = self._state
        return list(s.members[check_center(center, s.n)])

    def distortion(self, center: int) -> float:
        """Distortion ρ of the chart of ``center`` (N−2 for an undistorted chart)."""
        return self._state.get(check_center(center, self._state.n)).rho

    # ------------------------------------------------------------------ centre
    def _hysteresis(self, objects: list[P3], p0: float, p1: float, p2: float) -> int:
        best = 0
        best_d2 = math.inf
        for i, (a, b, c) in enumerate(objects):
            d2 = (p0 - a) ** 2 + (p1 - b) ** 2 + (p2 - c) ** 2
            if d2 < best_d2:
                best, best_d2 = i, d2
        held = self._held
        if held is None or held >= len(objects) or best_d2 < self._threshold2:
            held = best
            self._held = held
        return held

    def select_center(self, point: ArrayLike, *, side: str = "local", commit: bool = True) -> int:
        """The centre the hysteresis rule (convention 1) picks for a point, without mapping.

        The local site calls this every tick with its end-effector position, sends the
        result with its state, and maps with ``center=`` explicitly in both directions.

        Args:
            point: Position [m] in the ``side`` workspace.
            side: ``"local"`` (select among X) or ``"remote"`` (select among Y).
            commit: If True (default), advance the hysteresis state (as a stateful call
                would) and report the centre in ``center``; if False, only ask.

        Returns:
            The centre object index n1.
        """
        if side not in ("local", "remote"):
            raise MappingError(f"side must be 'local' or 'remote', got {side!r}")
        p0, p1, p2 = vec3(point, "point")
        s = self._state
        objects = s.objects_x if side == "local" else s.objects_y
        if commit:
            n1 = self._hysteresis(objects, p0, p1, p2)
            self._last_center = n1
            self._last_sector = sector(s.get(n1), p0, p1, p2, side == "remote")
            return n1
        saved = self._held
        try:
            return self._hysteresis(objects, p0, p1, p2)
        finally:
            self._held = saved

    def reset_center(self) -> None:
        """Forget the hysteresis state: the next stateful call picks the nearest object."""
        self._held = None

    # ------------------------------------------------------------------ single point
    def forward(
        self, x: ArrayLike, xdot: ArrayLike | None = None, center: int | None = None
    ) -> tuple[FloatArray, FloatArray | None]:
        """Map a local state to the remote workspace: y = β α⁻¹ (x − x_n1) + y_n1.

        Args:
            x: Local position (3,) [m].
            xdot: Local velocity (3,) [m/s], or None.
            center: Centre object n1 (stateless call), or None for the hysteresis rule.

        Returns:
            (y, ẏ): remote position (3,) [m] and velocity (3,) [m/s] (None if xdot is None).
        """
        s = self._state
        x0, x1, x2 = vec3(x, "x")
        if center is None:
            n1 = self._hysteresis(s.objects_x, x0, x1, x2)
        else:
            n1 = check_center(center, s.n)
        y, a, k = map_point(s.charts[n1] or s.get(n1), x0, x1, x2, False)
        self._last_center = n1
        self._last_sector = k
        if xdot is None:
            return y, None
        return y, map_vector(a, vec3(xdot, "xdot"))

    def backward(
        self, y: ArrayLike, ydot: ArrayLike | None = None, center: int | None = None
    ) -> tuple[FloatArray, FloatArray | None]:
        """Map a remote state to the local workspace: x = α β⁻¹ (y − y_n1) + x_n1.

        Args:
            y: Remote position (3,) [m].
            ydot: Remote velocity (3,) [m/s], or None.
            center: Centre object n1 (stateless call), or None for the hysteresis rule
                (applied to y among the remote objects Y).

        Returns:
            (x, ẋ): local position (3,) [m] and velocity (3,) [m/s] (None if ydot is None).
        """
        s = self._state
        y0, y1, y2 = vec3(y, "y")
        if center is None:
            n1 = self._hysteresis(s.objects_y, y0, y1, y2)
        else:
            n1 = check_center(center, s.n)
        x, a, k = map_point(s.charts[n1] or s.get(n1), y0, y1, y2, True)
        self._last_center = n1
        self._last_sector = k
        if ydot is None:
            return x, None
        return x, map_vector(a, vec3(ydot, "ydot"))

    def jacobian(self, x: ArrayLike, center: int) -> FloatArray:
        """The forward Jacobian ∂y/∂x = β α⁻¹ (3,3) of the sector holding local x."""
        s = self._state
        n1 = check_center(center, s.n)
        x0, x1, x2 = vec3(x, "x")
        ch = s.get(n1)
        k = sector(ch, x0, x1, x2, False)
        return np.array(ch.forward_map(k)).reshape(3, 3)

    # ------------------------------------------------------------------ batch
    def forward_batch(self, P: ArrayLike, center: int | ArrayLike | None = None) -> FloatArray:
        """Map local positions (M,3) [m] to remote positions (M,3) [m], vectorized.

        Args:
            P: Local positions (M,3) [m].
            center: One centre for every point, an (M,) array of centres, or None: each
                point uses its nearest local object (stateless; no hysteresis).
        """
        return map_batch(self._state, points(P, "P"), center, False)

    def backward_batch(self, P: ArrayLike, center: int | ArrayLike | None = None) -> FloatArray:
        """Map remote positions (M,3) [m] to local positions (M,3) [m], vectorized.

        Args:
            P: Remote positions (M,3) [m].
            center: As in :meth:`forward_batch`; None picks each point's nearest remote
                object.
        """
        return map_batch(self._state, points(P, "P"), center, True)

    # ------------------------------------------------------------------ update
    def update(self, X: ArrayLike | None = None, Y: ArrayLike | None = None) -> None:
        """Replace the local and/or remote object positions and rebuild the charts.

        Args:
            X: New local object positions (N,3) [m], or None to keep them.
            Y: New remote object positions (N,3) [m], or None to keep them.

        Raises:
            MappingError: The new sets are invalid (convention 6); the previous mapping,
                charts and centre stay in place.
        """
        old = self._state
        Xv = old.X if X is None else object_set(X, "local")
        Yv = old.Y if Y is None else object_set(Y, "remote")
        check_pair(Xv, Yv, 4)
        same_n = Xv.shape[0] == old.n
        new = _chart_set(
            Xv, Yv, self._neighbors, self._last_center if same_n else None, old if same_n else None
        )
        if not same_n:
            self._held = None
            self._last_center = None
            self._last_sector = 0
        self._state = new


PLANAR_TOL_M = 1e-4
"""Objects all within this distance [m] of one plane are reported as coplanar."""


def _chart_set(
    X: FloatArray,
    Y: FloatArray,
    neighbors: int | None,
    eager: int | None,
    previous: ChartSet | None,
) -> ChartSet:
    """Build a chart set; a refusal caused by coplanar objects says so first."""
    try:
        return ChartSet(X, Y, neighbors, eager, previous)
    except MappingError as exc:
        for P, side in ((X, "local"), (Y, "remote")):
            spread = np.linalg.svd(P - P.mean(axis=0), compute_uv=False)[-1] / math.sqrt(len(P))
            if spread < PLANAR_TOL_M:
                raise MappingError(
                    f"the {side} objects are coplanar or collinear (rms distance to their best "
                    f"plane {spread:.2g} m < {PLANAR_TOL_M:g} m): the locally linear mapping "
                    f"needs objects at different heights, in general 3D position ({exc})"
                ) from None
        raise
