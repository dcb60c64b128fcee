"""The viewer's side of steering: which clips a click or a key walks, and what the page draws of
the steering (the asked goal, how far it is, and the root's predicted path).

The predicted path is what the planner scored, followed through the plan the Full-Body track
holds: the root's clip frames up to each planned transition, its landing (the destination frame
after the blend, moved by the transition's alignment), and from the last landing the root's
precomputed future (1/3, 2/3 and 1 s ahead). It leaves out the heading warp still to come.
"""

from __future__ import annotations

import math

import numpy as np

from mlmg.motion.alignment import Alignment
from mlmg.runtime.controller import Controller
from mlmg.runtime.steering.goal import Goal, HeadingGoal, PathGoal, PointGoal, Stick
from mlmg.runtime.steering.goal import target as goal_target
from mlmg.runtime.steering.planner import SteerGraph
from mlmg.runtime.steering.root import aligned, local_root, through, world_root
from mlmg.runtime.steering.steerer import asked
from mlmg.runtime.steering.trajectory import rotate

LOCOMOTION_TAGS = ("WALK",)  # a click or a key walks the Full-Body clips tagged so, when there are any
MOVING_SHARE = 0.4  # untagged, it walks the clips faster than this share of the fastest clip
STANDS_SHARE = 0.3  # the root stands when every asked clip is slower than this share of the walk
GOAL_RADIUS_SECONDS = 0.2  # a click's goal is reached within this much walking of the point
PATH_STEP_FRAMES = 5  # the predicted path has a point every few frames of the clip played


def locomotion(controller: Controller) -> tuple[list[str], float]:
    """The Full-Body clips a click or a key walks, and their mean root speed (units a second)."""
    graph, sg = controller.graph, SteerGraph.of(controller.graph)
    tags = graph.layers[graph.root_layer].tags
    present = np.flatnonzero(sg.present & ~sg.is_standing)
    tagged = [int(c) for c in present if {t.upper() for t in tags[c]} & set(LOCOMOTION_TAGS)]
    if not tagged:
        speed = sg.traj.clip_speed
        tagged = [int(c) for c in present if speed[c] > MOVING_SHARE * speed[present].max()]
    clips = tagged or [int(np.argmax(np.where(sg.present, sg.traj.clip_speed, -np.inf)))]
    return [graph.clip_names[c] for c in clips], float(np.mean(sg.traj.clip_speed[clips]))


def stands(controller: Controller, walk_speed: float) -> bool:
    """Whether what the root was asked to play does not move (a bow, a gesture, a standing clip):
    then a goal has it walk first, since steering chooses only among the clips asked."""
    track = controller.tracks[controller.root]
    homes = list(asked(track))
    return bool(SteerGraph.of(controller.graph).traj.clip_speed[homes].max() < STANDS_SHARE * walk_speed)


def goal_radius(walk_speed: float) -> float:
    return GOAL_RADIUS_SECONDS * walk_speed


def status(controller: Controller) -> dict | None:
    """What the page shows of the root's steering (None: not steered): the goal's kind, its
    point or path, the distance to its end, whether it was reached, and the predicted path."""
    goal = controller.steering.goal
    if goal is None:
        return None
    x, z = controller.root_position()
    out: dict = {"kind": _kind(goal), "reached": controller.goal_reached(), "target": None, "path": None}
    target = goal_target(goal)
    if target is not None:
        out["target"] = [round(target[0], 2), round(target[1], 2)]
        out["distance"] = round(math.hypot(target[0] - x, target[1] - z), 1)
    if isinstance(goal, PathGoal):
        out["path"] = np.round(np.asarray(goal.points, dtype=np.float64), 2).tolist()
    if isinstance(goal, Stick):
        out["direction"] = [round(goal.direction[0], 4), round(goal.direction[1], 4)]
    out["planned"] = [] if out["reached"] else planned_path(controller)
    return out


def planned_path(controller: Controller) -> list[list[float]]:
    """The root's predicted ground path (see the module docstring), from where it is now."""
    sg = SteerGraph.of(controller.graph)
    traj, table, window = sg.traj, sg.table, sg.window
    track = controller.tracks[controller.root]
    now = world_root(traj, track, table, controller.settings.blending == "inertialize")
    points = [(now[0], now[1])]
    clip, frame, align = track.clip, float(track.frame), track.align
    blend = track.blend
    if blend is not None:  # it lands where the blend under way ends
        clip, frame, align = _land(sg, blend.edge, align, blend.offset + blend.frames)
        points.append(_at(sg, clip, frame, align))
    for edge in track.plan:
        until = float(table.src_frame[edge] + window)
        points += [_at(sg, clip, f, align) for f in np.arange(frame + PATH_STEP_FRAMES, until, PATH_STEP_FRAMES)]
        clip, frame, align = _land(sg, edge, align, window)
        points.append(_at(sg, clip, frame, align))
    x, z, facing = aligned(align, *local_root(traj, clip, frame))
    row = traj.row_at(clip, int(frame))
    fx, fz = rotate(facing, traj.future[row, :, 0], traj.future[row, :, 1])
    points += list(zip((x + fx).tolist(), (z + fz).tolist(), strict=True))
    return [[round(float(px), 2), round(float(pz), 2)] for px, pz in points]


def _land(sg: SteerGraph, edge: int, align: Alignment, frames: int) -> tuple[int, float, Alignment]:
    """(clip, frame, alignment) of the root after transition ``edge``, ``frames`` into its destination."""
    t = sg.table
    return int(t.dst_clip[edge]), float(t.dst_frame[edge] + frames), through(align, t, edge)


def _at(sg: SteerGraph, clip: int, frame: float, align: Alignment) -> tuple[float, float]:
    x, z, _ = aligned(align, *local_root(sg.traj, clip, frame))
    return x, z


def _kind(goal: Goal) -> str:
    if isinstance(goal, PointGoal):
        return "point"
    if isinstance(goal, PathGoal):
        return "path"
    if isinstance(goal, HeadingGoal):
        return "heading"
    return "stick"
