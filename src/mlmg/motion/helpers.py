"""A game rig's helper joints that copy a joint of the figure (Unreal's ik_foot_l is foot_l's world
transform, ik_hand_gun the right hand's): found in the clips, so the run time can keep them on their
joints in what it composes (the feet locked, a layer's hands, a blend), as an engine reading them
for IK expects."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.spatial.transform import Rotation

from mlmg.motion.skeleton import Skeleton, forward_kinematics

SAMPLED_FRAMES = 64  # frames per clip compared, evenly spread
SAMPLED_CLIPS = 64  # clips of a library compared, evenly spread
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
    picks = np.unique(np.linspace(0, len(rotations) - 1, min(SAMPLED_CLIPS, len(rotations))).astype(np.int64))
    world_r, world_p = [], []
    for c in picks:
        n = rotations[c].shape[0]
        frames = np.unique(np.linspace(0, n - 1, min(SAMPLED_FRAMES, n)).astype(np.int64))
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
