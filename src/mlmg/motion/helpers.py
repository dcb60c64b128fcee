"""What a library's clips say about the joints beside the figure, for the run time: which joints an
alignment moves (a root that carries root motion, a game rig's helpers that follow the feet), and
which helpers copy a joint of the figure (Unreal's ik_foot_l is foot_l's world transform,
ik_hand_gun the right hand's), so that they stay on it in what the run time composes (the feet
locked, a layer's hands, a blend), as an engine reading them for IK expects.

Both look at up to ``SAMPLED_FRAMES`` frames of a clip, evenly spread: a large library's clips are
memory-mapped, and reading every frame at start-up would read the whole file."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.spatial.transform import Rotation

from mlmg.motion.skeleton import Skeleton, forward_kinematics

SAMPLED_FRAMES = 64  # frames per clip looked at, evenly spread
SAMPLED_CLIPS = 64  # clips of a library compared for copies, evenly spread
MOVE_ANGLE = 1e-9  # 1 - |cos(half the turn)|: a joint turned by more than about 1e-4 rad moves
MOVE_SHIFT = 1e-9  # skeleton units: a joint shifted by more moves
# How close a copy stays to its joint, in position (a share of the figure's reach from the root)
# and rotation (radians). A library resampled to the project's rate interpolates the helper and its
# joint along different chains: 0.4 cm and 0.3 degrees apart for a foot, 1.3 cm and 1.3 degrees
# for a hand at 60 fps. A helper this close moves this little when it is put on its joint.
MATCH_SHARE = 0.01
MATCH_ANGLE = 0.05


def helper_targets(skeleton: Skeleton, rotations: Sequence[np.ndarray], translations: Sequence[np.ndarray]) -> tuple:
    """(helper, joint) pairs, helpers in file order: each joint outside the figure (weight 0 in
    ``Skeleton.figure_weights``) with position channels (so that a file can say where it is) that
    moves and whose world position and rotation are a figure joint's in every compared frame of the
    clips (per clip (F, J, ...))."""
    outside = [j for j in range(1, skeleton.n_joints) if skeleton.figure_weights[j] == 0.0
               and any(c.endswith("position") for c in skeleton.channels[j])]  # fmt: skip
    figure = np.flatnonzero(skeleton.figure_weights > 0.0)
    if not outside or figure.size == 0:
        return ()
    world_r, world_p = [], []
    for c in _spread(len(rotations), SAMPLED_CLIPS):
        frames = _spread(rotations[c].shape[0], SAMPLED_FRAMES)
        r, p = forward_kinematics(skeleton, rotations[c][frames], translations[c][frames])
        world_r.append(r)
        world_p.append(p)
    r, p = np.concatenate(world_r), np.concatenate(world_p)  # (frames, J, 3, 3), (frames, J, 3)
    tolerance = MATCH_SHARE * max(float(skeleton.reach[figure].max()), 1e-9)
    pairs = []
    for h in outside:
        if np.ptp(p[:, h], axis=0).max() <= tolerance:
            continue  # a helper that stands still copies nothing
        near = np.abs(p[:, figure] - p[:, h : h + 1]).max(axis=(0, 2)) <= tolerance
        for j in figure[near]:
            turn = Rotation.from_matrix(np.einsum("fba,fbc->fac", r[:, h], r[:, j])).magnitude()
            if turn.max() <= MATCH_ANGLE:
                pairs.append((h, int(j)))
                break
    return tuple(pairs)


def aligned_joints(skeleton: Skeleton, rotations: Sequence[np.ndarray], translations: Sequence[np.ndarray]) -> tuple:
    """The joints an alignment moves, each with its parent's chain from the root: (joint, chain).

    The topmost joint of the pelvis' chain that moves in the clips (``rotations``,
    ``translations``: per clip (F, J, ...)): the pelvis under a root that stays put (Bandai's), or
    a root that carries the motion (an engine's root motion: the pelvis' ground track). Beside the
    chain above it, a game rig's helper joints that follow the feet and hands (Unreal's ik_foot_l
    under ik_foot_root under the root): the topmost moving joint of each side branch. Joints that
    stand still stay put, so they never jump when one alignment replaces another."""
    chain = skeleton.pelvis_chain
    beside = [c for k, j in enumerate(chain[:-1]) for c in skeleton.children(j) if c != chain[k + 1]]
    looked = np.array(sorted(set(chain[:-1]) | {j for c in beside for j in skeleton.subtree(c)}), dtype=np.int64)
    moving = np.zeros(skeleton.n_joints, dtype=bool)
    if looked.size:
        first_r, first_t = rotations[0][0, looked], translations[0][0, looked]
        for clip_r, clip_t in zip(rotations, translations, strict=True):
            frames = _spread(clip_r.shape[0], SAMPLED_FRAMES)
            r, t = clip_r[frames][:, looked], clip_t[frames][:, looked]
            turned = 1.0 - np.abs(np.einsum("fjc,jc->fj", r, first_r)).min(axis=0) > MOVE_ANGLE  # q and -q alike
            moving[looked] |= turned | (np.abs(t - first_t).max(axis=(0, 2)) > MOVE_SHIFT)
    top = next((k for k, j in enumerate(chain) if moving[j]), len(chain) - 1)
    out = [(chain[top], tuple(chain[:top]))]
    todo = [c for k, j in enumerate(chain[:top]) for c in skeleton.children(j) if c != chain[k + 1]]
    while todo:
        joint = todo.pop(0)
        if moving[joint]:
            out.append((joint, tuple(skeleton.ancestors(joint)[:-1])))
        else:
            todo.extend(skeleton.children(joint))
    return tuple(out)


def pelvis_alone(skeleton: Skeleton) -> tuple:
    """:func:`aligned_joints` for a skeleton without clips: the pelvis, under the joints above it."""
    return ((skeleton.pelvis_chain[-1], skeleton.pelvis_chain[:-1]),)


def _spread(n: int, most: int) -> np.ndarray:
    """Up to ``most`` of the indices 0 .. n - 1, evenly spread, the first and the last included."""
    return np.unique(np.linspace(0, n - 1, min(most, n)).astype(np.int64))
