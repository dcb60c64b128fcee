"""Inertialization starts on the source with the source's velocity and ends on the destination."""

from __future__ import annotations

import numpy as np

from mlmg.motion.skeleton import forward_kinematics
from mlmg.runtime.blend import align_root, inertialize_poses, spring_offsets


def test_spring_starts_with_the_offset_and_its_velocity_and_ends_at_zero():
    x0, v0 = np.array([3.0, -1.0]), np.array([20.0, 5.0])
    x = spring_offsets(x0, v0, 10, 1 / 30, halflife=0.15)
    np.testing.assert_allclose(x[0], x0)
    np.testing.assert_allclose(x[-1], 0.0, atol=1e-12)
    fine = spring_offsets(x0, v0, 1000, 1e-5, halflife=0.15)  # the curve leaves at v0
    np.testing.assert_allclose((fine[1] - fine[0]) / 1e-5, v0, rtol=1e-3)


def test_an_inertialized_transition_is_continuous_with_both_clips(sample_graph):
    g, k = sample_graph, sample_graph.window
    t = g.layers[g.root_layer].graph.transitions
    e = int(np.argmin(np.abs(t.rms - np.median(t.rms))))
    a, b = g.clips[t.src_clip[e]], g.clips[t.dst_clip[e]]
    i, j = int(t.src_frame[e]), int(t.dst_frame[e])
    dst_r, dst_t = align_root(
        g.skeleton, b.rotations[j : j + k], b.translations[j : j + k], t.theta[e], t.x0[e], t.z0[e]
    )
    rot, trans = inertialize_poses(
        g.skeleton, a.rotations[i : i + k], a.translations[i : i + k], dst_r, dst_t, dt=1 / g.fps
    )
    _, blended = forward_kinematics(g.skeleton, rot, trans)
    _, src = forward_kinematics(g.skeleton, a.rotations[i : i + k], a.translations[i : i + k])
    _, dst = forward_kinematics(g.skeleton, dst_r, dst_t)
    np.testing.assert_allclose(blended[0], src[0], atol=1e-6)  # the first frame is the source's
    np.testing.assert_allclose(blended[-1], dst[-1], atol=1e-6)  # the last is the destination's
    step = np.linalg.norm((blended[1] - blended[0]) - (src[1] - src[0]), axis=-1).mean()
    pose_gap = np.linalg.norm(src[1] - dst[1], axis=-1).mean()
    assert step < 0.2 * pose_gap  # the velocity follows the source's: the gap closes gradually
