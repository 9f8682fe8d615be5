"""Workspace mappings between the local and the remote workspace (pure numpy, no I/O).

- :class:`LocallyLinearMapping`: the paper's Algorithm 1 (piecewise linear, exact at the
  objects, cached charts, rebuilt in microseconds when objects move).
- :class:`DiffeomorphicMapping`: the baseline of Perrin & Schlehuber-Caissier 2016.
- :class:`DirectMapping`: y = x + offset with clutching.

All implement :class:`Mapping`; every error is a :class:`MappingError`.
"""

from mapping.base import Chart, Mapping
from mapping.diffeomorphic import DiffeomorphicMapping
from mapping.direct import DirectMapping
from mapping.errors import MappingError
from mapping.locally_linear import LocallyLinearMapping

__all__ = [
    "Chart",
    "DiffeomorphicMapping",
    "DirectMapping",
    "LocallyLinearMapping",
    "Mapping",
    "MappingError",
]
