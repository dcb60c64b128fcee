"""Local search: from the current frame, the cheapest way to reach any frame of a target clip.

The node graph of a layer is a static sparse matrix (playback edges weigh their seconds, a
transition its blend's seconds plus a penalty for its cost), so one call of scipy's Dijkstra
answers a request in well under a millisecond for the sample graph. The global search (which
clips to pass through) is the Floyd-Warshall table stored with the graph; it picks among
candidate targets on the root layer and bounds how far the local search looks.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from mlmg.graph.motion_graph import MotionGraph

# A transition's cost t in [0, 1) weighs like this many seconds of travel. Answering a request,
# enough to prefer a clean transition a little later over a poor one now, not so much that
# latency balloons; looping a clip nobody is waiting for, quality comes first.
COST_SECONDS = 0.5
SMOOTH_COST_SECONDS = 10.0
# No plan looks further than this (seconds of travel, or weighted cost): it bounds the local
# search on large graphs, where the stored global paths say a target is near or not at all.
SEARCH_LIMIT = 120.0
# A looping clip asks for the shortest paths from the same few nodes again and again (a crowd,
# thousands of times a second): about this many bytes of them are kept per layer.
TREE_MEMORY_BYTES = 64 * 2**20


@dataclass(frozen=True)
class Plan:
    """Transitions to take in order; ``arrival`` seconds until the target clip is reached."""

    transitions: tuple[int, ...]
    arrival: float
    target_clip: int
    landing_frame: int


class LayerSearch:
    """Dijkstra over one layer's node graph."""

    def __init__(self, graph: MotionGraph, fps: float):
        self.graph = graph
        self.fps = fps
        n = graph.n_nodes
        same = np.flatnonzero(graph.node_clip[1:] == graph.node_clip[:-1])
        play_w = (graph.node_frame[same + 1] - graph.node_frame[same]) / fps
        rows = np.concatenate([same, graph.trans_src])
        cols = np.concatenate([same + 1, graph.trans_dst])
        edge_id = np.concatenate([np.full(same.size, -1), np.arange(graph.trans_src.size)])
        self.matrices: dict[bool, csr_matrix] = {}
        self.edges: dict[bool, dict[tuple[int, int], int]] = {}
        for smooth, cost_seconds in ((False, COST_SECONDS), (True, SMOOTH_COST_SECONDS)):
            trans_w = graph.window / fps + cost_seconds * graph.transitions.cost
            weights = np.concatenate([play_w, trans_w])
            # keep the cheapest of parallel edges, and remember which transition it was
            order = np.lexsort((weights, cols, rows))
            r, c, w, e = rows[order], cols[order], weights[order], edge_id[order]
            first = np.ones(r.size, dtype=bool)
            first[1:] = (r[1:] != r[:-1]) | (c[1:] != c[:-1])
            r, c, w, e = r[first], c[first], w[first], e[first]
            self.matrices[smooth] = csr_matrix((np.maximum(w, 1e-9), (r, c)), shape=(n, n))
            self.edges[smooth] = {(int(a), int(b)): int(x) for a, b, x in zip(r, c, e, strict=True)}
        self._trees: OrderedDict[tuple[int, bool], tuple[np.ndarray, np.ndarray]] = OrderedDict()
        self._tree_limit = max(1, TREE_MEMORY_BYTES // (12 * max(n, 1)))  # float64 distance + int32 predecessor

    def plan(
        self,
        clip: int,
        frame: float,
        targets: np.ndarray,
        *,
        leave: bool = False,
        smooth: bool = False,
        landing_penalty: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
    ) -> Plan | None:
        """The cheapest plan from (clip, frame) to any node of a clip in ``targets``.

        With ``leave`` the plan must take at least one transition even if ``clip`` is a target
        (used to loop a clip that is about to end); ``smooth`` weighs transition quality over
        time, for plans nobody is waiting for. ``landing_penalty(frames, arrival_seconds)`` adds
        seconds per candidate landing (e.g. how long synchronizing from there would take).
        """
        g = self.graph
        if not leave and clip in targets:
            return Plan((), 0.0, int(clip), int(np.floor(frame)))
        start = g.node_at_or_after(clip, int(np.ceil(frame)))
        if start < 0:
            return None
        lead = (g.node_frame[start] - frame) / self.fps
        dist, pred = self._shortest(start, smooth)
        is_target = np.isin(g.node_clip, targets) & np.isfinite(dist)
        if leave:  # nodes reached by playing on from here do not count: a transition must come
            run_end = np.searchsorted(g.node_clip, clip, side="right")
            is_target[start:run_end] = False
        candidates = np.flatnonzero(is_target)
        if candidates.size == 0:
            return None
        total = dist[candidates]
        if landing_penalty is not None:
            total = total + landing_penalty(g.node_frame[candidates].astype(np.float64), lead + total)
        best = int(candidates[np.argmin(total)])
        path = [best]
        while path[-1] != start:
            path.append(int(pred[path[-1]]))
        path.reverse()
        table = self.edges[smooth]
        edges = tuple(e for e in (table[(a, b)] for a, b in zip(path[:-1], path[1:], strict=True)) if e >= 0)
        return Plan(edges, float(lead + dist[best]), int(g.node_clip[best]), int(g.node_frame[best]))

    def _shortest(self, start: int, smooth: bool) -> tuple[np.ndarray, np.ndarray]:
        """Dijkstra's distances and predecessors from ``start`` (read-only), kept for the next ask."""
        key = (start, smooth)
        found = self._trees.get(key)
        if found is not None:
            self._trees.move_to_end(key)
            return found
        dist, pred = dijkstra(self.matrices[smooth], indices=start, return_predecessors=True, limit=SEARCH_LIMIT)
        dist.setflags(write=False)
        pred.setflags(write=False)
        self._trees[key] = found = (dist, pred)
        if len(self._trees) > self._tree_limit:
            self._trees.popitem(last=False)
        return found
