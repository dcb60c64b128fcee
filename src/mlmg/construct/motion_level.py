"""The motion-level graph of a layer (clip -> clip when any transition joins them, weighted by
the cheapest) and its all-pairs shortest paths, precomputed for the run-time global search."""

from __future__ import annotations

import numpy as np
from scipy.sparse.csgraph import floyd_warshall

from mlmg.graph.motion_graph import MotionGraph
from mlmg.graph.motion_level import MotionLevel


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
