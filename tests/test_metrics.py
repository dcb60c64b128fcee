"""The velocity-jump statistics of mlmg.runtime.metrics on real clips."""

from __future__ import annotations

import numpy as np
from conftest import SAMPLES

import mlmg
from mlmg.runtime.blend import blend_poses
from mlmg.runtime.metrics import blend_jumps, evaluate, velocity_jumps


def _clip(kind: str) -> mlmg.Clip:
    return mlmg.load_bvh(SAMPLES / f"dataset-1_{kind}_001.bvh")


def test_stretches_marked_blended_but_played_as_captured_score_as_their_surroundings():
    """No blend, no excess: a walk and a standing clip with 10-frame stretches marked as blends
    (measured: 1.01 and 0.90)."""
    for kind in ("walk_normal", "bye_normal"):
        clip = _clip(kind)
        mask = np.zeros(clip.n_frames, dtype=bool)
        for start in range(20, clip.n_frames - 30, 40):
            mask[start : start + 10] = True
        inside, around = blend_jumps(velocity_jumps(clip.positions(), clip.fps), mask)
        assert around > 0 and 0.8 < inside / around < 1.2


def test_a_cross_fade_between_two_poses_of_a_standing_clip_shows_in_blends_not_at_its_boundaries():
    """A C2 cross-fade is smooth at its ends and accelerates inside: the boundary statistic hardly
    sees it (measured 1.09x), the blend's own frames do (1.86x the motion beside them)."""
    clip, k, i, j = _clip("bye_normal"), 10, 60, 20
    rot, trans = blend_poses(
        clip.skeleton, clip.rotations[i : i + k], clip.translations[i : i + k],
        clip.rotations[j : j + k], clip.translations[j : j + k],
    )  # fmt: skip
    rot = np.concatenate([clip.rotations[i - 30 : i], rot, clip.rotations[j + k : j + k + 30]])
    trans = np.concatenate([clip.translations[i - 30 : i], trans, clip.translations[j + k : j + k + 30]])
    mask = np.zeros(rot.shape[0], dtype=bool)
    mask[30 : 30 + k] = True
    m = evaluate(clip.skeleton, rot, trans, clip.fps, [1.0], [30, 30 + k], mask)
    assert m.velocity_jump_boundary < 1.2 * m.velocity_jump_elsewhere
    assert m.velocity_jump_in_blends > 1.6 * m.velocity_jump_around_blends


def test_a_blend_without_motion_on_both_sides_is_left_out():
    clip = _clip("walk_normal")
    jumps = velocity_jumps(clip.positions(), clip.fps)
    mask = np.zeros(clip.n_frames, dtype=bool)
    mask[:10] = True  # the output's first frames: nothing before them to compare with
    assert blend_jumps(jumps, mask) == (0.0, 0.0)
    mask[100:110] = True
    inside, around = blend_jumps(jumps, mask)
    assert np.isclose(inside, jumps[98:110].mean()) and around > 0  # frames 99..110 are moved by the blend of 100..109
