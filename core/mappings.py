"""The mapping a site applies, built from the two object sets and rebuilt as objects move.

:class:`MappingHolder` owns the site's current :class:`telemap.mapping.Mapping`. It is built the
first time both object sets are known, and updated from every newer valid set: an invalid
set is refused with its reason (counted, and returned to the caller for the log) and the
previous mapping is kept. The locally linear and direct mappings update in microseconds,
inside the loop. The diffeomorphic one must be learnt (tens of ms), so it is always learnt
on a worker thread: the loop keeps the previous one meanwhile, and before the first one is
ready the site waits (holds) as it does for a missing peer.

When it is swapped in depends on the clock. In real time, at the first tick after the
worker is done. On the lockstep clock (``tick`` given), at a tick decided in ticks: a
learning started at tick *k* is swapped in at tick *k* + :data:`LOCKSTEP_LEARN_S` × rate,
the loop waiting for the worker there if it is not done yet, and a newer set offered before
that tick waits for the next learning, as in real time. Swapping when the thread happened
to finish made a lockstep trial with the diffeomorphic mapping differ between two runs.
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
LOCKSTEP_LEARN_S = 0.1
"""On the lockstep clock, the time [s of ticks] a diffeomorphic learning takes: about what
it takes on this project's 2-core VM (80 ms for five objects, benchmarks/bench_mapping.py)."""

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
        tick: The lockstep clock's tick count (None in real time), and ``learn_ticks``
            the ticks a learning takes on it (see the module docstring).
    """

    def __init__(
        self,
        kind: str,
        *,
        threshold_m: float = 0.05,
        neighbors: int | None = None,
        on_event: Callable[[str], None] | None = None,
        tick: Callable[[], int] | None = None,
        learn_ticks: int = 100,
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
        self._refusal: str | None = None  # a learning's MappingError, lockstep: told at _due
        self._tick = tick
        self._learn_ticks = max(1, int(learn_ticks))
        self._due: int | None = None  # lockstep: the tick the running learning swaps in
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
        lockstep = self._tick is not None
        if self._due is not None or (
            not lockstep and self._worker is not None and self._worker.is_alive()
        ):
            return  # one learning at a time; the next newer set will start the next one

        def learn() -> None:
            try:
                m = build_mapping(self.kind, X, Y)
            except MappingError as exc:
                if lockstep:
                    self._refusal = str(exc)  # told at the tick it is due, by the loop
                else:
                    self.refuse(str(exc))
                return
            with self._lock:
                self._pending = m
                self._pending_sets = (X, Y)

        if self._tick is not None:
            self._due = self._tick() + self._learn_ticks
        self._worker = threading.Thread(target=learn, name="mapping-learn", daemon=True)
        self._worker.start()

    def _swap_pending(self) -> None:
        if self._tick is not None:
            if self._due is None or self._tick() < self._due:
                return
            self._due = None
            if self._worker is not None:
                self._worker.join()  # lockstep: the learning is due now, however long it takes
            if self._refusal is not None:
                reason, self._refusal = self._refusal, None
                self.refuse(reason)
        if self._pending is None:
            return
        with self._lock:
            first = self.mapping is None
            self.mapping, self._pending = self._pending, None
            if self._pending_sets is not None:
                self.local_objects, self.remote_objects = self._pending_sets
        self.rebuilds += 1
        if first and self._tick is not None:  # no wall-clock figure in a lockstep result
            self._on_event(f"mapping {self.kind} learnt (in the background, due at this tick)")
        elif first:
            m = self.mapping
            learnt = getattr(m, "learning_time_s", float("nan")) * 1e3
            self._on_event(f"mapping {self.kind} learnt in {learnt:.0f} ms (in the background)")
