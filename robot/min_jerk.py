"""The minimum-jerk profile (Flash & Hogan 1985): the operator's reaching movements and the
sites' engagement ramps both follow it.

    s(τ) = 10τ³ − 15τ⁴ + 6τ⁵,    ds/dτ = 30τ² (1 − τ)²,    τ ∈ [0, 1]

s rises from 0 to 1 with zero velocity and acceleration at both ends. Plain Python floats
(no numpy): it runs in the 1 kHz loop and imports nothing.
"""

from __future__ import annotations

__all__ = ["min_jerk"]


def min_jerk(tau: float) -> tuple[float, float]:
    """s(τ) and ds/dτ of the minimum-jerk profile, τ clipped to [0, 1].

    Args:
        tau: Normalised time, elapsed / duration [-].

    Returns:
        (s [-] in [0, 1], ds/dτ [-]); divide ds/dτ by the duration for a rate [1/s].
    """
    t = min(1.0, max(0.0, tau))
    t2 = t * t
    return t2 * t * (10.0 - 15.0 * t + 6.0 * t2), 30.0 * t2 * (1.0 - t) * (1.0 - t)
