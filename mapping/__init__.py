"""Workspace mappings between the local and the remote workspace (pure numpy, no I/O).

- :class:`LocallyLinearMapping`: the paper's Algorithm 1 (piecewise linear, exact at the
  objects, cached charts, rebuilt in microseconds when objects move).
- :class:`DiffeomorphicMapping`: the baseline of Perrin & Schlehuber-Caissier 2016.
- :class:`DirectMapping`: y = x + offset with clutching.

All implement :class:`Mapping`; every error is a :class:`MappingError`.
"""

from telemap.mapping.base import Chart, Mapping
from telemap.mapping.diffeomorphic import DiffeomorphicMapping
from telemap.mapping.direct import DirectMapping
from telemap.mapping.errors import MappingError
from telemap.mapping.locally_linear import LocallyLinearMapping

__all__ = [
    "Chart",
    "DiffeomorphicMapping",
    "DirectMapping",
    "LocallyLinearMapping",
    "Mapping",
    "MappingError",
]
