"""Window pairs: the scan's candidate transitions as one table of columns, one row per unordered
pair of windows, with the distance between them and the alignment that joins them."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Self

import numpy as np


@dataclass
class WindowPairs:
    """Window (clip_a, frame_a) ~ window (clip_b, frame_b) at RMS distance ``rms``;
    ``(theta, x0, z0)`` maps window b onto window a (:mod:`mlmg.motion.alignment`), and its
    inverse maps a onto b. Clip indices are the scan's own (its list of clips) until
    :meth:`in_clips` renumbers them."""

    clip_a: np.ndarray
    frame_a: np.ndarray
    clip_b: np.ndarray
    frame_b: np.ndarray
    rms: np.ndarray
    theta: np.ndarray
    x0: np.ndarray
    z0: np.ndarray

    @property
    def size(self) -> int:
        return int(self.rms.size)

    def subset(self, mask: np.ndarray) -> Self:
        """The rows ``mask`` selects (a boolean mask or indices), every column alike."""
        return type(self)(**{f.name: getattr(self, f.name)[mask] for f in dataclasses.fields(self)})

    def in_clips(self, clips: np.ndarray) -> Self:
        """The same pairs with clip i renamed ``clips[i]`` (a layer's members: project indices)."""
        return dataclasses.replace(self, clip_a=clips[self.clip_a], clip_b=clips[self.clip_b])
