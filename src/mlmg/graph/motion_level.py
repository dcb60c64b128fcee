"""The motion-level graph of a layer: clip-to-clip cheapest transition costs and all-pairs shortest
paths, for the run-time global search."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class MotionLevel:
    """``cost[a, b]``: the cheapest transition a -> b (inf if none); ``dist``/``pred``: shortest
    paths over those costs (Floyd-Warshall), ``pred[a, b]`` the clip before b on the path."""

    cost: np.ndarray
    dist: np.ndarray
    pred: np.ndarray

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
