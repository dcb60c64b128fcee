"""A layer's clip-to-clip paths: the motion-level graph (clip -> clip when any transition joins
them, weighted by the cheapest) and its all-pairs shortest paths, precomputed for the run-time
global search (the model that holds them is :mod:`mlmg.graph.motion_level`)."""

from __future__ import annotations

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import floyd_warshall, shortest_path

from mlmg.graph.motion_graph import MotionGraph
from mlmg.graph.motion_level import MotionLevel

# Floyd-Warshall is O(clips^3): beyond this many clips, Dijkstra from every clip over the sparse
# clip graph (what a large library has: each clip joins a few dozen others) is much faster.
FLOYD_WARSHALL_CLIPS = 512


def motion_level(graph: MotionGraph, n_clips: int) -> MotionLevel:
    """Clip-to-clip costs from a layer's kept transitions, then all-pairs shortest paths."""
    cost = np.full((n_clips, n_clips), np.inf)
    t = graph.transitions
    between = t.src_clip != t.dst_clip
    np.minimum.at(cost, (t.src_clip[between], t.dst_clip[between]), t.cost[between])
    # csgraph reads 0 and inf as "no edge": keep real zero-cost edges apart
    weights = np.where(np.isfinite(cost), np.maximum(cost, 1e-12), np.inf)
    if n_clips <= FLOYD_WARSHALL_CLIPS:
        dist, pred = floyd_warshall(weights, directed=True, return_predecessors=True)
    else:
        rows, cols = np.nonzero(np.isfinite(weights))
        sparse = csr_matrix((weights[rows, cols], (rows, cols)), shape=(n_clips, n_clips))
        dist, pred = shortest_path(sparse, method="D", directed=True, return_predecessors=True)
    np.fill_diagonal(dist, 0.0)
    return MotionLevel.from_dense(cost, dist, pred.astype(np.int16 if n_clips < 2**15 else np.int32))
