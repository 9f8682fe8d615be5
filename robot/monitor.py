"""Task progress on a simulated workspace (usually the remote one).

- pick-and-place: progress counts the steps grasp → each via cup visited → placed on the
  goal cup; ``visited`` is the order in which the gripper came over the cups (TCP within
  :data:`VISIT_RADIUS_M` of a cup's axis and at most :data:`VISIT_HEIGHT_M` above its top),
  consecutive repeats removed. Completed when the ball rests on the goal cup, released.
- moving-balls: progress = balls inside the container / balls; ``visited`` = balls in the
  order they were collected.
- valves: progress = Σ min(angle / target, 1) / valves; a valve counts as turned at 95 % of
  the target angle; ``visited`` = valves in the order they were turned.
- free-space: progress 1 once the gripper came over the goal cup (as pick-and-place visits
  it); never completed (the run is about what the coupling does after the hand let go).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from telemap.robot.errors import RobotError
from telemap.robot.scenario import Scenario
from telemap.robot.world import SimulatedWorkspace

__all__ = ["VISIT_HEIGHT_M", "VISIT_RADIUS_M", "TaskMonitor", "TaskStatus"]

VISIT_RADIUS_M = 0.05
VISIT_HEIGHT_M = 0.15
_PLACED_RADIUS_M = 0.045
_TURNED_FRACTION = 0.95


@dataclass(frozen=True)
class TaskStatus:
    """Progress of the task.

    Attributes:
        progress: Fraction done in [0, 1].
        completed: The whole task is done.
        visited: Object ids in the order reached (see the module docstring per kind).
        time_s: Simulated time of this status [s].
        completed_at_s: Simulated time at which the task was completed [s], or None.
    """

    progress: float
    completed: bool
    visited: tuple[str, ...]
    time_s: float
    completed_at_s: float | None


class TaskMonitor:
    """Watches a :class:`SimulatedWorkspace` and reports :class:`TaskStatus`.

    Args:
        scenario: The scenario (its task).
        sim: The simulated workspace to watch (normally the remote side's).
    """

    def __init__(self, scenario: Scenario, sim: SimulatedWorkspace) -> None:
        if sim.ws.side not in ("local", "remote"):
            raise RobotError(f"unknown workspace side {sim.ws.side!r}")
        self.scenario = scenario
        self.task = scenario.task
        self.sim = sim
        self._visited: list[str] = []
        self._grasped = False
        self._done_at: float | None = None
        ws = sim.ws
        self._cups = [o for o in ws.objects if o.kind == "cup"]
        self._angles_target = math.radians(self.task.angle_deg)
        self._status = TaskStatus(0.0, False, (), sim.time_s, None)

    @property
    def status(self) -> TaskStatus:
        """The last status computed by :meth:`update`."""
        return self._status

    def update(self) -> TaskStatus:
        """Recompute progress from the simulation now (cheap; call every tick or less)."""
        kind = self.task.kind
        if kind == "pick-and-place":
            progress, done = self._pick_and_place()
        elif kind == "moving-balls":
            progress, done = self._moving_balls()
        elif kind == "free-space":
            progress, done = self._free_space()
        else:
            progress, done = self._valves()
        t = self.sim.time_s
        if done and self._done_at is None:
            self._done_at = t
        self._status = TaskStatus(progress, done, tuple(self._visited), t, self._done_at)
        return self._status

    def _note(self, oid: str) -> None:
        if not self._visited or self._visited[-1] != oid:
            self._visited.append(oid)

    def _pick_and_place(self) -> tuple[float, bool]:
        t = self.task
        sim = self.sim
        tcp, _ = sim.tcp_pose()
        for cup in self._cups:
            d = tcp[:2] - cup.position_m[:2]
            h = tcp[2] - cup.position_m[2]
            if d @ d < VISIT_RADIUS_M**2 and -0.01 <= h <= VISIT_HEIGHT_M:
                self._note(cup.id)
        if sim.holding == t.ball:
            self._grasped = True
        ball = sim.grasp_point_m(t.ball)
        goal = sim.ws.object(t.goal).position_m
        d = ball[:2] - goal[:2]
        on_goal = (
            d @ d < _PLACED_RADIUS_M**2
            and goal[2] <= ball[2] <= goal[2] + 0.06
            and sim.holding != t.ball
        )
        steps = [self._grasped]
        order = self._visited
        pos = 0
        for via in t.via:
            try:
                pos = order.index(via, pos) + 1
                steps.append(self._grasped)
            except ValueError:
                steps.append(False)
        done = bool(self._grasped and on_goal and all(steps))
        steps.append(done)
        return sum(steps) / len(steps), done

    def _free_space(self) -> tuple[float, bool]:
        tcp, _ = self.sim.tcp_pose()
        goal = self.sim.ws.object(self.task.goal).position_m
        d = tcp[:2] - goal[:2]
        if d @ d < VISIT_RADIUS_M**2 and -0.01 <= tcp[2] - goal[2] <= VISIT_HEIGHT_M:
            self._note(self.task.goal)
        return (1.0 if self.task.goal in self._visited else 0.0), False

    def _moving_balls(self) -> tuple[float, bool]:
        t = self.task
        sim = self.sim
        c = sim.ws.object(t.container)
        inside = 0
        for b in t.balls:
            p = sim.grasp_point_m(b)
            d = p[:2] - c.position_m[:2]
            if (
                d @ d < c.radius_m**2
                and c.position_m[2] - 0.08 <= p[2] <= c.position_m[2] + 0.01
                and sim.holding != b
            ):
                inside += 1
                if b not in self._visited:
                    self._visited.append(b)
        return inside / len(t.balls), inside == len(t.balls)

    def _valves(self) -> tuple[float, bool]:
        t = self.task
        total = 0.0
        for v in t.valves:
            a = abs(self.sim.valve_angle_rad(v)) / self._angles_target
            total += min(a, 1.0)
            if a >= _TURNED_FRACTION and v not in self._visited:
                self._visited.append(v)
        done = all(v in self._visited for v in t.valves)
        return total / len(t.valves), done
