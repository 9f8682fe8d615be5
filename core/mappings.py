"""The mapping a site applies, built from the two object sets and rebuilt as objects move.

:class:`MappingHolder` owns the site's current :class:`telemap.mapping.Mapping`. It is built the
first time both object sets are known, and updated from every newer valid set: an invalid
set is refused with its reason (counted, and returned to the caller for the log) and the
previous mapping is kept. The locally linear and direct mappings update in microseconds,
inside the loop. The diffeomorphic one must be learnt (tens of ms), so it is always learnt
on a worker thread and swapped in when ready: the loop keeps the previous one meanwhile,
and before the first one is ready the site waits (holds) as it does for a missing peer.
"""

from __future__ import annotations

import threading
from collections.abc import Callable

import numpy as np
import numpy.typing as npt

from telemap.errors import ConfigError
from telemap.mapping import (
    DiffeomorphicMapping,
    DirectMapping,
    LocallyLinearMapping,
    Mapping,
    MappingError,
)

MAPPINGS = ("locally-linear", "diffeomorphic", "direct")

FloatArray = npt.NDArray[np.float64]


def build_mapping(
    kind: str,
    X: FloatArray,
    Y: FloatArray,
    *,
    threshold_m: float = 0.05,
    neighbors: int | None = None,
) -> Mapping:
    """Build the mapping ``kind`` from local objects X (N,3) and remote objects Y (N,3) [m].

    Raises:
        MappingError: The object sets do not give a valid mapping of that kind.
        ConfigError: Unknown kind.
    """
    if kind == "locally-linear":
        return LocallyLinearMapping(X, Y, threshold=threshold_m, neighbors=neighbors)
    if kind == "diffeomorphic":
        return DiffeomorphicMapping(X, Y)
    if kind == "direct":
        return DirectMapping()
    raise ConfigError(f"unknown mapping {kind!r}; choose one of {', '.join(MAPPINGS)}")


class MappingHolder:
    """The site's current mapping and the object sets it was built from.

    Args:
        kind: One of :data:`MAPPINGS`.
        threshold_m: Centre-switch threshold of the locally linear mapping [m].
        on_event: Called with a text line for every refusal or rebuild (for the log).
    """

    def __init__(
        self,
        kind: str,
        *,
        threshold_m: float = 0.05,
        neighbors: int | None = None,
        on_event: Callable[[str], None] | None = None,
    ) -> None:
        if kind not in MAPPINGS:
            raise ConfigError(f"unknown mapping {kind!r}; choose one of {', '.join(MAPPINGS)}")
        self.kind = kind
        self.threshold_m = threshold_m
        self.neighbors = neighbors
        self.mapping: Mapping | None = None
        self.local_objects: FloatArray | None = None
        self.remote_objects: FloatArray | None = None
        self.refused = 0
        self.rebuilds = 0
        self.last_refusal: str | None = None
        self._on_event = on_event or (lambda _text: None)
        self._worker: threading.Thread | None = None
        self._pending: Mapping | None = None
        self._lock = threading.Lock()
        self._pending_sets: tuple[FloatArray, FloatArray] | None = None
        if kind == "direct":  # needs no objects: it copies the relative motion
            self.mapping = DirectMapping()

    @property
    def ready(self) -> bool:
        """Whether a mapping exists (both object sets were known and valid once)."""
        self._swap_pending()
        return self.mapping is not None

    def set_objects(
        self, local: FloatArray | None = None, remote: FloatArray | None = None
    ) -> bool:
        """Offer newer object positions; returns True when the mapping now uses them.

        An invalid set is refused: :attr:`refused` grows, the reason goes to the event
        callback, and the previous mapping and sets stay in place.
        """
        self._swap_pending()
        X = self.local_objects if local is None else np.array(local, dtype=float)
        Y = self.remote_objects if remote is None else np.array(remote, dtype=float)
        if X is None or Y is None:
            if local is not None:
                self.local_objects = X
            if remote is not None:
                self.remote_objects = Y
            return False
        if (
            self.local_objects is not None
            and self.remote_objects is not None
            and np.array_equal(X, self.local_objects)
            and np.array_equal(Y, self.remote_objects)
            and self.mapping is not None
        ):
            return True
        if self.kind == "diffeomorphic":
            # Learning takes tens of milliseconds: never inside the control loop.
            self._learn_in_background(X, Y)
            return False
        try:
            if self.kind == "direct":
                pass
            elif self.mapping is None:
                self.mapping = build_mapping(
                    self.kind, X, Y, threshold_m=self.threshold_m, neighbors=self.neighbors
                )
                self._on_event(f"mapping {self.kind} built from {len(X)} objects")
            else:
                self.mapping.update(X=X, Y=Y)
        except MappingError as exc:
            self.refuse(str(exc))
            return False
        self.local_objects, self.remote_objects = X, Y
        self.rebuilds += 1
        return True

    def refuse(self, reason: str) -> None:
        """Count a refused object set and log its reason (once per distinct reason)."""
        self.refused += 1
        if reason != self.last_refusal:
            self._on_event(f"object set refused, previous mapping kept: {reason}")
        self.last_refusal = reason

    def _learn_in_background(self, X: FloatArray, Y: FloatArray) -> None:
        if self._worker is not None and self._worker.is_alive():
            return  # one learning at a time; the next newer set will start the next one

        def learn() -> None:
            try:
                m = build_mapping(self.kind, X, Y)
            except MappingError as exc:
                self.refuse(str(exc))
                return
            with self._lock:
                self._pending = m
                self._pending_sets = (X, Y)

        self._worker = threading.Thread(target=learn, name="mapping-learn", daemon=True)
        self._worker.start()

    def _swap_pending(self) -> None:
        if self._pending is None:
            return
        with self._lock:
            first = self.mapping is None
            self.mapping, self._pending = self._pending, None
            if self._pending_sets is not None:
                self.local_objects, self.remote_objects = self._pending_sets
        self.rebuilds += 1
        if first:
            m = self.mapping
            learnt = getattr(m, "learning_time_s", float("nan")) * 1e3
            self._on_event(f"mapping {self.kind} learnt in {learnt:.0f} ms (in the background)")
