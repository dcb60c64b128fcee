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
    def _lookup(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The pairs' keys (parent * clips + part) sorted, where each sits, and each pair's largest
        depth-over-bound ratio: made once, so a look-up is a binary search and no clips x clips
        table is held."""
        keys = self.pairs[0].astype(np.int64) * self.n_clips + self.pairs[1]
        order = np.argsort(keys, kind="stable")
        return keys[order], order, self.ratios.max(axis=1) if self.depths.size else np.zeros(0)

    def _index(self, parents: np.ndarray | int, parts: np.ndarray | int) -> tuple[np.ndarray, np.ndarray]:
        """Where each (parent, part) pair is among ``pairs`` (broadcast), and whether it is there."""
        keys, order, _ = self._lookup
        p, c = np.broadcast_arrays(np.asarray(parents, dtype=np.int64), np.asarray(parts, dtype=np.int64))
        want = p * self.n_clips + c
        if keys.size == 0:
            return np.zeros(want.shape, dtype=np.int64), np.zeros(want.shape, dtype=bool)
        at = np.minimum(np.searchsorted(keys, want), keys.size - 1)
        return order[at], keys[at] == want

    def badness(self, parents: np.ndarray | int, parts: np.ndarray | int) -> np.ndarray:
        """Each (parent clip, part clip) pair's largest depth-over-bound ratio (broadcast): above 1
        is flagged; 0 for a pair not measured."""
        at, found = self._index(parents, parts)
        return np.where(found, self._lookup[2][at] if self._lookup[2].size else 0.0, 0.0)

    def worst_measure(self, parent: int, part: int) -> tuple[str, float]:
        """The measure of a pair furthest over (or nearest to) its bound, and its depth."""
        at, found = self._index(parent, part)
        if not found:
            return MEASURES[0], 0.0
        m = int(np.argmax(self.ratios[int(at)]))
        return MEASURES[m], float(self.depths[int(at), m])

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
