"""Pose kernels (numba) shared by the stepping kernels and the Python code: the world transform
down a joint chain, the move of a pose by a planar alignment at the joints it moves (the same maths
as ``blend.align_root``, the numpy reference, one pose at a time), and a rig's helpers put on the
joints they copy."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from mlmg.motion.helpers import pelvis_alone
from mlmg.motion.quat_jit import about_y, matrix_rotate, qmul
from mlmg.motion.skeleton import Skeleton


@njit(cache=True)
def _chain_world(rot, trans, chain, n):  # noqa: ANN001, ANN202 - blend._chain_world of one pose
    q = (rot[chain[0], 0], rot[chain[0], 1], rot[chain[0], 2], rot[chain[0], 3])
    p = (trans[chain[0], 0], trans[chain[0], 1], trans[chain[0], 2])
    for i in range(1, n):
        j = chain[i]
        o = matrix_rotate(q[0], q[1], q[2], q[3], trans[j, 0], trans[j, 1], trans[j, 2], False)
        p = (p[0] + o[0], p[1] + o[1], p[2] + o[2])
        q = qmul(q[0], q[1], q[2], q[3], rot[j, 0], rot[j, 1], rot[j, 2], rot[j, 3])
    return q, p


@njit(cache=True)
def align_root_pose(rot, trans, moved, th, x, z):  # noqa: ANN001, ANN201 - blend.align_root of one pose, in place
    """``moved``: the rows of :func:`moved_rows` (joint, its parent chain's length, the chain)."""
    turn = about_y(th)
    c, s = math.cos(th), math.sin(th)
    for i in range(moved.shape[0]):
        joint, n = moved[i, 0], moved[i, 1]
        q = (rot[joint, 0], rot[joint, 1], rot[joint, 2], rot[joint, 3])
        p = (trans[joint, 0], trans[joint, 1], trans[joint, 2])
        if n == 0:  # the root: its local transform is its world one
            rot[joint, 0], rot[joint, 1], rot[joint, 2], rot[joint, 3] = qmul(
                turn[0], turn[1], turn[2], turn[3], q[0], q[1], q[2], q[3]
            )
            trans[joint, 0], trans[joint, 2] = c * p[0] + s * p[2] + x, -s * p[0] + c * p[2] + z
            continue
        qp, pp = _chain_world(rot, trans, moved[i, 2:], n)
        q = qmul(qp[0], qp[1], qp[2], qp[3], q[0], q[1], q[2], q[3])
        o = matrix_rotate(qp[0], qp[1], qp[2], qp[3], p[0], p[1], p[2], False)
        p = (pp[0] + o[0], pp[1] + o[1], pp[2] + o[2])
        q = qmul(turn[0], turn[1], turn[2], turn[3], q[0], q[1], q[2], q[3])
        p = (c * p[0] + s * p[2] + x, p[1], -s * p[0] + c * p[2] + z)
        rot[joint, 0], rot[joint, 1], rot[joint, 2], rot[joint, 3] = qmul(
            -qp[0], -qp[1], -qp[2], qp[3], q[0], q[1], q[2], q[3]
        )
        trans[joint, 0], trans[joint, 1], trans[joint, 2] = matrix_rotate(
            qp[0], qp[1], qp[2], qp[3], p[0] - pp[0], p[1] - pp[1], p[2] - pp[2], True
        )


@njit(cache=True)
def _align_frames(rot, trans, moved, th, x, z):  # noqa: ANN001, ANN202
    for f in range(rot.shape[0]):
        align_root_pose(rot[f], trans[f], moved, th, x, z)


def moved_rows(skeleton: Skeleton, moved: tuple | None = None) -> np.ndarray:
    """``MultiLayerGraph.aligned_joints`` (by default the pelvis alone) as the int64 rows the
    kernels read: the joint, its parent chain's length, the chain from the root (padded)."""
    if moved is None:
        moved = pelvis_alone(skeleton)
    rows = np.zeros((len(moved), 2 + max(1, max(len(above) for _, above in moved))), dtype=np.int64)
    for i, (joint, above) in enumerate(moved):
        rows[i, :2] = joint, len(above)
        rows[i, 2 : 2 + len(above)] = above
    return rows


@njit(cache=True)
def follow_helpers(rot, trans, rows):  # noqa: ANN001, ANN201 - one pose, in place
    """Put each helper on its joint (``follow_rows``), in file order, so a helper under another
    (ik_hand_l under ik_hand_gun) is placed under its parent's new place."""
    depth = (rows.shape[1] - 3) // 2
    for i in range(rows.shape[0]):
        helper, n_parent, n_target = rows[i, 0], rows[i, 1], rows[i, 2]
        qt, pt = _chain_world(rot, trans, rows[i, 3 + depth :], n_target)
        qp, pp = _chain_world(rot, trans, rows[i, 3:], n_parent)
        rot[helper, 0], rot[helper, 1], rot[helper, 2], rot[helper, 3] = qmul(
            -qp[0], -qp[1], -qp[2], qp[3], qt[0], qt[1], qt[2], qt[3]
        )
        trans[helper, 0], trans[helper, 1], trans[helper, 2] = matrix_rotate(
            qp[0], qp[1], qp[2], qp[3], pt[0] - pp[0], pt[1] - pp[1], pt[2] - pp[2], True
        )


def follow_rows(skeleton: Skeleton, pairs: tuple) -> np.ndarray:
    """``MultiLayerGraph.helper_targets`` as the int64 rows ``follow_helpers`` reads: the helper,
    its parent chain's and its joint's chain's lengths, then both chains from the root (padded)."""
    chains = [(skeleton.ancestors(h)[:-1], skeleton.ancestors(j)) for h, j in pairs]
    depth = max([1] + [max(len(a), len(b)) for a, b in chains])
    rows = np.zeros((len(pairs), 3 + 2 * depth), dtype=np.int64)
    for i, ((h, _), (above, target)) in enumerate(zip(pairs, chains, strict=True)):
        rows[i, :3] = h, len(above), len(target)
        rows[i, 3 : 3 + len(above)] = above
        rows[i, 3 + depth : 3 + depth + len(target)] = target
    return rows


def align_root_frames(
    skeleton: Skeleton, rotations: np.ndarray, translations: np.ndarray, theta: float, x0: float, z0: float,
    moved: tuple | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """``blend.align_root`` of a pose sequence (F, J, ...), in one fused loop (new arrays)."""
    rotations = np.array(rotations, dtype=np.float64)
    translations = np.array(translations, dtype=np.float64)
    _align_frames(rotations, translations, moved_rows(skeleton, moved), float(theta), float(x0), float(z0))
    return rotations, translations
