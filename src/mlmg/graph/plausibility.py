"""How plausible a part's clip looks over a parent's clip: per measured (parent clip, part clip)
pair, how deep the composed body goes into itself, a hand into the torso or head, and a joint
below the floor (made by :mod:`mlmg.construct.plausibility`), with the bound over which a depth
flags the pair. The run time avoids flagged pairs (``runtime/controller/requests.py``)."""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

# what each depth column measures, in the skeleton's length unit
MEASURES = ("penetration", "hand", "floor")
MEASURE_WORDS = {
    "penetration": "a bone into the body",
    "hand": "a hand into the torso or head",
    "floor": "a joint below the floor",
}


@dataclass(eq=False)
class Plausibility:
    """One layer's measured pairs (``pairs[0]`` the parent layer's clip, ``pairs[1]`` this
    layer's), their ``depths`` (pairs, measures) and the ``bounds`` (measures) a depth may reach
    before the pair is flagged; ``samples`` frames of each clip were composed."""

    pairs: np.ndarray  # (2, M) int
    depths: np.ndarray  # (M, len(MEASURES)) float, >= 0
    bounds: np.ndarray  # (len(MEASURES),) float, > 0
    samples: int
    n_clips: int

    @property
    def ratios(self) -> np.ndarray:
        """Per pair, each depth over its bound (M, measures): above 1 is flagged."""
        return self.depths / self.bounds

    @property
    def flagged(self) -> np.ndarray:
        """Per pair, whether any depth is over its bound."""
        return (self.ratios > 1.0).any(axis=1)

    @functools.cached_property
    def badness(self) -> np.ndarray:
        """(parent clip, part clip) -> the largest depth-over-bound ratio of the pair (0 where
        unmeasured: a pair the run time cannot play, rule 1), float32, made once."""
        table = np.zeros((self.n_clips, self.n_clips), dtype=np.float32)
        table[self.pairs[0], self.pairs[1]] = self.ratios.max(axis=1) if self.depths.size else 0.0
        return table

    def worst_measure(self, parent: int, part: int) -> tuple[str, float]:
        """The measure of a pair furthest over (or nearest to) its bound, and its depth."""
        at = np.flatnonzero((self.pairs[0] == parent) & (self.pairs[1] == part))
        if at.size == 0:
            return MEASURES[0], 0.0
        m = int(np.argmax(self.ratios[at[0]]))
        return MEASURES[m], float(self.depths[at[0], m])

    def to_meta(self) -> dict:
        return {"bounds": [float(b) for b in self.bounds], "samples": self.samples}

    def arrays(self, prefix: str) -> dict[str, np.ndarray]:
        return {prefix + "plausibility_pairs": self.pairs.astype(np.int32), prefix + "plausibility_depths": self.depths}

    @classmethod
    def from_parts(cls, meta: dict, arrays: dict[str, np.ndarray], prefix: str, n_clips: int) -> Plausibility:
        return cls(
            pairs=arrays[prefix + "plausibility_pairs"],
            depths=arrays[prefix + "plausibility_depths"],
            bounds=np.array(meta["bounds"], dtype=np.float64),
            samples=int(meta["samples"]),
            n_clips=n_clips,
        )
