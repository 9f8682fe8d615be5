"""Certificates of valid charts: how far each object may move before a chart must be checked.

A chart checked exactly gets a *certificate* (:func:`safe_radius2`): while the local
objects and the remote centre and axis objects stay put, every other remote object may
move within its safe radius of where it was without any sector width reaching a refused
value, so a later rebuild whose moves stay within the radii accepts the chart without
recomputing it (:func:`certified`); a move beyond, or of the centre or axis, falls back to
the exact check.
"""

from __future__ import annotations

import math

from telemap.mapping._projection import (
    AXIS_TOL,
    P3,
    PI,
    TWO_PI,
    WIDTH_HI,
    WIDTH_LO,
    WIDTH_MID_HI,
    WIDTH_MID_LO,
    Frame,
    Key,
    Sectors,
    Side,
)

Certificate = tuple[Side, list[P3], Frame, list[float], Sectors, list[int], dict[int, float]]
"""Proof that a chart found valid stays valid (see :func:`safe_radius2`): the local side and
remote objects it was checked with, the remote frame and angles then, the local sectors and
the other objects, and a memo of their squared safe radii [m²]."""


def certificate(sx: Side, sy: Side, rest: list[int], key: Key) -> Certificate:
    """The certificate of a chart just found valid (its safe radii come on demand)."""
    frame, th = sy.cache[key]  # type: ignore[misc]  # just found valid
    return sx, sy.objects, frame, th, sx.sectors[key], rest, {}


def safe_radius2(cert: Certificate, n1: int, obj: int) -> float:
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
    alpha = PI
    for j in (i, (i + 1) % m):
        k, _, wide = sectors[j]
        w = th[k] - th[sectors[j - 1][0]]
        if w < 0.0:
            w += TWO_PI
        if wide:
            margin = min(w - WIDTH_MID_HI, WIDTH_HI - w)
        else:
            margin = min(w - WIDTH_LO, WIDTH_MID_LO - w)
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


def certified(cert: Certificate, sx: Side, P: list[P3], n1: int, n2: int) -> bool:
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
                r2 = safe_radius2(cert, n1, k)
                radii[k] = r2  # idempotent: concurrent snapshots may share the memo
            d0 = p[0] - q[0]
            d1 = p[1] - q[1]
            d2 = p[2] - q[2]
            if not d0 * d0 + d1 * d1 + d2 * d2 < r2:
                return False
    return True
