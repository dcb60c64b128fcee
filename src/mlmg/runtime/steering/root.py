"""Where a character's root is now, in the world: the Full-Body track's clip frame moved by its
alignment, and inside a blend the source's and the aligned destination's roots mixed as the blend
mixes the poses (as ``compose.body_heading`` mixes the headings). Also the one heading warp: a
turn of the track's alignment (and of a blend's frames still to come) about the root's ground
point, so the root does not move."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from mlmg.graph.multilayer import MultiLayerGraph
from mlmg.graph.transitions import TransitionTable
from mlmg.motion.alignment import Alignment, compose
from mlmg.runtime.blend import source_weights
from mlmg.runtime.controller.track import Blend, Track
from mlmg.runtime.pose_jit import align_root_frames
from mlmg.runtime.steering.trajectory import RootTrajectory, rotate, wrap


def local_root(traj: RootTrajectory, clip: int, frame: float) -> tuple[float, float, float]:
    """(x, z, facing) of a clip at a fractional frame, in the clip's coordinates."""
    lo = math.floor(frame)
    a, b = traj.row_at(clip, lo), traj.row_at(clip, lo + 1)
    w = frame - lo
    x, z = traj.pos[a] * (1 - w) + traj.pos[b] * w
    return float(x), float(z), float(traj.facing[a] * (1 - w) + traj.facing[b] * w)


def aligned(align: Alignment, x: float, z: float, facing: float) -> tuple[float, float, float]:
    """A clip-local root moved by an alignment into the world (``trajectory.rotate``, for scalars)."""
    theta, x0, z0 = align
    c, s = math.cos(theta), math.sin(theta)
    return c * x + s * z + x0, -s * x + c * z + z0, facing + theta


def through(align: Alignment, table: TransitionTable, e: int) -> Alignment:
    """The alignment ``align`` becomes past transition ``e`` of ``table`` (its destination's)."""
    return compose(align, (float(table.theta[e]), float(table.x0[e]), float(table.z0[e])))


def world_root(
    traj: RootTrajectory, track: Track, table: TransitionTable, inertialize: bool
) -> tuple[float, float, float]:
    """(x, z, facing) of the root track ``track`` in the world (``table``: its transitions)."""
    if track.blend is None:
        return aligned(track.align, *local_root(traj, track.clip, track.frame))
    blend = track.blend
    t = track.blend_t
    e, at = blend.edge, t + blend.offset
    src = aligned(track.align, *local_root(traj, int(table.src_clip[e]), float(table.src_frame[e] + at)))
    into = through(track.align, table, e)
    dst = aligned(into, *local_root(traj, int(table.dst_clip[e]), float(table.dst_frame[e] + at)))
    w = (1.0 if t == 0 else 0.0) if inertialize else float(source_weights(blend.frames)[t])
    facing = dst[2] + float(wrap(src[2] - dst[2])) * w
    return w * src[0] + (1 - w) * dst[0], w * src[1] + (1 - w) * dst[1], facing


def turn_about(angle: float, x: float, z: float) -> Alignment:
    """The alignment that turns the world by ``angle`` about the ground point (x, z)."""
    rx, rz = rotate(angle, np.float64(x), np.float64(z))
    return angle, float(x - rx), float(z - rz)


def turned(align: Alignment, angle: float, x: float, z: float) -> Alignment:
    """``align`` followed by a turn of ``angle`` about the world point (x, z): the root there
    stays put and everything after it is turned."""
    return compose(turn_about(angle, x, z), align)


def turned_blend(graph: MultiLayerGraph, blend: Blend, shown: int, angle: float, x: float, z: float) -> Blend:
    """A Full-Body blend whose frames after ``shown`` (those still to come) are turned as
    :func:`turned` turns the track, so a turn inside a blend goes on from it without a jump."""
    rot, trans = blend.rotations.copy(), blend.translations.copy()  # the frames may be a cache's
    later = slice(shown + 1, blend.frames)
    rot[later], trans[later] = align_root_frames(
        graph.skeleton, rot[later], trans[later], *turn_about(angle, x, z), graph.aligned_joints
    )
    return replace(blend, rotations=rot, translations=trans)
