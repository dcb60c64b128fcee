"""The motion-level graph of a layer: clip-to-clip cheapest transition costs and all-pairs shortest
paths, for the run-time global search."""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np


@dataclass
class MotionLevel:
    """``cost[a, b]``: the cheapest transition a -> b (inf if none), kept as the few clip pairs a
    transition joins (``pairs`` (2, E), ``values``) and made dense only when asked (a dense
    table is 68 MB per layer for 2,921 clips, which neither the run time nor a build needs);
    ``dist``/``pred``: shortest paths over those costs, ``pred[a, b]`` the clip before b on the path."""

    pairs: np.ndarray
    values: np.ndarray
    dist: np.ndarray
    pred: np.ndarray

    @classmethod
    def from_dense(cls, cost: np.ndarray, dist: np.ndarray, pred: np.ndarray) -> MotionLevel:
        rows, cols = np.nonzero(np.isfinite(cost))
        return cls(np.stack([rows, cols]).astype(np.int32), cost[rows, cols], dist, pred)

    @functools.cached_property
    def cost(self) -> np.ndarray:
        n = self.dist.shape[0]
        cost = np.full((n, n), np.inf)
        cost[self.pairs[0], self.pairs[1]] = self.values
        return cost

    def path(self, a: int, b: int) -> list[int]:
        """Clips from a to b along the cheapest path ([a] if a == b, [] if unreachable)."""
        if a == b:
            return [a]
        if not np.isfinite(self.dist[a, b]):
            return []
        path = [b]
        while path[-1] != a:
            path.append(int(self.pred[a, path[-1]]))
        return path[::-1]
