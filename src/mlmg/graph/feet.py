"""The graph's foot data: per-clip foot contacts and the legs' knee limits, found once when a graph
is built (by :mod:`mlmg.motion.feet`) and kept in it: the run time reads a contact per output
frame and never looks at raw positions."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mlmg.motion.clip import Clip
from mlmg.motion.feet import Leg, detect_contacts, find_legs, knee_angles
from mlmg.motion.skeleton import Skeleton


@dataclass(eq=False)
class FootData:
    """``contacts[starts[c] + f, leg]``: leg's toe planted in clip c at frame f; ``knee_range[leg]``
    the smallest and largest interior knee angle (radians) over all frames of all clips."""

    legs: list[Leg]
    contacts: np.ndarray  # (all frames, legs) bool
    starts: np.ndarray  # (clips + 1,) first row of each clip
    knee_range: np.ndarray  # (legs, 2)

    @classmethod
    def from_clips(
        cls, skeleton: Skeleton, clips: Sequence[Clip], positions: Sequence[np.ndarray] | None = None
    ) -> FootData:
        """Contacts and knee limits of ``clips`` (world ``positions`` per clip if already computed)."""
        legs = find_legs(skeleton)
        pos = [c.positions() for c in clips] if positions is None else list(positions)
        starts = np.concatenate([[0], np.cumsum([c.n_frames for c in clips])]).astype(np.int64)
        if not legs:
            return cls(legs, np.zeros((int(starts[-1]), 0), dtype=bool), starts, np.zeros((0, 2)))
        contacts = np.concatenate([detect_contacts(p, skeleton, legs, c.fps) for p, c in zip(pos, clips, strict=True)])
        angles = np.concatenate([knee_angles(p, legs) for p in pos])
        knee_range = np.stack([angles.min(axis=0), angles.max(axis=0)], axis=1)
        return cls(legs, contacts, starts, knee_range)

    def contact(self, clip: int, frame: int) -> np.ndarray:
        """The legs' contacts at a frame of a clip (the frame is clamped into the clip)."""
        row = self.starts[clip] + min(max(frame, 0), int(self.starts[clip + 1] - self.starts[clip]) - 1)
        return self.contacts[row]

    def arrays(self) -> dict[str, np.ndarray]:
        legs = np.array([[leg.hip, leg.knee, leg.ankle, leg.toe] for leg in self.legs], dtype=np.int64)
        return {
            "feet/legs": legs.reshape(-1, 4),
            "feet/contacts": self.contacts.astype(np.uint8),
            "feet/knee_range": self.knee_range,
        }

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray], starts: np.ndarray) -> FootData:
        legs = [Leg(*(int(j) for j in row)) for row in arrays["feet/legs"]]
        return cls(legs, arrays["feet/contacts"].astype(bool), starts, arrays["feet/knee_range"])
