"""Which way is up in a library's files, and the one turn of the world that makes it +Y.

Everything inside mlmg works Y-up: the planar alignment turns about Y and slides on X and Z, foot
contacts and the figure's height are measured along Y, the viewer is Y-up. Files from a Z-up
tool (3ds Max, Unreal, some Blender exports) are turned on reading: every offset, end site and
local translation is rotated by W (the turn taking the file's up to +Y), every local rotation is
conjugated by W (q -> W q W^-1), so world positions become W p and the rest pose stands up too.
The skeleton remembers the file's up (``Skeleton.up``) and the BVH writer turns the motion back,
so what mlmg writes opens the way the user's own files do.

``detect_up`` says which way a library's files have up, from the motion alone: the figure is
taller than it is wide or deep in most frames (the axis), and its lowest joint (a foot) rests
far more than its highest joints (the head, a raised hand) do (the sign). Of the few lowest
joints the slowest counts, so a planted foot is found whatever the other foot does.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np
from scipy.spatial.transform import Rotation

from mlmg.errors import MlmgError
from mlmg.motion.clip import Clip
from mlmg.motion.skeleton import Skeleton, forward_kinematics

UP_AXES = ("y", "z", "x", "-y", "-z", "-x")
_TURNS = {  # the turn taking each file up to +Y, as an exact matrix (a proper rotation: handedness is kept)
    "y": np.eye(3),
    "z": np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0]]),  # -90 degrees about X
    "-z": np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]]),  # +90 degrees about X
    "x": np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1]]),  # +90 degrees about Z
    "-x": np.array([[0, 1, 0], [-1, 0, 0], [0, 0, 1]]),  # -90 degrees about Z
    "-y": np.array([[1, 0, 0], [0, -1, 0], [0, 0, -1]]),  # 180 degrees about X
}
DETECT_FRAMES = 240  # frames per clip looked at to detect the up axis (pairs, for speeds)
DETECT_CLIPS = 64  # clips of a library that vote
LOWEST_SHARE = 0.15  # share of the joints, the lowest, looked at for one at rest


def check_up(up: str) -> str:
    """``up`` if it names an axis mlmg knows, else an MlmgError listing them."""
    if up not in UP_AXES:
        raise MlmgError(f"up axis {up!r} is not one of {', '.join(UP_AXES)}")
    return up


def _turn_skeleton(skeleton: Skeleton, m: np.ndarray, up: str) -> Skeleton:
    ends = tuple(tuple(tuple((np.asarray(site) @ m.T).tolist()) for site in sites) for sites in skeleton.end_sites)
    return replace(skeleton, offsets=skeleton.offsets @ m.T, end_sites=ends, up=up)


def _turn_pose(rotations: np.ndarray, translations: np.ndarray, m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    turn, q = Rotation.from_matrix(m), Rotation.from_quat(rotations.reshape(-1, 4))
    turned = (turn * q * turn.inv()).as_quat().reshape(rotations.shape)
    return turned, translations @ m.T


def to_y_up(clip: Clip, up: str) -> Clip:
    """The clip turned so that its file's ``up`` is +Y (the clip itself if it already is); the
    channel values read from the file are kept, as the file's own numbers to write back."""
    check_up(up)
    if up == clip.skeleton.up:
        return clip
    if clip.skeleton.up != "y":
        raise MlmgError(f"clip {clip.name!r} is already turned from up {clip.skeleton.up!r}")
    turn = _TURNS[up]
    rotations, translations = _turn_pose(clip.rotations, clip.translations, turn)
    return replace(clip, skeleton=_turn_skeleton(clip.skeleton, turn, up), rotations=rotations,
                   translations=translations)  # fmt: skip


def written_up(clip: Clip, up: str) -> Clip:
    """A Y-up clip as a file with ``up`` up has it: the BVH writer turns its motion that way (for
    exporting to a Z-up tool, and for the Z-up libraries the tests and benchmarks make)."""
    check_up(up)
    if clip.skeleton.up != "y":
        raise MlmgError(f"clip {clip.name!r} is already written {clip.skeleton.up!r} up")
    return replace(clip, skeleton=replace(clip.skeleton, up=up), channel_values=None)


def upright(clip: Clip) -> Clip:
    """A lone clip (one shown or plotted on its own) turned Y-up by its own detected up axis; a
    clip of one frame, which has no motion to tell by, is taken as Y-up."""
    return clip if clip.n_frames < 2 else to_y_up(clip, detect_up([clip]))


def file_skeleton(skeleton: Skeleton) -> Skeleton:
    """The skeleton as its file had it: offsets and end sites turned back to the file's up."""
    if skeleton.up == "y":
        return skeleton
    return _turn_skeleton(skeleton, _TURNS[skeleton.up].T, "y")


def file_pose(skeleton: Skeleton, rotations: np.ndarray, translations: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A pose sequence of ``skeleton`` (Y-up inside mlmg) turned back to its file's up."""
    if skeleton.up == "y":
        return rotations, translations
    return _turn_pose(rotations, translations, _TURNS[skeleton.up].T)


def ground_turn(up: str) -> np.ndarray:
    """The (2, 2) matrix taking a point on the ground of files with ``up`` up, written on their two
    other axes in order ((x, z) when Y is up, (x, y) when Z is), to mlmg's ground (x, z): where a
    Z-up user's (5, 2) is inside mlmg, (5, -2)."""
    axis = "xyz".index(check_up(up)[-1])
    others = [i for i in range(3) if i != axis]
    return _TURNS[up][np.ix_([0, 2], others)].astype(np.float64)


def detect_up(clips: Sequence[Clip]) -> str:
    """The up axis of a library's files, voted by frames over its clips (see the module)."""
    moving = [clip for clip in clips if clip.n_frames >= 2]
    if not moving:
        raise MlmgError("cannot detect the up axis without a clip of two frames or more: say which it is (up = ...)")
    voters = moving[:: -(-len(moving) // DETECT_CLIPS)]  # evenly spread over a large library
    sampled = [(_sampled_pairs(clip), clip.n_frames) for clip in voters]  # (pairs, 2, J, 3), weight
    extent = sum(np.median(p[:, 0].max(axis=1) - p[:, 0].min(axis=1), axis=0) * n for p, n in sampled)
    axis = int(np.argmax(extent))
    rest = np.zeros(2)  # how far the slowest of the lowest joints moves per frame, up = +axis and -axis
    for positions, n in sampled:
        step = np.linalg.norm(positions[:, 1] - positions[:, 0], axis=-1)  # (pairs, J)
        low = max(2, round(LOWEST_SHARE * positions.shape[2]))
        for k, sign in enumerate((1.0, -1.0)):
            lowest = np.argsort(sign * positions[:, 0, :, axis], axis=1)[:, :low]
            rest[k] += np.median(np.take_along_axis(step, lowest, axis=1).min(axis=1)) * n
    name = "xyz"[axis]
    return name if rest[0] <= rest[1] else "-" + name


def _sampled_pairs(clip: Clip) -> np.ndarray:
    """World positions (pairs, 2, joints, 3) at up to ``DETECT_FRAMES`` evenly spread frames and
    the frame after each, in the file's own axes. The root joint is left out: in many skeletons
    it is not on the body but on the floor, travelling with it or fixed at the origin; so are a
    game rig's helper joints beside the figure (``Skeleton.figure_weights``), whose chains start
    at the root."""
    n = clip.n_frames
    starts = np.unique(np.linspace(0, n - 2, min(DETECT_FRAMES, n - 1)).astype(np.int64))
    frames = np.stack([starts, starts + 1], axis=1).ravel()
    _, positions = forward_kinematics(clip.skeleton, clip.rotations[frames], clip.translations[frames])
    sk = clip.skeleton
    body = [j for j in range(1, sk.n_joints) if sk.figure_weights[j] > 0] or [0]
    return positions.reshape(starts.size, 2, sk.n_joints, 3)[:, :, body]
