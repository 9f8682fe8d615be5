"""The free-space operator (task ``free-space``): one reach, then the hand lets go.

The delay-stability case of issue 13. The hand holds the local TCP with the virtual
operator's hand impedance (:func:`telemap.robot.operator_hand.hand_wrench`) and moves it
from where it starts over ``task.goal`` (at the hover height) along one minimum-jerk
reach, timed as the virtual operator times its moves. At the end of the reach it lets go
of the handle: from then on its wrench is zero, and the two arms are left to the coupling
alone (the remote still lags by the delay, so the coupling's springs are stretched when
the hand opens). What the arms do after that is the channel's: a stable coupling comes to
rest, an unstable one oscillates with nobody to damp it.

Same interface as :class:`telemap.robot.operator.VirtualOperator` (``step``, ``phase``,
``steps``, ``observe_remote``); the gripper stays open and it never clutches.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from telemap.robot.min_jerk import min_jerk
from telemap.robot.operator import OperatorAction
from telemap.robot.operator_hand import HandParameters, hand_wrench
from telemap.robot.operator_plan import movement_duration, reaction_time
from telemap.robot.scenario import Scenario
from telemap.robot.types import CartesianState

__all__ = ["FreeSpaceOperator"]

FloatArray = NDArray[np.float64]
_PHASES = ("reach", "let-go")


class FreeSpaceOperator:
    """One reach over ``scenario.task.goal``, then a zero wrench (see the module docstring).

    Args:
        scenario: The scenario; uses ``scenario.local`` and ``scenario.task.goal``.
        seed: Seed of the reaction time and the reach's duration.
        hand: The operator's parameters.
        start_s: Simulated time at which the operator starts [s].
    """

    def __init__(
        self,
        scenario: Scenario,
        *,
        seed: int = 0,
        hand: HandParameters | None = None,
        start_s: float = 0.0,
    ) -> None:
        self.hand = hand if hand is not None else HandParameters()
        rng = np.random.default_rng(seed)
        goal = scenario.local.object(scenario.task.goal).position_m
        self._goal = np.array(goal, dtype=float) + np.array([0.0, 0.0, self.hand.hover_m])
        self._t0 = float(start_s) + reaction_time(self.hand, rng)
        self._rng = rng
        self._T = 0.0
        self._p0: FloatArray | None = None
        self._R_ref: FloatArray | None = None
        self._plan_p = np.zeros(3)
        self._plan_v = np.zeros(3)
        self._released = False
        self.release_s: float | None = None
        """Simulated time the hand let go [s], once it has."""

    @property
    def phase(self) -> str:
        """``reach`` until the hand lets go, then ``let-go``."""
        return _PHASES[self._released]

    @property
    def steps(self) -> tuple[str, ...]:
        """The plan's phases in order."""
        return _PHASES

    def observe_remote(self, *_: object, **__: object) -> None:
        """Not used: the reach aims at the local cup."""

    def observe_remote_ee(self, *_: object, **__: object) -> None:
        """Not used: the reach settles on its own arm, whatever the mapping."""

    def step(self, time_s: float, ee: CartesianState) -> OperatorAction:
        """The hand's action on the local TCP at ``time_s`` [s]."""
        if self._p0 is None:
            self._p0 = ee.position_m.copy()
            self._R_ref = ee.rotation.copy()
            self._plan_p[:] = self._p0
            dist = float(np.linalg.norm(self._goal - self._p0))
            self._T = movement_duration(self.hand, self._rng, dist, 0.0)
        if not self._released:
            tau = (time_s - self._t0) / self._T
            s, ds = min_jerk(tau)
            d = self._goal - self._p0  # p0 + s d and its rate, in place (as the operator's)
            np.multiply(d, s, out=self._plan_p)
            self._plan_p += self._p0
            np.multiply(d, ds / self._T if 0.0 <= tau <= 1.0 else 0.0, out=self._plan_v)
            if tau >= 1.0:
                self._released = True
                self.release_s = time_s
        if self._released:
            wrench = np.zeros(6)
        else:
            R_ref = self._R_ref if self._R_ref is not None else ee.rotation
            wrench = hand_wrench(self.hand, self._plan_p, self._plan_v, 0.0, 0.0, R_ref, ee)
        return OperatorAction.build(
            wrench=wrench,
            gripper_closed=False,
            clutch_request=False,
            phase=self.phase,
            done=self._released,
            plan_position_m=self._plan_p.copy(),
        )
