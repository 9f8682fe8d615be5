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

Where it aims (:class:`Aim`, chosen by the caller from the site's mapping): at the local
objects (``Aim.LOCAL_OBJECTS``: an object-adaptive mapping brings the remote arm to the
remote ones). Or through the remote view (``Aim.REMOTE_VIEW``, the direct mapping): where
the remote object is, ``remote − offset``, from the remote object positions and the
current direct offset it is given (:meth:`VirtualOperator.observe_remote`); when that point
lies outside its comfortable reach it *clutches*: it asks for the coupling to be released
(``clutch_request``), moves its arm so that the target becomes comfortable, and lets go of
the clutch request to re-engage.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from telemap.robot.errors import RobotError
from telemap.robot.min_jerk import min_jerk
from telemap.robot.scenario import Scenario
from telemap.robot.types import CartesianState

__all__ = ["Aim", "HandParameters", "OperatorAction", "VirtualOperator"]

FloatArray = NDArray[np.float64]
_OVERTURN_DEG = 15.0  # a person turns a quarter-turn valve into its stop
_MAX_CLUTCHES = 3  # per movement; then the hand just goes as far as the box allows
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


@dataclass(frozen=True)
class HandParameters:
    """The operator's arm and habits.

    Attributes:
        stiffness_npm: Hand stiffness K_h [N/m].
        damping_nspm: Hand damping D_h [N s/m].
        rot_stiffness_nmprad: Rotational stiffness K_hr [N m/rad].
        rot_damping_nmsprad: Rotational damping D_hr [N m s/rad].
        force_max_n: Largest hand force [N].
        moment_max_nm: Largest hand torque [N m].
        reaction_s: Mean reaction time before each movement [s].
        speed_variability: Relative standard deviation of movement durations [-].
        aim_error_m: Standard deviation of the aim per axis [m].
        hover_m: Height above objects for approaching and carrying [m].
        settle_tolerance_m: The hand waits until the arm is this close to the point [m].
        settle_timeout_s: ... or this long [s].
        comfort_radius_m: (min, max) comfortable distance of the hand from the robot base [m].
    """

    stiffness_npm: float = 400.0
    damping_nspm: float = 30.0
    rot_stiffness_nmprad: float = 12.0
    rot_damping_nmsprad: float = 0.6
    force_max_n: float = 40.0
    moment_max_nm: float = 5.0
    reaction_s: float = 0.25
    speed_variability: float = 0.1
    aim_error_m: float = 0.0015
    hover_m: float = 0.08
    settle_tolerance_m: float = 0.006
    settle_timeout_s: float = 2.5
    comfort_radius_m: tuple[float, float] = (0.3, 0.78)

    def __post_init__(self) -> None:
        for name in (
            "stiffness_npm",
            "damping_nspm",
            "rot_stiffness_nmprad",
            "rot_damping_nmsprad",
            "force_max_n",
            "moment_max_nm",
            "reaction_s",
            "speed_variability",
            "aim_error_m",
            "hover_m",
            "settle_tolerance_m",
            "settle_timeout_s",
        ):
            v = float(getattr(self, name))
            if not (math.isfinite(v) and v >= 0):
                raise RobotError(f"HandParameters.{name} must be finite and >= 0, got {v!r}")
        lo, hi = self.comfort_radius_m
        if not 0 <= lo < hi:
            raise RobotError(f"HandParameters.comfort_radius_m must be 0 <= min < max: {lo, hi}")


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


@dataclass
class _Step:
    kind: str  # "move", "settle", "grip", "dwell"
    phase: str
    position_m: FloatArray | None = None
    yaw_rad: float = 0.0
    target_id: str = ""  # object aimed at (for the direct mapping)
    offset_m: FloatArray | None = None  # aim = object + offset
    closed: bool = False
    duration_s: float = 0.0
    tolerance_m: float = 0.0


class VirtualOperator:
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
        self._steps = self._plan()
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

    @property
    def phase(self) -> str:
        """Current phase name."""
        return self._steps[self._i].phase if self._i < len(self._steps) else "done"

    @property
    def steps(self) -> tuple[str, ...]:
        """The plan's phases in order."""
        return tuple(s.phase for s in self._steps)

    # -- planning ------------------------------------------------------------------------
    def _aim(self, sigma_scale: float = 1.0) -> FloatArray:
        s = self.hand.aim_error_m * sigma_scale
        return np.array([self._rng.normal(0, s), self._rng.normal(0, s), 0.0])

    def _move(self, phase: str, oid: str, dz: float, yaw: float = 0.0, aim: float = 1.0) -> _Step:
        offset = np.array([0.0, 0.0, dz]) + self._aim(aim)
        return _Step("move", phase, target_id=oid, offset_m=offset, yaw_rad=yaw)

    def _settle(self, phase: str) -> _Step:
        return _Step("settle", phase, tolerance_m=self.hand.settle_tolerance_m)

    def _plan(self) -> list[_Step]:
        t = self.scenario.task
        h = self.hand.hover_m
        steps: list[_Step] = []

        def grasp(oid: str, z_grasp: float, yaw: float = 0.0) -> None:
            steps.append(self._move(f"reach:{oid}", oid, h, yaw))
            steps.append(self._move(f"descend:{oid}", oid, z_grasp, yaw, aim=0.5))
            steps.append(self._settle(f"settle:{oid}"))
            steps.append(_Step("grip", f"grasp:{oid}", closed=True))
            steps.append(_Step("dwell", f"grasp:{oid}", duration_s=0.4))

        def release(oid: str) -> None:
            steps.append(self._settle(f"settle:{oid}"))
            steps.append(_Step("grip", f"release:{oid}", closed=False))
            steps.append(_Step("dwell", f"release:{oid}", duration_s=0.3))

        if t.kind == "pick-and-place":
            grasp(t.ball, 0.0)
            steps.append(self._move(f"lift:{t.ball}", t.ball, h))
            for cup in t.via:
                steps.append(self._move(f"carry:{cup}", cup, h))
            steps.append(self._move(f"carry:{t.goal}", t.goal, h))
            ball_r = self.scenario.local.object(t.ball).radius_m
            steps.append(self._move(f"place:{t.goal}", t.goal, ball_r + 0.012, aim=0.5))
            release(t.goal)
            steps.append(self._move(f"retreat:{t.goal}", t.goal, h))
        elif t.kind == "moving-balls":
            for ball in t.balls:
                grasp(ball, 0.0)
                steps.append(self._move(f"lift:{ball}", ball, h))
                steps.append(self._move(f"carry:{t.container}", t.container, 0.06, aim=0.5))
                release(t.container)
        else:
            turn = math.radians(t.angle_deg + _OVERTURN_DEG)
            for valve in t.valves:
                grasp(valve, 0.0)
                steps.append(self._move(f"turn:{valve}", valve, 0.0, yaw=turn, aim=0.0))
                release(valve)
                steps.append(self._move(f"retreat:{valve}", valve, h, yaw=0.0))
        return steps

    def _target_of(self, step: _Step) -> FloatArray:
        """Where a move step aims, in the local workspace [m]."""
        aim_offset = step.offset_m if step.offset_m is not None else np.zeros(3)
        if self.aim is Aim.REMOTE_VIEW:
            base = self._remote[step.target_id] - self._offset
        else:
            base = self._local[step.target_id]
        return np.asarray(base + aim_offset)

    def _comfortable(self, p: FloatArray) -> bool:
        lo, hi = self.hand.comfort_radius_m
        r = float(np.linalg.norm(p[:2] - self._base[:2]))
        inside = bool(((p >= self._box_lo) & (p <= self._box_hi)).all())
        return inside and lo <= r <= hi

    def _duration(self, dist_m: float, dyaw_rad: float) -> float:
        jitter = max(0.5, 1.0 + self._rng.normal(0.0, self.hand.speed_variability))
        return jitter * max(0.5 + 2.2 * dist_m, 0.6 + 0.9 * abs(dyaw_rad), 0.6)

    def _reaction(self) -> float:
        r = self.hand.reaction_s
        return float(np.clip(self._rng.normal(r, 0.2 * r), 0.5 * r, 1.6 * r)) if r > 0 else 0.0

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
        return OperatorAction(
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
            d = self._goal - self._p0
            self._plan_p[:] = self._p0 + s * d
            self._plan_v[:] = rate * d
            dyaw = self._yaw_goal - self._yaw0
            self._plan_yaw = self._yaw0 + s * dyaw
            self._plan_yaw_rate = rate * dyaw
            if tau < 1.0:
                return False
            if self._clutch or self._partial:
                # wait until the arm has settled there (or timed out), then go on
                far = np.linalg.norm(ee.position_m - self._goal) > 2 * self.hand.settle_tolerance_m
                if far and elapsed < self._delay + self._T + self.hand.settle_timeout_s:
                    return False
                if self._clutch:
                    # re-engaged: offset = y_hold − x_now with y_hold = x_clutch + offset_old
                    self._offset = self._offset + (self._clutch_from - ee.position_m)
                    self._clutch = False
                self._partial = False
                self._step_t0 = None  # redo this move with the new offset
                return False
            self._clutches = 0
            return self._finish()
        self._plan_v[:] = 0.0
        self._plan_yaw_rate = 0.0
        if step.kind == "settle":
            err = float(np.linalg.norm(ee.position_m - self._plan_p))
            slow = float(np.linalg.norm(ee.linear_velocity)) < 0.03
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
        self._delay = self._reaction()
        self._T = self._duration(float(np.linalg.norm(self._goal - self._p0)), yaw - self._yaw0)
        self._step_t0 = time_s

    def _nearest_comfortable(self, p: FloatArray) -> FloatArray:
        """The comfortable point nearest to ``p`` (radius band around the base, box)."""
        lo, hi = self.hand.comfort_radius_m
        q = np.clip(p, self._box_lo, self._box_hi)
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

    def _wrench(self, ee: CartesianState) -> FloatArray:
        """The hand's pull on the TCP: a spring-damper to the plan, bounded (scalar maths)."""
        hp = self.hand
        k, d = hp.stiffness_npm, hp.damping_nspm
        (px, py, pz), (vx, vy, vz) = self._plan_p.tolist(), self._plan_v.tolist()
        (x, y, z), (u, v, w) = ee.position_m.tolist(), ee.linear_velocity.tolist()
        fx, fy, fz = (
            k * (px - x) + d * (vx - u),
            k * (py - y) + d * (vy - v),
            k * (pz - z) + d * (vz - w),
        )
        n = math.sqrt(fx * fx + fy * fy + fz * fz)
        s = hp.force_max_n / n if n > hp.force_max_n else 1.0
        # R_plan Rᵀ with R_plan = Rz(yaw) R_ref: rotate the rows of E = R_ref Rᵀ about z.
        R_ref = self._R_ref if self._R_ref is not None else ee.rotation
        a, b, c3 = (R_ref @ ee.rotation.T).tolist()
        cy, sy = math.cos(self._plan_yaw), math.sin(self._plan_yaw)
        rows = [
            [cy * a[0] - sy * b[0], cy * a[1] - sy * b[1], cy * a[2] - sy * b[2]],
            [sy * a[0] + cy * b[0], sy * a[1] + cy * b[1], sy * a[2] + cy * b[2]],
            c3,
        ]
        ex, ey, ez = pin.log3(np.array(rows)).tolist()
        kr, dr = hp.rot_stiffness_nmprad, hp.rot_damping_nmsprad
        ox, oy, oz = ee.angular_velocity.tolist()
        mx, my = kr * ex - dr * ox, kr * ey - dr * oy
        mz = kr * ez + dr * (self._plan_yaw_rate - oz)
        n = math.sqrt(mx * mx + my * my + mz * mz)
        r = hp.moment_max_nm / n if n > hp.moment_max_nm else 1.0
        return np.array([fx * s, fy * s, fz * s, mx * r, my * r, mz * r])
