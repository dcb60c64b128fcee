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
from scipy.spatial.transform import Rotation

from mlmg.motion import quat
from mlmg.motion.alignment import smoothed_heading
from mlmg.motion.clip import Clip
from mlmg.motion.skeleton import with_ancestors, world_transforms

MIN_PERIOD_SECONDS, MAX_PERIOD_SECONDS = 0.3, 3.0
PERIODIC_CORRELATION = 0.5


class ClipRhythm:
    """Per-frame smoothed heading, the world rotations of a few joints (the pelvis and
    ``joints``: the layers' roots), and the gait period, of one clip. Only those are kept: every
    joint's world transforms of a large library would take gigabytes."""

    def __init__(self, clip: Clip, joints: Sequence[int] = ()):
        self.clip = clip
        self.pelvis = clip.skeleton.pelvis()
        kept = sorted({self.pelvis, *(int(j) for j in joints)})
        chain = with_ancestors(clip.skeleton, kept)
        rows = [chain.index(j) for j in kept]  # the kept joints among those forward kinematics makes
        world_rot, world_pos = world_transforms(clip.skeleton, clip.rotations, clip.translations, chain)
        n = clip.n_frames
        self._quats = Rotation.from_matrix(world_rot[:, rows].reshape(-1, 3, 3)).as_quat().reshape(n, len(kept), 4)
        self._column = {joint: i for i, joint in enumerate(kept)}
        self._height = world_pos[:, rows[self._column[self.pelvis]], 1].copy()

    def world_quats(self, joint: int) -> np.ndarray:
        """World rotations (F, 4) of ``joint`` (the pelvis or one given at construction)."""
        return self._quats[:, self._column[joint]]

    @cached_property
    def heading(self) -> np.ndarray:
        """Smoothed yaw (radians) of the pelvis per frame."""
        return smoothed_heading(quat.yaw(self.world_quats(self.pelvis)), self.clip.fps)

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
