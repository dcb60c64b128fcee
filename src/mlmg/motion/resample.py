"""Resampling a clip to another frame rate: rotations by quaternion slerp, translations linearly.

A project plays at one rate, so clips captured at another are resampled once when the project
loads; parameters given in seconds then mean the same motion at any capture rate.
"""

from __future__ import annotations

import numpy as np

from mlmg.errors import BVHError
from mlmg.motion import quat
from mlmg.motion.clip import Clip

# the frame rates mlmg reads (a BVH's 'Frame Time', a graph file's clips, a config's fps): far
# outside any capture, and what keeps every frame count and per-frame step finite
MIN_FPS = 1.0
MAX_FPS = 10_000.0
MAX_UPSAMPLE = 8.0  # a project rate at most this many times a clip's own: more invents nearly every frame
RATE_TOLERANCE = 1e-4  # relative: "Frame Time: 0.00833333" is 120 fps, not a rate to resample to


def same_rate(a: float, b: float) -> bool:
    """Whether two frame rates are the same rate written with different rounding."""
    return abs(a - b) <= RATE_TOLERANCE * max(a, b)


def nominal_rate(fps: float) -> float:
    """The whole number a rate read from a rounded frame time stands for (30.00003 -> 30)."""
    return float(round(fps)) if same_rate(fps, round(fps)) else float(fps)


def frames_at(n_frames: int, clip_fps: float, fps: float) -> int:
    """How many frames ``n_frames`` at ``clip_fps`` become at ``fps`` (what ``resample`` makes)."""
    return n_frames if same_rate(clip_fps, fps) else max(1, round(n_frames * fps / nominal_rate(clip_fps)))


def resample(clip: Clip, fps: float) -> Clip:
    """The clip at ``fps`` for the same length of time (n frames at r fps last n / r s), vectorized.

    Output frame f is the pose at time f / fps, between the two source frames around it; past the
    last source frame (the last 3 frames of a 30 -> 120 fps resample) the last pose holds. Counting
    time this way, a window of k frames, its blend and a clip's last window start are the same
    seconds at any rate. The result has no stored channel values (they were not read from a file).
    """
    if not fps > 0:
        raise BVHError(f"cannot resample to {fps!r} fps: a frame rate must be positive", clip.source or clip.name)
    if same_rate(clip.fps, fps):
        return clip
    rate = nominal_rate(clip.fps)
    n_out = frames_at(clip.n_frames, clip.fps, fps)
    src = np.minimum(np.arange(n_out) * (rate / fps), clip.n_frames - 1)  # source frame of each output frame
    lo = np.floor(src).astype(np.int64)
    hi = np.minimum(lo + 1, clip.n_frames - 1)
    t = (src - lo)[:, None]  # (n_out, 1): one weight per frame, for every joint
    rotations = quat.slerp(clip.rotations[lo], clip.rotations[hi], t)
    translations = clip.translations[lo] + t[..., None] * (clip.translations[hi] - clip.translations[lo])
    return Clip(
        skeleton=clip.skeleton,
        rotations=rotations,
        translations=translations,
        fps=float(fps),
        name=clip.name,
        tags=clip.tags,
        source=clip.source,
    )
