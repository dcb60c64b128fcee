"""Transition frames, made on demand from a stored edge (thesis 4.2.3.2): the graph keeps no
blended frames, only the alignment, and the frames are cached once made.

The root motion is blended in world space at the pelvis: in files whose root joint stands still
(Bandai's) the pelvis carries the trajectory, and blending the root's transform and the pelvis'
local translation separately would swing the body along an arc.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from mlmg.motion import quat
from mlmg.motion.helpers import pelvis_alone
from mlmg.motion.skeleton import Skeleton


@lru_cache(maxsize=64)
def source_weights(window: int) -> np.ndarray:
    """The smooth weight of the source clip: 1 before the blend, 0 after; C2 at both ends (the
    quintic smootherstep), so a blend starts and ends without a jump in acceleration."""
    p = (np.arange(window) + 1.0) / (window + 1.0)
    return 1 - p**3 * (p * (6 * p - 15) + 10)


def align_root(
    skeleton: Skeleton,
    rotations: np.ndarray,
    translations: np.ndarray,
    theta: float,
    x0: float,
    z0: float,
    moved: tuple | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """A pose sequence (F, J, ...) moved by an alignment: the body turned about +Y by theta,
    then shifted by (x0, 0, z0).

    The move is applied to the world transform of each of the ``moved`` joints
    (``MultiLayerGraph.aligned_joints``; by default the pelvis): the joints above them (a root joint that
    stays put while the pelvis carries the motion) keep their own values, so they never jump when
    one alignment replaces another. Where the pelvis is the root, this is simply the root's
    transform.
    """
    rotations = rotations.copy()
    translations = translations.copy()
    if moved is None:
        moved = pelvis_alone(skeleton)
    shift = np.array([x0, 0.0, z0])
    for joint, above in moved:  # no moved joint is above another, so each parent is as it came
        if not above:
            rotations[:, joint] = quat.multiply(quat.about_y(theta), rotations[:, joint])
            translations[:, joint] = quat.rotate_y(theta, translations[:, joint]) + shift
            continue
        q_parent, p_parent = _chain_world(skeleton, above, rotations, translations)
        r_parent = quat.to_matrix(q_parent)
        q_world = quat.multiply(quat.about_y(theta), quat.multiply(q_parent, rotations[:, joint]))
        p_world = quat.rotate_y(theta, p_parent + np.einsum("fab,fb->fa", r_parent, translations[:, joint])) + shift
        rotations[:, joint] = quat.multiply(quat.conjugate(q_parent), q_world)
        translations[:, joint] = np.einsum("fba,fb->fa", r_parent, p_world - p_parent)
    return rotations, translations


def _chain_world(
    skeleton: Skeleton, chain: tuple[int, ...], rotations: np.ndarray, translations: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """World quaternion and position of the last joint of ``chain`` (root first)."""
    q = rotations[:, chain[0]]
    p = translations[:, chain[0]]
    for j in chain[1:]:
        p = p + np.einsum("fab,fb->fa", quat.to_matrix(q), translations[:, j])
        q = quat.multiply(q, rotations[:, j])
    return q, p


def _put_pelvis(
    skeleton: Skeleton,
    chain: tuple[int, ...],
    rot: np.ndarray,
    trans: np.ndarray,
    q_world: np.ndarray,
    p_world: np.ndarray,
) -> None:
    """Give the pelvis the local transform that puts it at (q_world, p_world) under the joints
    above it as they are blended (in place): a root that stands still is the same on both sides,
    and a root that carries the motion blends with the figure."""
    above, pelvis = chain[:-1], chain[-1]
    q_parent, p_parent = _chain_world(skeleton, above, rot, trans)
    rot[:, pelvis] = quat.multiply(quat.conjugate(q_parent), q_world)
    trans[:, pelvis] = np.einsum("fba,fb->fa", quat.to_matrix(q_parent), p_world - p_parent)


def blend_poses(
    skeleton: Skeleton,
    src_rot: np.ndarray,
    src_trans: np.ndarray,
    dst_rot: np.ndarray,
    dst_trans: np.ndarray,
    *,
    world_pelvis: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """Blend two aligned pose windows (k, J, ...) from all-source to all-destination.

    Local rotations are slerped and local translations lerped with the smooth source weight
    (:func:`source_weights`); with ``world_pelvis`` (whole-body transitions) the pelvis is
    blended in world space and written back under the joints above it as they are blended.
    """
    k = src_rot.shape[0]
    w_dst = 1.0 - source_weights(k)
    rot = quat.slerp(src_rot, dst_rot, w_dst[:, None])
    trans = src_trans + (dst_trans - src_trans) * w_dst[:, None, None]
    chain = skeleton.pelvis_chain
    if world_pelvis and len(chain) > 1:
        q_src, p_src = _chain_world(skeleton, chain, src_rot, src_trans)
        q_dst, p_dst = _chain_world(skeleton, chain, dst_rot, dst_trans)
        q_world = quat.slerp(q_src, q_dst, w_dst)
        p_world = p_src + (p_dst - p_src) * w_dst[:, None]
        _put_pelvis(skeleton, chain, rot, trans, q_world, p_world)
    return rot, trans


def spring_offsets(offset: np.ndarray, velocity: np.ndarray, k: int, dt: float, halflife: float) -> np.ndarray:
    """(k, ...) an offset and its velocity decayed together by a critically damped spring.

    x(t) = (x0 + (v0 + y x0) t) exp(-y t), y = 2 ln 2 / halflife: the output starts on the source
    with the source's velocity and settles on the destination without overshoot. The last 60 % of
    the window also taper what is left to exactly zero, so the blend hands over to plain playback
    with no step (measured on 150 sample transitions: a shorter taper leaves a kink at the end, a
    longer one moves the first frame off the source)."""
    t = np.arange(k) * dt
    y = 2.0 * np.log(2.0) / halflife
    shape = (k,) + (1,) * offset.ndim
    t, decay = t.reshape(shape), np.exp(-y * t).reshape(shape)
    u = np.clip((k - 1 - np.arange(k)) / max(round(0.6 * k), 1), 0.0, 1.0)
    taper = (u * u * (3.0 - 2.0 * u)).reshape(shape)
    return (offset + (velocity + y * offset) * t) * decay * taper


def inertialize_poses(
    skeleton: Skeleton,
    src_rot: np.ndarray,
    src_trans: np.ndarray,
    dst_rot: np.ndarray,
    dst_trans: np.ndarray,
    *,
    world_pelvis: bool = True,
    dt: float = 1.0 / 30.0,
    halflife: float = 0.15,
) -> tuple[np.ndarray, np.ndarray]:
    """Inertialization: play the destination from the first frame, carrying the difference between
    the source and the destination (pose and velocity at the switch), which a critically damped
    spring decays (:func:`spring_offsets`, ``halflife`` in seconds). Only the source's first two
    frames matter, so two motions never overlap (no ghosting of a step that is half one clip and
    half the other), and the velocity does not jump where the blend starts.

    Arguments as for ``blend_poses``; the windows are (k, J, ...), aligned, k >= 2.
    """
    k = dst_rot.shape[0]

    def rotation_offsets(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
        """(k, ..., 4) left offsets that turn dst into src at the switch, then fade."""
        x0 = quat.to_rotvec(quat.multiply(src[0], quat.conjugate(dst[0])))
        v_src = quat.to_rotvec(quat.multiply(src[1], quat.conjugate(src[0])))
        v_dst = quat.to_rotvec(quat.multiply(dst[1], quat.conjugate(dst[0])))
        return quat.from_rotvec(spring_offsets(x0, (v_src - v_dst) / dt, k, dt, halflife))

    rot = quat.multiply(rotation_offsets(src_rot, dst_rot), dst_rot)
    v_trans = (src_trans[1] - src_trans[0]) - (dst_trans[1] - dst_trans[0])
    trans = dst_trans + spring_offsets(src_trans[0] - dst_trans[0], v_trans / dt, k, dt, halflife)
    chain = skeleton.pelvis_chain
    if world_pelvis and len(chain) > 1:
        q_src, p_src = _chain_world(skeleton, chain, src_rot[:2], src_trans[:2])
        q_dst, p_dst = _chain_world(skeleton, chain, dst_rot, dst_trans)
        q_world = quat.multiply(rotation_offsets(q_src, q_dst), q_dst)
        v_world = (p_src[1] - p_src[0]) - (p_dst[1] - p_dst[0])
        p_world = p_dst + spring_offsets(p_src[0] - p_dst[0], v_world / dt, k, dt, halflife)
        _put_pelvis(skeleton, chain, rot, trans, q_world, p_world)
    return rot, trans
