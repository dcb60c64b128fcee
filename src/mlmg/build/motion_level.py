"""The motion-level graph of a layer (clip -> clip when any transition joins them, weighted by
the cheapest) and its all-pairs shortest paths, precomputed for the run-time global search."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse.csgraph import floyd_warshall

from mlmg.build.graph import MotionGraph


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


def motion_level(graph: MotionGraph, n_clips: int) -> MotionLevel:
    """Clip-to-clip costs from a layer's kept transitions, then all-pairs shortest paths."""
    cost = np.full((n_clips, n_clips), np.inf)
    t = graph.transitions
    between = t.src_clip != t.dst_clip
    np.minimum.at(cost, (t.src_clip[between], t.dst_clip[between]), t.cost[between])
    # dense csgraph input reads 0 and inf as "no edge": keep real zero-cost edges apart
    weights = np.where(np.isfinite(cost), np.maximum(cost, 1e-12), np.inf)
    dist, pred = floyd_warshall(weights, directed=True, return_predecessors=True)
    np.fill_diagonal(dist, 0.0)
    return MotionLevel(cost=cost, dist=dist, pred=pred.astype(np.int32))
