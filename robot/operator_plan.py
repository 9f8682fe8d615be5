"""The virtual operator's plan: the steps of each task and the timing of each movement.

A plan is a list of :class:`Step` in the *local* workspace, made once from the scenario's
task (``scenario.task.kind``):

- pick-and-place: above the ball, down, close, up, over each via cup, over the goal cup,
  down, open, up;
- moving-balls: for each ball: above it, down, close, up, over the container, open;
- valves: for each valve: above it, down, close, turn the hand by ``angle_deg`` (plus 15°,
  into the valve's stop) about the vertical, open, up while turning back.

A move aims at an object plus an offset (hover height and a seeded aim error); the
gripper acts only after a settle step. Each movement waits a seeded reaction time and
lasts a seeded duration growing with its distance and turn. The steps are executed by
:class:`telemap.robot.operator.VirtualOperator`; the draws come from its generator in the
order the plan and the moves make them, so a seed gives the same run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from telemap.robot.operator_hand import HandParameters
from telemap.robot.scenario import Scenario

__all__ = ["Step", "movement_duration", "plan_steps", "reaction_time"]

FloatArray = NDArray[np.float64]
_OVERTURN_DEG = 15.0  # a person turns a quarter-turn valve into its stop


@dataclass
class Step:
    """One step of a plan.

    Attributes:
        kind: ``"move"``, ``"settle"``, ``"grip"`` or ``"dwell"``.
        phase: Its name, e.g. ``"reach:cup_gray"``.
        yaw_rad: Hand rotation about the vertical at the end of a move [rad].
        target_id: Object a move aims at.
        offset_m: Aim = object + offset [m] (3,).
        closed: The gripper command of a grip step.
        duration_s: Length of a dwell [s].
        tolerance_m: How close the arm must come to the plan in a settle step [m].
    """

    kind: str
    phase: str
    yaw_rad: float = 0.0
    target_id: str = ""
    offset_m: FloatArray | None = None
    closed: bool = False
    duration_s: float = 0.0
    tolerance_m: float = 0.0


def plan_steps(scenario: Scenario, hand: HandParameters, rng: np.random.Generator) -> list[Step]:
    """The steps of ``scenario``'s task (aim errors drawn from ``rng``, in step order)."""
    t = scenario.task
    h = hand.hover_m
    steps: list[Step] = []

    def move(phase: str, oid: str, dz: float, yaw: float = 0.0, aim: float = 1.0) -> None:
        s = hand.aim_error_m * aim
        offset = np.array([0.0, 0.0, dz]) + np.array([rng.normal(0, s), rng.normal(0, s), 0.0])
        steps.append(Step("move", phase, target_id=oid, offset_m=offset, yaw_rad=yaw))

    def settle(phase: str) -> None:
        steps.append(Step("settle", phase, tolerance_m=hand.settle_tolerance_m))

    def grasp(oid: str, z_grasp: float, yaw: float = 0.0) -> None:
        move(f"reach:{oid}", oid, h, yaw)
        move(f"descend:{oid}", oid, z_grasp, yaw, aim=0.5)
        settle(f"settle:{oid}")
        steps.append(Step("grip", f"grasp:{oid}", closed=True))
        steps.append(Step("dwell", f"grasp:{oid}", duration_s=0.4))

    def release(oid: str) -> None:
        settle(f"settle:{oid}")
        steps.append(Step("grip", f"release:{oid}", closed=False))
        steps.append(Step("dwell", f"release:{oid}", duration_s=0.3))

    if t.kind == "pick-and-place":
        grasp(t.ball, 0.0)
        move(f"lift:{t.ball}", t.ball, h)
        for cup in t.via:
            move(f"carry:{cup}", cup, h)
        move(f"carry:{t.goal}", t.goal, h)
        ball_r = scenario.local.object(t.ball).radius_m
        move(f"place:{t.goal}", t.goal, ball_r + 0.012, aim=0.5)
        release(t.goal)
        move(f"retreat:{t.goal}", t.goal, h)
    elif t.kind == "moving-balls":
        for ball in t.balls:
            grasp(ball, 0.0)
            move(f"lift:{ball}", ball, h)
            move(f"carry:{t.container}", t.container, 0.06, aim=0.5)
            release(t.container)
    else:
        turn = math.radians(t.angle_deg + _OVERTURN_DEG)
        for valve in t.valves:
            grasp(valve, 0.0)
            move(f"turn:{valve}", valve, 0.0, yaw=turn, aim=0.0)
            release(valve)
            move(f"retreat:{valve}", valve, h, yaw=0.0)
    return steps


def movement_duration(
    hand: HandParameters, rng: np.random.Generator, dist_m: float, dyaw_rad: float
) -> float:
    """How long a movement over ``dist_m`` [m] turning by ``dyaw_rad`` [rad] lasts [s]."""
    jitter = max(0.5, 1.0 + rng.normal(0.0, hand.speed_variability))
    return jitter * max(0.5 + 2.2 * dist_m, 0.6 + 0.9 * abs(dyaw_rad), 0.6)


def reaction_time(hand: HandParameters, rng: np.random.Generator) -> float:
    """The wait before a movement starts [s] (around ``hand.reaction_s``)."""
    r = hand.reaction_s
    return float(np.clip(rng.normal(r, 0.2 * r), 0.5 * r, 1.6 * r)) if r > 0 else 0.0
