"""The newest poses that played, in a fixed-size ring: what "download what played" (the viewer)
and ``:save`` (the REPL) write out, without a long session's memory growing."""

from __future__ import annotations

import numpy as np


class Recorder:
    """The last ``capacity`` poses, oldest dropped first. The viewer keeps float32, as it
    streamed them (half the memory; the file holds what the page showed); pages of the ring are
    only touched once a frame lands there."""

    def __init__(self, n_joints: int, capacity: int, dtype: type = np.float32):
        self.rotations = np.zeros((capacity, n_joints, 4), dtype=dtype)
        self.translations = np.zeros((capacity, n_joints, 3), dtype=dtype)
        self.count = 0

    def add(self, rotations: np.ndarray, translations: np.ndarray) -> None:
        i = self.count % len(self.rotations)
        self.rotations[i] = rotations
        self.translations[i] = translations
        self.count += 1

    def poses(self) -> tuple[np.ndarray, np.ndarray]:
        """Recorded rotations and translations in playing order (oldest first), as float64."""
        cap = len(self.rotations)
        order = np.arange(self.count) if self.count <= cap else np.roll(np.arange(cap), -(self.count % cap))
        return self.rotations[order].astype(np.float64), self.translations[order].astype(np.float64)
