"""Splice corrections for a body part played over another clip's body (after Heck, Kovar &
Gleicher 2006, "Splicing upper-body actions with locomotion"), computed per clip once.

- Posture: a part keeps its orientation relative to where the body is heading, not relative to
  the pelvis it now sits on (a walking pelvis twists every step; the part's own clip had a
  different pelvis under it). Heading is the pelvis' yaw, smoothed over about a second.
- Timing: a periodic part (a swinging arm) plays at the rate that makes its rhythm match the
  parent's (periods from the autocorrelation of the pelvis' height).
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import cached_property

import numpy as np
from scipy.ndimage import uniform_filter1d
from scipy.spatial.transform import Rotation

from mlmg.motion import quat
from mlmg.motion.clip import Clip
from mlmg.motion.skeleton import with_ancestors, world_transforms

HEADING_SMOOTHING_SECONDS = 1.0
MIN_PERIOD_SECONDS, MAX_PERIOD_SECONDS = 0.3, 3.0
PERIODIC_CORRELATION = 0.5


# forward kinematics runs over this many frames of clips end to end at a time: one pass per chunk
# instead of one per clip (thousands on a large library), in bounded memory
FK_CHUNK_FRAMES = 16_384


class ClipRhythm:
    """Per-frame smoothed heading, the world rotations of a few joints (the pelvis and the
    layers' roots), and the gait period, of one clip. Only those are kept: every joint's world
    transforms of a large library would take gigabytes. Made by :func:`clip_rhythms`."""

    def __init__(self, clip: Clip, quats: np.ndarray, column: dict[int, int], height: np.ndarray):
        self.clip = clip
        self.pelvis = clip.skeleton.pelvis()
        self._quats = quats  # (F, kept joints, 4)
        self._column = column
        self._height = height

    def world_quats(self, joint: int) -> np.ndarray:
        """World rotations (F, 4) of ``joint`` (the pelvis or one given at construction)."""
        return self._quats[:, self._column[joint]]

    @cached_property
    def heading(self) -> np.ndarray:
        """Smoothed yaw (radians) of the pelvis per frame."""
        yaw = np.unwrap(quat.yaw(self.world_quats(self.pelvis)))
        size = max(1, int(round(HEADING_SMOOTHING_SECONDS * self.clip.fps)))
        return uniform_filter1d(yaw, size=size, mode="nearest")

    @cached_property
    def period(self) -> float | None:
        """Frames per cycle of the pelvis' bob, or None if the clip is not periodic."""
        height = self._height - self._height.mean()
        lo = int(MIN_PERIOD_SECONDS * self.clip.fps)
        hi = min(int(MAX_PERIOD_SECONDS * self.clip.fps), height.size // 2)
        if hi <= lo or not np.any(height):
            return None
        energy = np.dot(height, height)
        corr = np.array([np.dot(height[:-lag], height[lag:]) / energy for lag in range(lo, hi)])
        peaks = [i for i in range(1, corr.size - 1) if corr[i] >= corr[i - 1] and corr[i] >= corr[i + 1]]
        good = [i for i in peaks if corr[i] > PERIODIC_CORRELATION]
        return float(lo + good[0]) if good else None


def clip_rhythms(clips: Sequence[Clip], joints: Sequence[int] = ()) -> list[ClipRhythm]:
    """The rhythms of ``clips`` (of one skeleton) with the world rotations of the pelvis and
    ``joints``: forward kinematics over consecutive clips' frames together, a chunk at a time."""
    if not clips:
        return []
    skeleton = clips[0].skeleton
    pelvis = skeleton.pelvis()
    kept = sorted({pelvis, *(int(j) for j in joints)})
    column = {joint: i for i, joint in enumerate(kept)}
    chain = with_ancestors(skeleton, kept)
    rows = [chain.index(j) for j in kept]  # the kept joints among those forward kinematics makes
    rhythms: list[ClipRhythm] = []
    first = 0
    while first < len(clips):
        last, frames = first + 1, clips[first].n_frames
        while last < len(clips) and frames + clips[last].n_frames <= FK_CHUNK_FRAMES:
            frames += clips[last].n_frames
            last += 1
        chunk = clips[first:last]
        rotations = np.concatenate([c.rotations for c in chunk])
        translations = np.concatenate([c.translations for c in chunk])
        world_rot, world_pos = world_transforms(skeleton, rotations, translations, chain)
        quats = Rotation.from_matrix(world_rot[:, rows].reshape(-1, 3, 3)).as_quat().reshape(frames, len(kept), 4)
        height = world_pos[:, rows[column[pelvis]], 1].copy()
        start = 0
        for c in chunk:
            end = start + c.n_frames
            rhythms.append(ClipRhythm(c, quats[start:end], column, height[start:end]))
            start = end
        first = last
    return rhythms


def timing_rate(child: ClipRhythm, parent: ClipRhythm, low: float, high: float) -> float:
    """The child's playback rate that makes its rhythm follow the parent's (1 if either is not
    periodic, or the rate would leave [low, high])."""
    if child.period is None or parent.period is None:
        return 1.0
    rate = child.period / parent.period
    return rate if low <= rate <= high else 1.0


def posture_rotation(
    child: ClipRhythm,
    child_frame: int,
    root_joint: int,
    attach_world_now: np.ndarray,
    parent_heading_now: float,
) -> np.ndarray:
    """The layer root's new local rotation: its world orientation relative to its own clip's
    heading, carried over to the parent's heading, expressed under the parent's attachment."""
    world_in_clip = child.world_quats(root_joint)[child_frame]
    turn = quat.about_y(parent_heading_now - child.heading[child_frame])
    world_now = quat.multiply(turn, world_in_clip)
    return quat.multiply(quat.conjugate(attach_world_now), world_now)
