"""The columnar transition table of one layer: every edge with its alignment and cost."""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

SINGLE = ("rms", "theta", "x0", "z0")  # stored in float32, held in float64


@dataclass
class TransitionTable:
    """Columnar transitions: leave ``src_clip`` at ``src_frame``, blend ``window`` frames into
    ``dst_clip`` from ``dst_frame``, then play on from ``dst_frame + window``."""

    src_clip: np.ndarray
    src_frame: np.ndarray
    dst_clip: np.ndarray
    dst_frame: np.ndarray
    rms: np.ndarray
    theta: np.ndarray
    x0: np.ndarray
    z0: np.ndarray
    cost: np.ndarray

    @property
    def size(self) -> int:
        return int(self.src_clip.size)

    def subset(self, mask: np.ndarray) -> TransitionTable:
        return TransitionTable(**{f.name: getattr(self, f.name)[mask] for f in fields(self)})

    def arrays(self) -> dict[str, np.ndarray]:
        """The columns as stored: distances and alignments in float32 (they are computed to that
        precision), the cost in float64."""
        return {f.name: getattr(self, f.name).astype(np.float32) if f.name in SINGLE else getattr(self, f.name)
                for f in fields(self)}

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray]) -> TransitionTable:
        return cls(**{f.name: np.asarray(arrays[f.name], dtype=np.float64) if f.name in SINGLE
                      else np.asarray(arrays[f.name]) for f in fields(cls)})

    @classmethod
    def concat(cls, tables: list[TransitionTable]) -> TransitionTable:
        return cls(**{f.name: np.concatenate([getattr(t, f.name) for t in tables]) for f in fields(cls)})
