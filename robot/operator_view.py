"""What the virtual operator does with the delayed remote view (the direct mapping).

With ``Aim.REMOTE_VIEW`` the operator (:class:`telemap.robot.operator.VirtualOperator`,
whose base this is) sees the remote workspace as the local site receives it: the remote
objects and the direct offset (:meth:`RemoteView.observe_remote`) and the remote end
effector, delayed by the link (:meth:`RemoteView.observe_remote_ee`). Here it

- settles on that view: a move is done when the seen TCP (remote end effector − offset)
  is at the aim, else it waits a reaction time, looks and corrects (move → wait → look →
  correct; :meth:`RemoteView._view_arrived`);
- knows where it is comfortable: in the workspace box, the radius band around the base
  and the local task's horizontal extent grown by ``comfort_margin_m``;
- clutches when an aim lies outside that: it pulls back with the coupling released so
  that the aim comes within reach after re-engaging (:meth:`RemoteView._begin_clutch`).

The state it uses is the operator's own (set in its constructor); these methods were the
operator's and are kept apart only as one concept of it.
"""

from __future__ import annotations

import enum
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from telemap.robot.errors import RobotError
from telemap.robot.operator_plan import movement_duration, reaction_time

if TYPE_CHECKING:
    from telemap.robot.operator_hand import HandParameters
    from telemap.robot.operator_plan import Step
    from telemap.robot.types import CartesianState

__all__ = ["Aim", "RemoteView"]

FloatArray = NDArray[np.float64]
_CLUTCH_SLACK_M = 0.1  # pull back this much further than needed


class Aim(enum.Enum):
    """What the operator aims at, as the mapping of the sites makes it see the task.

    LOCAL_OBJECTS: the local objects; the mapping brings the remote arm to the remote ones
        (the object-adaptive mappings).
    REMOTE_VIEW: the remote objects seen through the direct offset (``remote − offset``),
        clutching when that lies out of comfortable reach (the direct mapping).
    """

    LOCAL_OBJECTS = "local-objects"
    REMOTE_VIEW = "remote-view"


class RemoteView:
    """The operator's remote-view half (see the module docstring); a base of the operator."""

    hand: HandParameters
    _rng: np.random.Generator
    _remote: dict[str, FloatArray]
    _offset: FloatArray
    _base: FloatArray
    _box_lo: FloatArray
    _box_hi: FloatArray
    _task_lo: FloatArray
    _task_hi: FloatArray
    _steps: list[Step]
    _i: int
    _p0: FloatArray
    _goal: FloatArray
    _yaw0: float
    _yaw_goal: float
    _T: float
    _delay: float
    _step_t0: float | None
    _clutch: bool
    _clutches: int
    _clutch_from: FloatArray
    _view_y: FloatArray
    _view_v: FloatArray
    _view_seen: bool
    _aim_p: FloatArray
    _view_t0: float | None
    _look_s: float | None
    _corrections: int

    aim: Aim

    if TYPE_CHECKING:  # the operator's own

        def _target_of(self, step: Step) -> FloatArray: ...

    # -- information from the remote side (direct mapping) -------------------------------
    def observe_remote(
        self,
        object_ids: tuple[str, ...] | list[str],
        positions_m: FloatArray,
        offset_m: FloatArray | None = None,
    ) -> None:
        """Tell the operator where the remote objects are and the current direct offset.

        Args:
            object_ids: Ids of the rows of ``positions_m``.
            positions_m: Remote object positions (N,3) [m] (remote workspace frame).
            offset_m: Current direct-mapping offset y − x [m] (3,), if known.
        """
        pos = np.asarray(positions_m, dtype=float)
        if pos.shape != (len(object_ids), 3) or not np.isfinite(pos).all():
            raise RobotError(
                f"observe_remote: positions must be ({len(object_ids)},3) finite, got {pos.shape}"
            )
        for oid, p in zip(object_ids, pos, strict=True):
            self._remote[oid] = p.copy()
        if offset_m is not None:
            off = np.asarray(offset_m, dtype=float)
            if off.shape != (3,) or not np.isfinite(off).all():
                raise RobotError(f"observe_remote: offset_m must be 3 finite numbers: {off}")
            self._offset = off.copy()

    def observe_remote_ee(self, position_m: ArrayLike, linear_velocity_m_s: ArrayLike) -> None:
        """Tell the operator the remote end effector as the local site received it.

        Called every tick with the newest received state (delayed by the link): with
        ``Aim.REMOTE_VIEW`` the operator settles and corrects on it (module docstring);
        before the first call it settles on its own arm.

        Args:
            position_m: Remote end-effector position y [m] (3,) (remote workspace frame).
            linear_velocity_m_s: Its velocity [m/s] (3,).
        """
        self._view_y[:] = position_m
        self._view_v[:] = linear_velocity_m_s
        self._view_seen = True

    def _comfortable(self, p: FloatArray) -> bool:
        """In the box, the radius band around the base and the grown task extent."""
        lo, hi = self.hand.comfort_radius_m
        r = float(np.linalg.norm(p[:2] - self._base[:2]))
        inside = bool(((p >= self._box_lo) & (p <= self._box_hi)).all())
        task = bool(((p[:2] >= self._task_lo) & (p[:2] <= self._task_hi)).all())
        return inside and task and lo <= r <= hi

    def _sees_remote(self) -> bool:
        """True if it settles on the delayed remote view (direct mapping, view received)."""
        return self.aim is Aim.REMOTE_VIEW and self._view_seen

    def _view_arrived(self, time_s: float, step: Step) -> bool:
        """Move → wait → look → correct, on the delayed view; True when the move is done.

        The seen TCP v = y_recv − offset must be within ``view_tolerance_m`` of the aim
        (before a grip: ``settle_tolerance_m``, and seen still). If not, a reaction time
        after the plan ended (or after the last look) the hand looks; if the view has
        stopped short it moves its plan by a − v (a new minimum-jerk move), else it waits
        and looks again. It gives up after ``settle_timeout_s`` of looking. The aim is
        where the object is seen now (a moving remote object is followed).
        """
        hand = self.hand
        self._aim_p[:] = np.clip(self._target_of(step), self._box_lo, self._box_hi)
        nxt = self._i + 1
        tight = nxt < len(self._steps) and self._steps[nxt].kind == "settle"
        err = self._aim_p - (self._view_y - self._offset)
        dist = float(np.linalg.norm(err))
        still = float(np.linalg.norm(self._view_v)) < hand.view_still_mps
        if dist < (hand.settle_tolerance_m if tight else hand.view_tolerance_m) and (
            still or not tight
        ):
            return True
        if self._view_t0 is None:
            self._view_t0 = time_s
        if time_s - self._view_t0 > hand.settle_timeout_s:
            return True
        if self._look_s is None:
            self._look_s = time_s + reaction_time(hand, self._rng)
        if time_s < self._look_s:
            return False
        self._look_s = None  # looked; next look a reaction time later unless corrected
        if still and self._corrections < hand.max_corrections:
            self._corrections += 1
            self._p0 = self._goal.copy()
            self._goal = np.clip(self._goal + err, self._box_lo, self._box_hi)
            self._yaw0 = self._yaw_goal
            self._delay = 0.0  # it already waited, looking
            moved = float(np.linalg.norm(self._goal - self._p0))
            self._T = movement_duration(hand, self._rng, moved, 0.0)
            self._step_t0 = time_s
        return False

    def _nearest_comfortable(self, p: FloatArray) -> FloatArray:
        """The comfortable point nearest to ``p`` (task extent, radius band, box)."""
        lo, hi = self.hand.comfort_radius_m
        q = np.clip(p, self._box_lo, self._box_hi)
        q[:2] = np.clip(q[:2], self._task_lo, self._task_hi)
        d = q[:2] - self._base[:2]
        r = float(np.linalg.norm(d))
        if r > 1e-9 and not lo <= r <= hi:
            q[:2] = self._base[:2] + d * (min(max(r, lo), hi) / r)
        return np.asarray(np.clip(q, self._box_lo, self._box_hi))

    def _begin_clutch(self, goal: FloatArray, ee: CartesianState) -> FloatArray:
        """Start a clutch at the comfortable point nearest ``goal``; return where to pull back.

        While clutched the remote holds y_hold = x_c + offset (x_c: the TCP now). After
        re-engaging at x_new the offset is y_hold − x_new, which moves the local image of
        the goal by x_new − x_c. Pulling the hand back by the remaining distance,
        x_new = x_c − (goal − x_c) − slack (kept comfortable), brings the goal within reach
        with some room to spare, or at least closer for the next cycle.
        """
        x_c = ee.position_m.copy()
        rest = goal - x_c
        n = float(np.linalg.norm(rest))
        slack = _CLUTCH_SLACK_M * rest / n if n > 1e-9 else np.zeros(3)
        x_new = self._nearest_comfortable(x_c - rest - slack)
        self._clutch = True
        self._clutches += 1
        self._clutch_from = x_c
        return x_new
