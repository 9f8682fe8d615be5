"""Diffeomorphic matching (Perrin & Schlehuber-Caissier 2016), the paper's Table 1 baseline.

Φ = ψ_K ∘ … ∘ ψ_1 with locally weighted translations

    ψ_j(x) = x + exp(−ρ_j² ‖x − c_j‖²) v_j,

each a diffeomorphism when 0 <= ρ_j ‖v_j‖ < sqrt(e/2).

**Training set** (as in the paper): the centre object is joined to every other object by a
straight line, sampled at ``samples_per_line`` evenly spaced points, on both sides; sample
s of line i in the local workspace corresponds to sample s of line i in the remote one.

**Learning**: start from the local samples Z = S. At step j, centre on the worst-matched
sample, c_j = z_i with i = argmax ‖t_i − z_i‖, set v_j = β (t_i − z_i), choose ρ_j in
[0, μ ρ_max], ρ_max = sqrt(e/2)/‖v_j‖, minimising Σ ‖t − ψ_j(z)‖² (a 16-point grid then a
golden-section search), and apply ψ_j to Z. Stop after K kernels or when the mean matching
error is below ``tolerance_m``.

**Backward**: invert each kernel in reverse order. With x = y − λ v_j, λ in [0, 1] solves
λ = exp(−ρ_j² ‖y − λ v_j − c_j‖²), a scalar equation solved by safeguarded Newton steps.

**Velocity**: through the product of the kernel Jacobians
J_j = I + v_j g_jᵀ, g_j = −2 ρ_j² exp(−ρ_j² ‖x − c_j‖²)(x − c_j); backward uses
J_j⁻¹ = I − v_j g_jᵀ / (1 + g_jᵀ v_j) (Sherman–Morrison).
"""

from __future__ import annotations

import math
import time

import numpy as np
from numpy.typing import ArrayLike

from telemap.mapping.base import FloatArray, Mapping, object_pair, points, read_only_copy, vec3
from telemap.mapping.errors import MappingError

_RHO_FACTOR = math.sqrt(math.e / 2.0)
_SKIP = 50.0  # kernels with ρ²‖x − c‖² above this contribute < 2e-22 ‖v‖: skipped
_GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0


class DiffeomorphicMapping(Mapping):
    """Diffeomorphic mapping learned from object positions (the paper's baseline [18]).

    Args:
        X: Local object positions (N,3) [m], N >= 2.
        Y: Remote object positions (N,3) [m].
        center_index: The object joined to all others by the training lines.
        K: Maximum number of kernels.
        beta: Step fraction β in (0, 1].
        mu: Safety factor μ in (0, 1) on ρ_max.
        tolerance_m: Stop when the mean matching error [m] over the samples is below this.
        samples_per_line: Samples per training line (>= 2).

    Raises:
        MappingError: Invalid objects or options.
    """

    def __init__(
        self,
        X: ArrayLike,
        Y: ArrayLike,
        center_index: int = 0,
        K: int = 200,
        beta: float = 0.5,
        mu: float = 0.9,
        tolerance_m: float = 1e-3,
        samples_per_line: int = 200,
    ) -> None:
        for name, value, ok in (
            ("K", K, isinstance(K, int) and not isinstance(K, bool) and K >= 1),
            ("beta", beta, isinstance(beta, (int, float)) and 0.0 < beta <= 1.0),
            ("mu", mu, isinstance(mu, (int, float)) and 0.0 < mu < 1.0),
            (
                "tolerance_m",
                tolerance_m,
                isinstance(tolerance_m, (int, float)) and tolerance_m >= 0.0,
            ),
            (
                "samples_per_line",
                samples_per_line,
                isinstance(samples_per_line, int) and samples_per_line >= 2,
            ),
        ):
            if not ok:
                raise MappingError(f"invalid {name}={value!r} for the diffeomorphic mapping")
        self._options = (int(K), float(beta), float(mu), float(tolerance_m), samples_per_line)
        self._center_index = center_index
        self._learn(X, Y)

    # ------------------------------------------------------------------ learning
    def _learn(self, X: ArrayLike, Y: ArrayLike) -> None:
        Xv, Yv = object_pair(X, Y, 2)
        n = Xv.shape[0]
        ci = self._center_index
        if isinstance(ci, bool) or not isinstance(ci, (int, np.integer)) or not 0 <= ci < n:
            raise MappingError(f"center_index must be an object index in [0, {n}), got {ci!r}")
        K, beta, mu, tol, spl = self._options
        t0 = time.perf_counter_ns()
        S, T = training_set(Xv, Yv, int(ci), spl)
        Z = S.copy()
        kernels: list[tuple[float, float, float, float, float, float, float]] = []
        E = T - Z
        err2 = np.einsum("ij,ij->i", E, E)
        for _ in range(K):
            if np.sqrt(err2).mean() <= tol:
                break
            i = int(np.argmax(err2))
            c = Z[i].copy()
            v = beta * E[i]
            vv = float(v @ v)
            if vv == 0.0:
                break
            d2 = np.einsum("ij,ij->i", Z - c, Z - c)
            Ev = E @ v
            r2 = _best_rho2(d2, Ev, vv, mu * _RHO_FACTOR / math.sqrt(vv))
            w = np.exp(-r2 * d2)
            Z += w[:, None] * v
            E = T - Z
            err2 = np.einsum("ij,ij->i", E, E)
            kernels.append((c[0], c[1], c[2], v[0], v[1], v[2], r2))
        self._learning_time_s = (time.perf_counter_ns() - t0) * 1e-9
        self._kernels = [tuple(float(a) for a in k) for k in kernels]
        arr = np.array(self._kernels, dtype=np.float64).reshape(-1, 7)
        self._c_np, self._v_np, self._r2_np = arr[:, :3], arr[:, 3:6], arr[:, 6]
        self._vnorm = np.linalg.norm(self._v_np, axis=1).tolist()
        self._residual_m = float(np.sqrt(err2).mean())
        self._X, self._Y = Xv, Yv
        self._object_error_m = float(np.linalg.norm(self.forward_batch(Xv) - Yv, axis=1).mean())

    @property
    def learning_time_s(self) -> float:
        """Wall time [s] of the last learning (construction or update)."""
        return self._learning_time_s

    @property
    def residual_error_m(self) -> float:
        """Mean matching error ‖Φ(s) − t‖ [m] over the training samples."""
        return self._residual_m

    @property
    def object_error_m(self) -> float:
        """Mean error ‖Φ(x_i) − y_i‖ [m] over the objects (the paper's Table 1 error)."""
        return self._object_error_m

    @property
    def n_kernels(self) -> int:
        """Number of kernels K actually used (learning may stop early)."""
        return len(self._kernels)

    @property
    def center(self) -> None:
        """Always None: the diffeomorphic mapping has no charts (``center=`` is ignored)."""
        return None

    @property
    def center_index(self) -> int:
        """The object the training lines start from."""
        return int(self._center_index)

    @property
    def X(self) -> FloatArray:  # noqa: N802
        """Read-only copy of the local object positions (N,3) [m]."""
        return read_only_copy(self._X)

    @property
    def Y(self) -> FloatArray:  # noqa: N802
        """Read-only copy of the remote object positions (N,3) [m]."""
        return read_only_copy(self._Y)

    def update(self, X: ArrayLike | None = None, Y: ArrayLike | None = None) -> None:
        """Re-learn from new object positions (slow: tens of milliseconds).

        Raises:
            MappingError: Invalid sets; the previous mapping is kept.
        """
        saved = self.__dict__.copy()
        try:
            self._learn(self._X if X is None else X, self._Y if Y is None else Y)
        except MappingError:
            self.__dict__.update(saved)
            raise

    # ------------------------------------------------------------------ single point
    def forward(
        self, x: ArrayLike, xdot: ArrayLike | None = None, center: int | None = None
    ) -> tuple[FloatArray, FloatArray | None]:
        """y = ψ_K ∘ … ∘ ψ_1(x), ẏ = J_K ⋯ J_1 ẋ (positions [m], velocities [m/s])."""
        x0, x1, x2 = vec3(x, "x")
        exp = math.exp
        if xdot is None:
            for cx, cy, cz, vx, vy, vz, r2 in self._kernels:
                dx, dy, dz = x0 - cx, x1 - cy, x2 - cz
                t = r2 * (dx * dx + dy * dy + dz * dz)
                if t < _SKIP:
                    w = exp(-t)
                    x0 += w * vx
                    x1 += w * vy
                    x2 += w * vz
            return np.array((x0, x1, x2)), None
        u0, u1, u2 = vec3(xdot, "xdot")
        for cx, cy, cz, vx, vy, vz, r2 in self._kernels:
            dx, dy, dz = x0 - cx, x1 - cy, x2 - cz
            t = r2 * (dx * dx + dy * dy + dz * dz)
            if t < _SKIP:
                w = exp(-t)
                s = -2.0 * r2 * w * (dx * u0 + dy * u1 + dz * u2)  # g·ẋ
                u0 += s * vx
                u1 += s * vy
                u2 += s * vz
                x0 += w * vx
                x1 += w * vy
                x2 += w * vz
        return np.array((x0, x1, x2)), np.array((u0, u1, u2))

    def backward(
        self, y: ArrayLike, ydot: ArrayLike | None = None, center: int | None = None
    ) -> tuple[FloatArray, FloatArray | None]:
        """x = Φ⁻¹(y) by inverting each kernel in reverse order; ẋ = J⁻¹ ẏ."""
        y0, y1, y2 = vec3(y, "y")
        with_vel = ydot is not None
        u0, u1, u2 = vec3(ydot, "ydot") if ydot is not None else (0.0, 0.0, 0.0)
        exp = math.exp
        sqrt = math.sqrt
        kernels = self._kernels
        vnorm = self._vnorm
        for j in range(len(kernels) - 1, -1, -1):
            cx, cy, cz, vx, vy, vz, r2 = kernels[j]
            ex, ey, ez = y0 - cx, y1 - cy, y2 - cz
            ee = ex * ex + ey * ey + ez * ez
            gap = sqrt(ee) - vnorm[j]  # ‖x − c‖ >= ‖y − c‖ − ‖v‖
            if gap > 0.0 and r2 * gap * gap > _SKIP:
                continue
            ev = ex * vx + ey * vy + ez * vz
            vv = vnorm[j] * vnorm[j]
            lam = exp(-r2 * ee)
            for _ in range(50):
                w = exp(-r2 * (ee - 2.0 * lam * ev + lam * lam * vv))
                step = (lam - w) / (1.0 + r2 * w * (2.0 * lam * vv - 2.0 * ev))
                new = lam - step
                if new < 0.0:
                    new = 0.5 * lam
                elif new > 1.0:
                    new = 0.5 * (lam + 1.0)
                if abs(new - lam) <= 1e-15:
                    lam = new
                    break
                lam = new
            y0 -= lam * vx
            y1 -= lam * vy
            y2 -= lam * vz
            if with_vel:
                # J⁻¹ ẏ with g = −2 r2 w (x − c) at the pre-image x, w = λ
                dx, dy, dz = y0 - cx, y1 - cy, y2 - cz
                k = -2.0 * r2 * lam
                gu = k * (dx * u0 + dy * u1 + dz * u2)
                gv = k * (dx * vx + dy * vy + dz * vz)
                s = gu / (1.0 + gv)
                u0 -= s * vx
                u1 -= s * vy
                u2 -= s * vz
        x = np.array((y0, y1, y2))
        return x, (np.array((u0, u1, u2)) if with_vel else None)

    # ------------------------------------------------------------------ batch
    def forward_batch(self, P: ArrayLike, center: int | ArrayLike | None = None) -> FloatArray:
        """Φ over (M,3) local positions [m], vectorized over points."""
        Z = points(P, "P")
        for c, v, r2 in zip(self._c_np, self._v_np, self._r2_np, strict=True):
            d = Z - c
            Z += np.exp(-r2 * np.einsum("ij,ij->i", d, d))[:, None] * v
        return Z

    def backward_batch(self, P: ArrayLike, center: int | ArrayLike | None = None) -> FloatArray:
        """Φ⁻¹ over (M,3) remote positions [m], vectorized over points (Newton per kernel)."""
        Yp = points(P, "P")
        for j in range(len(self._kernels) - 1, -1, -1):
            c, v, r2 = self._c_np[j], self._v_np[j], self._r2_np[j]
            e = Yp - c
            ee = np.einsum("ij,ij->i", e, e)
            ev = e @ v
            vv = float(v @ v)
            lam = np.exp(-r2 * ee)
            for _ in range(50):
                w = np.exp(-r2 * (ee - 2.0 * lam * ev + lam * lam * vv))
                new = lam - (lam - w) / (1.0 + r2 * w * (2.0 * lam * vv - 2.0 * ev))
                new = np.where(new < 0.0, 0.5 * lam, np.where(new > 1.0, 0.5 * (lam + 1.0), new))
                done = np.max(np.abs(new - lam), initial=0.0) <= 1e-15
                lam = new
                if done:
                    break
            Yp -= lam[:, None] * v
        return Yp


def training_set(
    X: FloatArray, Y: FloatArray, center: int, samples_per_line: int
) -> tuple[FloatArray, FloatArray]:
    """The paper's training samples: lines from the centre object to each other object.

    Returns:
        (S, T): corresponding local and remote samples ((N−1)·samples_per_line, 3) [m].
    """
    s = np.linspace(0.0, 1.0, samples_per_line)[:, None]
    others = [i for i in range(X.shape[0]) if i != center]
    S = np.concatenate([X[center] + s * (X[i] - X[center]) for i in others])
    T = np.concatenate([Y[center] + s * (Y[i] - Y[center]) for i in others])
    return S, T


def _best_rho2(d2: FloatArray, Ev: FloatArray, vv: float, rho_hi: float) -> float:
    """ρ² minimising f(ρ) = Σ ‖e − w v‖² − Σ ‖e‖² = Σ (vv w² − 2 w e·v), w = exp(−ρ² d²)."""

    def f(rho: float) -> float:
        w = np.exp(-(rho * rho) * d2)
        return float(vv * (w @ w) - 2.0 * (w @ Ev))

    grid = np.linspace(0.0, rho_hi, 16)
    W = np.exp(-np.outer(grid * grid, d2))
    vals = vv * np.einsum("gi,gi->g", W, W) - 2.0 * (W @ Ev)
    k = int(np.argmin(vals))
    lo = grid[max(k - 1, 0)]
    hi = grid[min(k + 1, len(grid) - 1)]
    a = hi - _GOLDEN * (hi - lo)
    b = lo + _GOLDEN * (hi - lo)
    fa, fb = f(a), f(b)
    for _ in range(12):
        if fa < fb:
            hi, b, fb = b, a, fa
            a = hi - _GOLDEN * (hi - lo)
            fa = f(a)
        else:
            lo, a, fa = a, b, fb
            b = lo + _GOLDEN * (hi - lo)
            fb = f(b)
    best = min(((float(vals[k]), grid[k]), (fa, a), (fb, b)))[1]
    return float(best * best)
