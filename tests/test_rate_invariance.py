"""The same library at 30 and at 120 fps gives the same graph up to resampling: parameters are in
seconds, so `mlmg init` + `mlmg build` of the sample clips and of their 120 fps resample (written as
BVH files, read back as a user's capture) keep the same clips and transitions at the same times."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import SAMPLES

from mlmg.construct.layers import build_multilayer
from mlmg.graph.compare import blend_times, share_matched
from mlmg.graph.multilayer import MultiLayerGraph
from mlmg.motion.bvh import load_bvhs, save_bvh
from mlmg.motion.resample import resample
from mlmg.project import load_project
from mlmg.project.init import write_default_config

pytestmark = pytest.mark.long  # runs first under pytest-xdist (tests/numba_cache.py)


def init_and_build(folder, out) -> MultiLayerGraph:
    [(path, _, _)] = write_default_config(folder, out)
    return build_multilayer(load_project(path))


@pytest.fixture(scope="module")
def both_rates(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("rates")
    fast = tmp / "clips-120fps"
    fast.mkdir()
    files = sorted(SAMPLES.glob("*.bvh"))
    for f, clip in zip(files, load_bvhs(files), strict=True):
        save_bvh(resample(clip, 120.0), fast / f.name)
    return init_and_build(SAMPLES, tmp / "at30.toml"), init_and_build(fast, tmp / "at120.toml")


def test_same_rate_in_frames_and_seconds(both_rates):
    low, high = both_rates
    assert round(low.fps) == 30 and round(high.fps) == 120
    assert (low.window, high.window) == (10, 40) and (low.oms_segment, high.oms_segment) == (10, 40)


def test_same_clips_kept_and_thresholds_at_120_fps(both_rates):
    low, high = both_rates
    for a, b in zip(low.layers, high.layers, strict=True):
        kept_a = set(np.flatnonzero(a.graph.after.coverage > 0).tolist())
        kept_b = set(np.flatnonzero(b.graph.after.coverage > 0).tolist())
        assert kept_a == kept_b, a.name
        assert abs(a.threshold - b.threshold) <= 0.1 * a.threshold, (a.name, a.threshold, b.threshold)


def test_transitions_at_the_same_times_within_a_frame(both_rates):
    """Most transitions of either build have one in the other between the same clips, within one
    30 fps frame at both ends (measured 83-91 %; the rest are minima along flat valleys of the
    distance, where the finer grid settles a little elsewhere)."""
    low, high = both_rates
    frame = 1 / 30 + 1e-6
    for a, b in zip(low.layers, high.layers, strict=True):
        ta, tb = blend_times(low, a), blend_times(high, b)
        assert 0.9 < tb.shape[0] / ta.shape[0] < 1.12, a.name
        assert share_matched(ta, tb, frame) >= 0.8, a.name
        assert share_matched(tb, ta, frame) >= 0.8, a.name


def test_blends_last_as_long_in_seconds_at_120_fps(both_rates):
    """The blend length (blend_length) compares the blend's velocity jump with the motion's own,
    both sampled alike, so it picks about the same seconds at any rate: per layer, the mean blend
    length of the same 200 transitions (matched by their clips and times) agrees within 15 %.
    (Measured 6-9 % longer at 120 fps: these clips are interpolated from 30 fps, so their own
    acceleration comes in spikes at the original frames, which hide a smooth blend less.)"""
    from mlmg.runtime.controller.features import GraphFeatures

    low, high = both_rates
    step = round(high.fps / low.fps)
    for li, layer in enumerate(low.layers):
        slow, fast = low.layers[li].graph.transitions, high.layers[li].graph.transitions
        at_high = {}
        for e in range(fast.src_clip.size):
            key = (int(fast.src_clip[e]), round(fast.src_frame[e] / step), int(fast.dst_clip[e]),
                   round(fast.dst_frame[e] / step))  # fmt: skip
            at_high.setdefault(key, e)
        pairs = []
        for e in range(slow.src_clip.size):
            key = (int(slow.src_clip[e]), int(slow.src_frame[e]), int(slow.dst_clip[e]), int(slow.dst_frame[e]))
            if key in at_high:
                pairs.append((e, at_high[key]))
        pairs = pairs[:: max(1, len(pairs) // 200)]
        assert len(pairs) >= 100, layer.name
        a = np.array([GraphFeatures.of(low).blend_lengths.lead(li, e) for e, _ in pairs]) / low.fps
        b = np.array([GraphFeatures.of(high).blend_lengths.lead(li, e) for _, e in pairs]) / high.fps
        seconds = low.window / low.fps
        assert abs(a.mean() - b.mean()) < 0.15 * (a.mean() + seconds), layer.name
