"""What a steered character is asked to do with its root, in ground coordinates (x, z) of the
graph's units (Y up), headings in radians about +Y (0 faces +Z, as ``quat.yaw`` reads it).

Motion Script's goal clauses resolve to these, the live API (``Controller.set_goal``,
``Controller.steer``) takes them, and the planner reads nothing else: the three meet here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PointGoal:
    """Go to ``target``; on arrival (within ``radius``) stop in a standing clip when ``stop``,
    else keep playing what was asked."""

    target: tuple[float, float]
    radius: float
    stop: bool = True


@dataclass(frozen=True)
class PathGoal:
    """Follow the polyline ``points`` ((n, 2), n >= 2) to its end, then as a PointGoal there."""

    points: np.ndarray
    radius: float
    stop: bool = True


@dataclass(frozen=True)
class HeadingGoal:
    """Turn (in place or while moving) until the root faces ``heading`` (absolute radians)."""

    heading: float
    tolerance: float


@dataclass(frozen=True)
class Stick:
    """A live desired direction (unit (x, z) in the world) and speed (units per second; 0 stands)."""

    direction: tuple[float, float]
    speed: float


Goal = PointGoal | PathGoal | HeadingGoal | Stick


def target(goal: Goal | None) -> tuple[float, float] | None:
    """Where a point or a path goal ends (None: a heading, a stick, no goal)."""
    if isinstance(goal, PointGoal):
        return float(goal.target[0]), float(goal.target[1])
    if isinstance(goal, PathGoal):
        return float(goal.points[-1][0]), float(goal.points[-1][1])
    return None
