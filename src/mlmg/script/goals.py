"""A command's goal clause (``ast.GoalClause``) as the steering goal the controller takes
(``runtime.steering.goal``), in the length unit of the graph's files, and in words for ``explain``.

- ``to (x, z)`` -> PointGoal; ``along ...`` -> PathGoal. Without ``for`` the command lasts until
  the root arrives (within ``radius``) and stands in a standing clip (``stop``); with ``for`` it
  heads there for that long and, arriving sooner, plays on what was asked.
- ``TURN left 90`` and ``FACE (x, z)`` depend on where the root is when the command starts:
  they resolve to :class:`Turn` and :class:`Face`, which the runner makes a HeadingGoal then.

Bare numbers are in the files' unit; ``6 m`` is converted with the files' unit (set, or guessed
from the figure's height by ``motion.units``). Points are on the files' ground, (x, z) when Y is up
and (x, y) when Z is, and are turned to mlmg's Y-up ground (``motion.axes.ground_turn``); explain
shows them as written.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mlmg.graph.multilayer import MultiLayerGraph
from mlmg.motion.axes import ground_turn
from mlmg.motion.units import METRES, guess_unit
from mlmg.runtime.steering.goal import Goal, HeadingGoal, PathGoal, PointGoal
from mlmg.script.ast import Command, Coordinate, GoalClause
from mlmg.script.pathfile import PathFileError, read_path_file

ARRIVAL_RADIUS_M = 0.25  # a point is reached within this
ARRIVAL_RADIUS_HEIGHTS = 0.15  # ... or, where the files' unit is not known, this share of the figure's height
HEADING_TOLERANCE_DEG = 10.0  # a TURN or FACE is done within this of its heading
SAMPLED_CLIPS = 64  # a graph without a stored height is measured on this many clips' first frames


@dataclass(frozen=True)
class Turn:
    """``TURN``: a change of heading (radians, positive to the left), from the root's heading
    when the command starts."""

    radians: float
    tolerance: float


@dataclass(frozen=True)
class Face:
    """``FACE``: the heading toward ``target`` from where the root is when the command starts."""

    target: tuple[float, float]
    tolerance: float


ScriptGoal = PointGoal | PathGoal | Turn | Face


def goal_at_start(goal: ScriptGoal, position: tuple[float, float], heading: float) -> Goal:
    """The goal to give the controller as the command starts, the root at ``position`` facing
    ``heading``."""
    if isinstance(goal, Turn):
        return HeadingGoal(math.remainder(heading + goal.radians, math.tau), goal.tolerance)
    if isinstance(goal, Face):
        dx, dz = goal.target[0] - position[0], goal.target[1] - position[1]
        facing = math.atan2(dx, dz) if math.hypot(dx, dz) > 0 else heading
        return HeadingGoal(facing, goal.tolerance)
    return goal


class GoalProblem(Exception):
    """Why a goal clause cannot be met, and the column to put the caret under."""

    def __init__(self, column: int, message: str):
        super().__init__(message)
        self.column = column
        self.message = message


def figure_height(graph: MultiLayerGraph) -> float:
    """The figure's height in the files' units: the build's (the median over every frame of the
    body's vertical extent), else the median of that extent over the first frames of the clips."""
    stored = graph.layers[graph.root_layer].connectivity
    if stored is not None and stored.height > 0:
        return float(stored.height)
    body = sorted(graph.skeleton.figure)
    step = max(1, len(graph.clips) // SAMPLED_CLIPS)
    extents = [np.ptp(clip.frames(0, 1).positions()[0, body, 1]) for clip in graph.clips[::step]]
    return float(np.median(extents))


@dataclass(frozen=True)
class Lengths:
    """The files' length unit (None: not known), whether it was guessed, the figure's height, and
    the files' up axis (which two axes a point's coordinates are on)."""

    unit: str | None
    guessed: bool
    height: float
    up: str = "y"

    @classmethod
    def of(cls, graph: MultiLayerGraph, unit: str | None = None) -> Lengths:
        """``unit`` as set by the user; None or "" guesses it from the figure's height."""
        height, up = figure_height(graph), graph.skeleton.up
        if unit:
            return cls(unit, False, height, up)
        return cls(guess_unit(height), True, height, up)

    def inside(self, points: np.ndarray) -> np.ndarray:
        """Points (N, 2) on the files' ground as mlmg's ground (x, z) has them."""
        return points @ ground_turn(self.up).T

    @property
    def radius(self) -> float:
        """How near a point counts as arrived, in the files' units."""
        if self.unit is None:
            return ARRIVAL_RADIUS_HEIGHTS * self.height
        return ARRIVAL_RADIUS_M / METRES[self.unit]

    def factor(self, unit: str | None, column: int) -> float:
        """What a number written in ``unit`` (None: the files' own) is multiplied by to be in
        the files' units."""
        if unit is None:
            return 1.0
        if self.unit is None:
            raise GoalProblem(column, f"'{unit}' cannot be converted: {self.unknown()}")
        return METRES[unit] / METRES[self.unit]

    def coordinate(self, c: Coordinate) -> float:
        return c.value * self.factor(c.unit, c.column)

    def unknown(self) -> str:
        """Why the unit is not known, and what to do."""
        return (
            f"the files' length unit is not known (the figure is {_num(self.height)} units tall, not a person's "
            f"height in m, in, cm or mm); write bare numbers, in the files' unit, or name it: --set units=cm"
        )

    def points(self, *points: tuple[float, float]) -> str:
        """Points (joined by "to") in the files' unit, and in metres when that differs."""
        shown = " to ".join(f"({_num(x)}, {_num(z)})" for x, z in points)
        if self.unit is None:
            return f"{shown} in the files' unit"
        if self.unit == "m":
            return f"{shown} m"
        k = METRES[self.unit]
        return f"{shown} {self.unit}, " + " to ".join(f"({_num(x * k)}, {_num(z * k)})" for x, z in points) + " m"

    def length(self, value: float) -> str:
        if self.unit is None:
            return f"{value:.3g} units"
        shown = f"{value:.3g} {self.unit}"
        return shown if self.unit == "m" else f"{shown} ({value * METRES[self.unit]:.3g} m)"

    def described(self) -> str:
        """Where the unit comes from, for explain."""
        if self.unit is None:
            return self.unknown()
        if not self.guessed:
            return f"{self.unit}, as set"
        height = f"{self.height:.3g} {self.unit}"
        return f"{self.unit}, guessed from the figure's height ({height}); --set units=... names another"


def resolve_goal(
    clause: GoalClause, command: Command, lengths: Lengths, folder: Path | None
) -> tuple[ScriptGoal, list[str]]:
    """The goal of ``clause`` in the files' units and what explain says of it; path files are
    read relative to ``folder`` (None: not read at all, e.g. for a browser's commands)."""
    stop = command.duration_s is None
    tolerance = math.radians(HEADING_TOLERANCE_DEG)
    within = f"within {HEADING_TOLERANCE_DEG:g} degrees"
    if clause.kind == "turn":
        assert clause.degrees is not None
        goal: ScriptGoal = Turn(clause.turn_radians, tolerance)
        said = f"the root turns {clause.degrees:g} degrees {clause.side} from its heading when the command starts"
        return goal, [said, f"    done when it faces that way ({within})"]
    points = np.array([(lengths.coordinate(p.x), lengths.coordinate(p.z)) for p in clause.points]).reshape(-1, 2)
    if clause.kind == "face":
        x, z = lengths.inside(points)[0]
        goal = Face((float(x), float(z)), tolerance)
        at = lengths.points(tuple(points[0]))
        said = f"the root turns to face {at}, from where it stands when the command starts"
        return goal, [said, f"    done when it faces that way ({within})", f"units: {lengths.described()}"]
    radius = lengths.radius
    if clause.kind == "to":
        x, z = lengths.inside(points)[0]
        goal = PointGoal((float(x), float(z)), radius, stop)
        said = f"the root goes to {lengths.points(tuple(points[0]))}"
    else:
        source = "a path"
        if clause.path_file is not None:
            points = _read_path(clause, lengths, folder)
            source = f"the path in {clause.path_file}"
        goal = PathGoal(lengths.inside(points), radius, stop)
        long = float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum())
        ends = (tuple(points[0]), tuple(points[-1]))
        said = f"the root follows {source}, {len(points)} points, {lengths.points(*ends)}, {lengths.length(long)} long"
    near = f"within {lengths.length(radius)}"
    if stop:
        arrival = f"    on arrival, {near}, it stops in a standing clip: the command is done then"
    else:
        arrival = f"    on arrival, {near}, it plays on what was asked till the command's time is up"
    return goal, [said, arrival, f"units: {lengths.described()}"]


def _read_path(clause: GoalClause, lengths: Lengths, folder: Path | None) -> np.ndarray:
    assert clause.path_file is not None
    column = clause.path_column
    if folder is None:
        raise GoalProblem(column, "path files are not read here: give the points, e.g. along (0, 0) (4, 1)")
    try:
        found = read_path_file(folder / clause.path_file, clause.path_file)
    except PathFileError as exc:
        raise GoalProblem(column, f"path file {exc}") from None
    return found.points * lengths.factor(found.unit, column)


def _num(value: float) -> str:
    """A length as explain prints it: at most two decimals, no trailing zeros."""
    return f"{round(float(value), 2):g}" if abs(value) < 1e6 else f"{value:.3g}"
