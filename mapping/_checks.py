"""The checks of a chart (conventions 2 and 4): the fast decision, and the wording of a refusal.

:func:`distortion` is the check of every rebuild: one pass over the remote angles against
the memoized local sectors; each remote width (mod 2π) must lie on the same side of π as
the local one and away from 0, π and 2π, and the remote widths must add up to 2π rather
than 4π, 6π, …, which is the same cyclic order on both sides. It gives the same decisions
as :func:`evaluate` and bit for bit the same ρ, without building any message;
:func:`evaluate` is the reference path that also says *why* a chart is refused, and runs
only when some centre has no valid chart, to word the error (:func:`best_axis`).
"""

from __future__ import annotations

from telemap.mapping._projection import (
    INF,
    PI,
    TWO_PI,
    WIDTH_HI,
    WIDTH_LO,
    WIDTH_MID_HI,
    WIDTH_MID_LO,
    WINDING_MAX,
    Key,
    Projection,
    Side,
    project_axis,
    reproject_axis,
)
from telemap.mapping.errors import MappingError

MAX_REASONS = 6
"""How many refused axes an error lists."""
Axis = tuple[int, list[int], Key]
"""A candidate chart of a centre: axis object n2, the other objects, memo key."""
Best = tuple[float, int, Projection, Projection, list[int]]
"""ρ, n2, local and remote projection, the other objects."""


def search_best(sx: Side, sy: Side, n1: int, axes: list[Axis]) -> tuple[float, Axis] | None:
    """(ρ, axis) of the valid axis with the smallest ρ (the first on ties), or None."""
    best_rho = INF
    best: Axis | None = None
    for axis in axes:
        rho = distortion(sx, sy, n1, *axis)
        if rho < best_rho:
            best_rho, best = rho, axis
    return None if best is None else (best_rho, best)


def distortion(sx: Side, sy: Side, n1: int, n2: int, rest: list[int], key: Key) -> float:
    """ρ of the chart (n1, n2) if it is valid (conventions 2 and 4), else inf.

    The fast check of every rebuild: the same decisions and bit for bit the same ρ as
    :func:`evaluate`, without the reasons. The local sectors are memoized; the remote
    angles are visited once, in local order: the remote width of each sector must be
    non-degenerate and on the same side of π as the local one, and the remote widths must
    add up to 2π rather than a multiple of it (every width being positive, that is the same
    cyclic order on both sides).
    """
    sectors = sx.sectors.get(key)
    if sectors is None:
        sectors = sx.local_sectors(n1, n2, rest, key)
    if not sectors:
        return INF
    rem = sy.cache.get(key)
    if rem is None:  # Side.project, inlined: this is the hot path of a rebuild
        prev_side = sy.previous
        old = None if prev_side is None else prev_side.cache.get(key)
        changed = sy.changed
        if type(old) is tuple and n1 not in changed and n2 not in changed:
            rem = reproject_axis(sy.objects, n1, n2, old, rest, changed)
        else:
            rem = project_axis(sy.objects, n1, n2, rest)
        sy.cache[key] = rem
    if type(rem) is not tuple:
        return INF
    th = rem[1]
    prev = th[sectors[-1][0]]
    rho = 0.0
    total = 0.0
    for k, wl, wide in sectors:
        t = th[k]
        w = t - prev  # the remote width mod 2π, as ``(t - prev) % 2π`` (|t − prev| <= 2π)
        if w < 0.0:
            w += TWO_PI
        if wide:
            if not WIDTH_MID_HI < w < WIDTH_HI:
                return INF
        elif not WIDTH_LO < w < WIDTH_MID_LO:
            return INF
        rho += wl / w if wl > w else w / wl  # exp(|ln(Δθ/Δϑ)|)
        total += w
        prev = t
    return rho if total < WINDING_MAX else INF


def evaluate(sx: Side, sy: Side, n1: int, n2: int, rest: list[int]) -> Best | str:
    """Check the chart (n1, n2): the chart data if valid, else the reason (convention 2).

    The reference path, used to word errors: :func:`distortion` decides the same faster.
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
                w = (th[srt[i]] - th[srt[i - 1]]) % TWO_PI
                if not (WIDTH_LO < w < WIDTH_MID_LO or WIDTH_MID_HI < w < WIDTH_HI):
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
    prev_l = thL[last] - TWO_PI
    prev_r = thR[last]
    prev_k = last
    for k in order:  # sector [θ_prev, θ_k) in local angular order
        tl = thL[k]
        tr = thR[k]
        wl = tl - prev_l
        wr = (tr - prev_r) % TWO_PI
        if not (
            (WIDTH_LO < wl < WIDTH_MID_LO or WIDTH_MID_HI < wl < WIDTH_HI)
            and (WIDTH_LO < wr < WIDTH_MID_LO or WIDTH_MID_HI < wr < WIDTH_HI)
            and (wl > PI) == (wr > PI)
        ):
            return sector_reason(n1, n2, rest[prev_k], rest[k], wl, wr)
        rho += wl / wr if wl > wr else wr / wl  # exp(|ln(Δθ/Δϑ)|)
        prev_l = tl
        prev_r = tr
        prev_k = k
    return rho, n2, loc, rem, rest


def sector_reason(n1: int, n2: int, c: int, d: int, wl: float, wr: float) -> str:
    """Why the sector [θ_c, θ_d) of chart (n1, n2) is refused."""
    between = f"the sector between objects {c} and {d} around axis {n1}→{n2}"
    for w, side in ((wl, "local"), (wr, "remote")):
        if not (WIDTH_LO < w < WIDTH_MID_LO or WIDTH_MID_HI < w < WIDTH_HI):
            return (
                f"{between} is degenerate in the {side} workspace (width {w:.4g} rad; "
                f"objects coplanar with the axis or aligned)"
            )
    return (
        f"{between} is {wl:.4g} rad wide locally but {wr:.4g} rad remotely (one wider "
        f"than π, the other not: its map would fold space)"
    )


def best_axis(
    sx: Side, sy: Side, n1: int, members: list[int], *, first: bool, prefer: int | None = None
) -> Best:
    """The valid axis of centre n1 with the smallest ρ (or, with ``first``, any valid one,
    trying ``prefer`` first), by the reference path :func:`evaluate`.

    Raises:
        MappingError: No axis of n1 gives a valid chart; every axis's reason is listed.
    """
    best: Best | None = None
    reasons = []
    axes = members
    if first and prefer is not None and prefer in members:
        axes = [prefer] + [k for k in members if k != prefer]
    for n2 in axes:
        rest = [k for k in members if k != n2]
        res = evaluate(sx, sy, n1, n2, rest)
        if isinstance(res, str):
            reasons.append(res)
            continue
        if first:
            return res
        if best is None or res[0] < best[0]:
            best = res
    if best is None:
        more = len(reasons) - MAX_REASONS
        text = "; ".join(reasons[:MAX_REASONS]) + (f"; and {more} more axes" if more > 0 else "")
        raise MappingError(f"no valid chart around object {n1}: {text}")
    return best
