"""A headless virtual operator: a human hand guiding the local arm through a task.

The operator holds the local end effector with a *hand impedance* (a spring-damper, like a
human arm's stiffness) attached to a moving reference, the hand's intended motion:

    f_hand = K_h (p_plan(t) − x) + D_h (ṗ_plan(t) − ẋ),
    m_hand = K_hr log(R_plan(t) Rᵀ) + D_hr (ω_plan(t) − ω),

clipped to what a person comfortably exerts. The wrench is *applied to the local arm* (in
simulation: :meth:`telemap.robot.sim.MujocoBackend.apply_external_wrench`), it does not override
the arm's position, so the operator feels the coupling force of the teleoperation: when the
remote robot lags, the local arm resists and the hand falls behind its plan.

The plan is a sequence of reaching movements with minimum-jerk speed profiles
(s(τ) = 10τ³ − 15τ⁴ + 6τ⁵, Flash & Hogan 1985), durations growing with distance, each
preceded by a reaction time, with seeded variability of speed, reaction time and aim. The
gripper is closed only once the hand has settled at the grasp point and opened once settled
at the place point. Plans per task (``scenario.task.kind``), in the *local* workspace:

- pick-and-place: above the ball, down, close, up, over each via cup, over the goal cup,
  down, open, up;
- moving-balls: for each ball: above it, down, close, up, over the container, open;
- valves: for each valve: above it, down, close, turn the hand by ``angle_deg`` (plus 15°,
  into the valve's stop) about the vertical (an operator torque), open, up while turning
  back.

Where it aims and how it settles (:class:`Aim`, chosen by the caller from the site's
mapping):

- ``Aim.LOCAL_OBJECTS`` (the object-adaptive mappings bring the remote arm to the remote
  objects): it aims at the local objects and settles on its own arm — a move ends with its
  plan, a grip waits until the local arm is within ``settle_tolerance_m`` and still.
- ``Aim.REMOTE_VIEW`` (the direct mapping; a person watching the remote workspace through
  a delayed view, like video): it aims where the remote object is, a = y_obj − offset,
  from the remote object positions and the current direct offset it is given
  (:meth:`VirtualOperator.observe_remote`), and settles on what it sees: the remote end
  effector as the local site received it, delayed by the link
  (:meth:`VirtualOperator.observe_remote_ee`), mapped back, v = y_recv − offset. A move is
  done when |a − v| < ``view_tolerance_m`` (before a grip: ``settle_tolerance_m`` and the
  seen speed below ``view_still_mps``). Otherwise it waits a reaction time, looks, and if
  the view has stopped short, corrects: a new minimum-jerk move of its hand by a − v; then
  waits, looks and corrects again (move → wait → look → correct, at most
  ``max_corrections`` times, for at most ``settle_timeout_s``). Where a lies outside its
  comfortable reach (the radius band around the base and the local objects' horizontal
  extent grown by ``comfort_margin_m``) it *clutches*: it asks for the coupling to be
  released (``clutch_request``), moves its arm so that the target becomes comfortable, and
  lets go of the clutch request to re-engage.

The plans and the timing of their movements are made in :mod:`telemap.robot.operator_plan`,
the hand's parameters and wrench in :mod:`telemap.robot.operator_hand`, what it does with
the delayed remote view (direct mapping: seeing, settling, correcting, where it is
comfortable, clutching) in :mod:`telemap.robot.operator_view`; this module follows the
plan, tick by tick.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from telemap.robot.errors import RobotError
from telemap.robot.min_jerk import min_jerk
from telemap.robot.operator_hand import HandParameters, hand_wrench
from telemap.robot.operator_plan import Step, movement_duration, plan_steps, reaction_time
from telemap.robot.operator_view import Aim, RemoteView
from telemap.robot.scenario import Scenario
from telemap.robot.types import CartesianState

__all__ = ["Aim", "HandParameters", "OperatorAction", "VirtualOperator"]

FloatArray = NDArray[np.float64]
_MAX_CLUTCHES = 3  # per movement; then the hand just goes as far as the box allows


def _norm(v: FloatArray) -> float:
    """|v| for a float64 vector, as ``np.linalg.norm`` computes it (√(v·v)), without its
    dispatch (several µs, in the checks the plan makes every tick)."""
    return math.sqrt(v.dot(v))


@dataclass(frozen=True)
class OperatorAction:
    """What the operator does this tick.

    Attributes:
        wrench: Hand wrench on the local TCP [N, N m] (6,), workspace frame.
        gripper_closed: The gripper command.
        clutch_request: True while the operator wants the coupling released (direct mapping).
        phase: Human-readable phase, e.g. ``"reach:cup_gray"``, ``"grasp:ball"``, ``"done"``.
        done: The plan is finished.
        plan_position_m: Where the hand intends the TCP to be now [m] (3,).
    """

    wrench: FloatArray
    gripper_closed: bool
    clutch_request: bool
    phase: str
    done: bool
    plan_position_m: FloatArray = field(default_factory=lambda: np.zeros(3))

    @classmethod
    def build(
        cls,
        wrench: FloatArray,
        gripper_closed: bool,
        clutch_request: bool,
        phase: str,
        done: bool,
        plan_position_m: FloatArray,
    ) -> OperatorAction:
        """The constructor of the operators' 1 kHz ``step``: the same fields, without the
        frozen dataclass's per-field setattr (about half its cost)."""
        self = object.__new__(cls)
        self.__dict__.update(
            wrench=wrench, gripper_closed=gripper_closed, clutch_request=clutch_request,
            phase=phase, done=done, plan_position_m=plan_position_m,
        )  # fmt: skip
        return self


class VirtualOperator(RemoteView):
    """Scripted human operator for headless runs (see the module docstring).

    Args:
        scenario: The scenario; the plan uses ``scenario.local`` and ``scenario.task``.
        seed: Seed of the variability (reaction times, speeds, aim).
        aim: What the hand aims at (:class:`Aim`; the caller translates its mapping).
        hand: The operator's parameters.
        start_s: Simulated time at which the operator starts [s].
    """

    def __init__(
        self,
        scenario: Scenario,
        *,
        seed: int = 0,
        aim: Aim = Aim.LOCAL_OBJECTS,
        hand: HandParameters | None = None,
        start_s: float = 0.0,
    ) -> None:
        if not isinstance(aim, Aim):
            raise RobotError(
                f"VirtualOperator: aim {aim!r} is not an Aim; use one of "
                f"{', '.join(f'Aim.{a.name}' for a in Aim)}"
            )
        self.scenario = scenario
        self.aim = aim
        self.hand = hand if hand is not None else HandParameters()
        self._rng = np.random.default_rng(seed)
        ws = scenario.local
        self._local = {o.id: o.position_m.copy() for o in ws.objects}
        self._remote = {o.id: o.position_m.copy() for o in scenario.remote.objects}
        self._offset = np.zeros(3)
        self._base = ws.base.position_m.copy()
        margin = np.array([0.03, 0.03, 0.02])
        self._box_lo = ws.workspace_min_m + margin
        self._box_hi = ws.workspace_max_m - margin
        # comfortable reach (direct mapping): the local task's horizontal extent, grown
        objects_xy = np.array([o.position_m[:2] for o in ws.objects])
        self._task_lo = objects_xy.min(axis=0) - self.hand.comfort_margin_m
        self._task_hi = objects_xy.max(axis=0) + self.hand.comfort_margin_m
        self._steps = plan_steps(scenario, self.hand, self._rng)
        self._i = 0
        self._start_s = float(start_s)
        self._step_t0: float | None = None
        self._p0 = np.zeros(3)
        self._yaw0 = 0.0
        self._goal = np.zeros(3)
        self._yaw_goal = 0.0
        self._T = 0.0
        self._delay = 0.0
        self._plan_p = np.zeros(3)
        self._plan_v = np.zeros(3)
        self._plan_yaw = 0.0
        self._plan_yaw_rate = 0.0
        self._R_ref: FloatArray | None = None
        self._closed = False
        self._clutch = False
        self._clutches = 0
        self._clutch_from = np.zeros(3)
        self._partial = False
        self._initialised = False
        # the delayed remote view (direct mapping): what it sees and how it corrects
        self._view_y = np.zeros(3)
        self._view_v = np.zeros(3)
        self._view_seen = False
        self._aim_p = np.zeros(3)  # the aim it judges the view against [m]
        self._view_t0: float | None = None
        self._look_s: float | None = None
        self._corrections = 0

    @property
    def phase(self) -> str:
        """Current phase name."""
        return self._steps[self._i].phase if self._i < len(self._steps) else "done"

    @property
    def steps(self) -> tuple[str, ...]:
        """The plan's phases in order."""
        return tuple(s.phase for s in self._steps)

    # -- aiming --------------------------------------------------------------------------
    def _target_of(self, step: Step) -> FloatArray:
        """Where a move step aims, in the local workspace [m]."""
        aim_offset = step.offset_m if step.offset_m is not None else np.zeros(3)
        if self.aim is Aim.REMOTE_VIEW:
            base = self._remote[step.target_id] - self._offset
        else:
            base = self._local[step.target_id]
        return np.asarray(base + aim_offset)

    # -- the 1 kHz call ------------------------------------------------------------------
    def step(self, time_s: float, ee: CartesianState) -> OperatorAction:
        """Advance the plan to ``time_s`` [s] and return the hand's action on the local TCP."""
        if not self._initialised:
            self._plan_p[:] = ee.position_m
            self._R_ref = ee.rotation.copy()
            self._initialised = True
        while self._i < len(self._steps):
            if not self._advance(time_s, ee):
                break
        done = self._i >= len(self._steps)
        wrench = self._wrench(ee)
        return OperatorAction.build(
            wrench=wrench,
            gripper_closed=self._closed,
            clutch_request=self._clutch,
            phase="done" if done else self._steps[self._i].phase,
            done=done,
            plan_position_m=self._plan_p.copy(),
        )

    def _advance(self, time_s: float, ee: CartesianState) -> bool:
        """Run the current step; True if it finished (go on with the next one)."""
        if time_s < self._start_s:
            return False
        step = self._steps[self._i]
        if self._step_t0 is None:
            self._step_t0 = time_s
            self._view_t0 = self._look_s = None
            self._corrections = 0
            if step.kind == "move":
                goal = self._target_of(step)
                self._partial = False
                if (
                    self.aim is Aim.REMOTE_VIEW
                    and not self._comfortable(goal)
                    and self._clutches < _MAX_CLUTCHES
                ):
                    reach = self._nearest_comfortable(goal)
                    if np.linalg.norm(reach - ee.position_m) > 0.02:
                        goal = reach  # first go as far as is comfortable, coupled
                        self._partial = True
                    else:
                        goal = self._begin_clutch(goal, ee)  # then clutch and pull back
                self._start_move(goal, step.yaw_rad, time_s)
        elapsed = time_s - self._step_t0
        if step.kind == "move":
            tau = (elapsed - self._delay) / self._T if self._T > 0 else 1.0
            s, ds = min_jerk(tau)
            rate = ds / self._T if (self._T > 0 and 0.0 <= tau <= 1.0) else 0.0
            # p0 + s d and rate d, written in place (the same products and sums as the
            # expressions, without their temporaries)
            d = self._goal - self._p0
            np.multiply(d, s, out=self._plan_p)
            self._plan_p += self._p0
            np.multiply(d, rate, out=self._plan_v)
            dyaw = self._yaw_goal - self._yaw0
            self._plan_yaw = self._yaw0 + s * dyaw
            self._plan_yaw_rate = rate * dyaw
            if tau < 1.0:
                return False
            if self._clutch or self._partial:
                # wait until the arm has settled there (or timed out), then go on
                far = _norm(ee.position_m - self._goal) > 2 * self.hand.settle_tolerance_m
                if far and elapsed < self._delay + self._T + self.hand.settle_timeout_s:
                    return False
                if self._clutch:
                    # re-engaged: offset = y_hold − x_now with y_hold = x_clutch + offset_old
                    self._offset = self._offset + (self._clutch_from - ee.position_m)
                    self._clutch = False
                self._partial = False
                self._step_t0 = None  # redo this move with the new offset
                return False
            if self._sees_remote() and not self._view_arrived(time_s, step):
                return False
            self._clutches = 0
            return self._finish()
        self._plan_v[:] = 0.0
        self._plan_yaw_rate = 0.0
        if step.kind == "settle" and self._sees_remote():
            return self._finish()  # the move before it settled on the view
        if step.kind == "settle":
            err = _norm(ee.position_m - self._plan_p)
            slow = _norm(ee.linear_velocity) < 0.03
            if (err < step.tolerance_m and slow) or elapsed > self.hand.settle_timeout_s:
                return self._finish()
            return False
        if step.kind == "grip":
            self._closed = step.closed
            return self._finish()
        if elapsed >= step.duration_s:  # dwell
            return self._finish()
        return False

    def _finish(self) -> bool:
        self._i += 1
        self._step_t0 = None
        return True

    def _start_move(self, goal: FloatArray, yaw: float, time_s: float) -> None:
        self._p0 = self._plan_p.copy()
        self._yaw0 = self._plan_yaw
        self._goal = np.clip(goal, self._box_lo, self._box_hi)
        self._yaw_goal = yaw
        self._delay = reaction_time(self.hand, self._rng)
        dist = float(np.linalg.norm(self._goal - self._p0))
        self._T = movement_duration(self.hand, self._rng, dist, yaw - self._yaw0)
        self._step_t0 = time_s

    def _wrench(self, ee: CartesianState) -> FloatArray:
        """The hand's pull on the TCP toward the plan (:func:`hand_wrench`)."""
        R_ref = self._R_ref if self._R_ref is not None else ee.rotation
        return hand_wrench(
            self.hand, self._plan_p, self._plan_v, self._plan_yaw, self._plan_yaw_rate, R_ref, ee
        )
