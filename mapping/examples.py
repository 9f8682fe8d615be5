"""Object sets for figures, benchmarks and tests (the paper gives no coordinates).

:func:`paper_objects` is a five-object setup in the spirit of the paper's simulation
(Fig. 3, Table 1): five cups on shelves of different heights in front of a Panda robot
(world frame at the robot base, z up), each 6–8 cm elsewhere in the remote workspace. The
remote set was chosen so that every sector map of the locally linear mapping stretches
space by at most 1.31 (largest singular value of β α⁻¹).
:func:`random_objects` draws the random configurations of the ``neighbors`` experiment.
"""

from __future__ import annotations

import numpy as np

from telemap.mapping.base import FloatArray
from telemap.mapping.errors import MappingError


def paper_objects() -> tuple[FloatArray, FloatArray]:
    """Five corresponding objects (X local, Y remote), each (5,3) [m]."""
    X = np.array(
        [
            [0.45, -0.25, 0.10],
            [0.60, -0.05, 0.18],
            [0.40, 0.10, 0.25],
            [0.55, 0.28, 0.12],
            [0.70, 0.15, 0.30],
        ]
    )
    Y = np.array(
        [
            [0.49, -0.18, 0.08],
            [0.58, 0.02, 0.16],
            [0.38, 0.04, 0.27],
            [0.58, 0.27, 0.17],
            [0.65, 0.20, 0.27],
        ]
    )
    return X, Y


def random_objects(
    n: int, rng: np.random.Generator, noise_m: float, extent_m: float = 0.6
) -> tuple[FloatArray, FloatArray]:
    """A random configuration: n local objects uniform in a cube of side ``extent_m`` [m]
    (centred 0.5 m in front of the robot, 0.2 m up) and remote = local + N(0, noise_m²) per
    coordinate [m]."""
    if n < 1 or not (noise_m >= 0.0) or not (extent_m > 0.0):
        raise MappingError(
            f"random_objects needs n >= 1, noise_m >= 0, extent_m > 0; got {n}, {noise_m}, "
            f"{extent_m}"
        )
    X = np.array([0.5, 0.0, 0.2]) + rng.uniform(-extent_m / 2, extent_m / 2, (n, 3))
    Y = X + rng.normal(0.0, noise_m, (n, 3))
    return X, Y
