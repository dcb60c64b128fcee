"""Local search: from the current frame, the cheapest way to reach any frame of a target clip.

The node graph of a layer is a static CSR array (playback edges weigh their seconds, a transition
its blend's seconds plus a penalty for its cost), built in one pass over the transitions, which
are stored sorted by source. A numba Dijkstra answers a request; it touches only the nodes it
reaches and resets only those, so a request costs what it explores, not the graph's size.

On a large graph the thesis' two-level search bounds what it explores: the global search (the
all-pairs clip paths stored with the graph, :mod:`mlmg.construct.clip_paths`) names the clips
on the cheapest clip paths to the nearest targets, and the local search runs over those clips'
frames only.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numba import njit

from mlmg.graph.motion_graph import MotionGraph
from mlmg.graph.motion_level import MotionLevel

# A transition's cost t in [0, 1) weighs like this many seconds of travel. Answering a request,
# enough to prefer a clean transition a little later over a poor one now, not so much that
# latency balloons; looping a clip nobody is waiting for, quality comes first.
COST_SECONDS = 0.5
SMOOTH_COST_SECONDS = 10.0
# No plan looks further than this (seconds of travel, or weighted cost): it bounds the local
# search on large graphs, where the stored global paths say a target is near or not at all.
SEARCH_LIMIT = 120.0
# Graphs with more nodes search a corridor of clips (clip level first); smaller ones search all.
CORRIDOR_NODES = 10_000
CORRIDOR_TARGETS = 8  # the corridor follows the clip paths to this many nearest target clips
# A looping clip asks for the shortest paths from the same few nodes again and again (a crowd,
# thousands of times a second): on graphs searched whole, about this many bytes of them are kept.
TREE_MEMORY_BYTES = 64 * 2**20


def _read_only(array: np.ndarray) -> np.ndarray:
    """``array`` as a read-only view: numba compiles a kernel apart for writable and read-only
    arrays, and a graph built in memory (the demo) must run the kernels a graph loaded from its
    file (memory-mapped, read-only) runs, one compiled copy of each in the cache."""
    if not array.flags.writeable:
        return array
    view = array.view()
    view.flags.writeable = False
    return view


@dataclass(frozen=True)
class Plan:
    """Transitions to take in order; ``arrival`` seconds until the target clip is reached."""

    transitions: tuple[int, ...]
    arrival: float
    target_clip: int
    landing_frame: int


@dataclass(frozen=True)
class Landings:
    """The candidate ends of a plan, for a landing penalty: each one's clip, frame and arrival
    (seconds); in a plan that must leave, each candidate is the landing of the plan's last
    transition, and ``from_clip`` / ``from_frame`` say where that transition leaves from (-1 in
    other plans, whose candidates may be played on to after a landing)."""

    clip: np.ndarray
    frame: np.ndarray
    arrival: np.ndarray
    from_clip: np.ndarray
    from_frame: np.ndarray


@njit(cache=True, nogil=True)
def _dijkstra(indptr, indices, weights, node_clip, allowed, start, limit, dist, via, touched):
    """Shortest distances from ``start`` over nodes whose clip is ``allowed``, up to ``limit``.

    ``dist`` (inf) and ``via`` (-1) hold one entry per node and are left as found for every node
    not listed in ``touched``; ``via[n]`` is the CSR position of the edge that reached n. Returns
    how many nodes were touched (``touched[:count]``)."""
    heap_d = np.empty(64)
    heap_n = np.empty(64, dtype=np.int64)
    size = 1
    heap_d[0], heap_n[0] = 0.0, start
    dist[start] = 0.0
    touched[0] = start
    count = 1
    while size:
        d, node = heap_d[0], heap_n[0]
        size -= 1
        if size:  # move the last entry to the top and sift it down
            ld, ln = heap_d[size], heap_n[size]
            i = 0
            while True:
                child = 2 * i + 1
                if child >= size:
                    break
                if child + 1 < size and heap_d[child + 1] < heap_d[child]:
                    child += 1
                if heap_d[child] >= ld:
                    break
                heap_d[i], heap_n[i] = heap_d[child], heap_n[child]
                i = child
            heap_d[i], heap_n[i] = ld, ln
        if d > dist[node]:
            continue  # a stale entry
        for e in range(indptr[node], indptr[node + 1]):
            nxt = indices[e]
            nd = d + weights[e]
            if nd >= dist[nxt] or nd > limit or not allowed[node_clip[nxt]]:
                continue
            if dist[nxt] == np.inf:
                touched[count] = nxt
                count += 1
            dist[nxt] = nd
            via[nxt] = e
            if size == heap_d.size:
                heap_d = np.concatenate((heap_d, np.empty(size)))
                heap_n = np.concatenate((heap_n, np.empty(size, dtype=np.int64)))
            i = size
            size += 1
            while i > 0:  # sift up
                parent = (i - 1) // 2
                if heap_d[parent] <= nd:
                    break
                heap_d[i], heap_n[i] = heap_d[parent], heap_n[parent]
                i = parent
            heap_d[i], heap_n[i] = nd, nxt
    return count


@njit(cache=True, nogil=True)
def _path_transitions(via, edge, indptr, start, end):  # noqa: ANN001, ANN202
    """The transitions, in order, on the search's path from ``start`` to ``end`` (walked back
    along ``via``; an edge's source node is the one whose CSR range holds it)."""
    count, node = 0, end
    while node != start:
        e = via[node]
        count += edge[e] >= 0
        node = np.searchsorted(indptr, e, side="right") - 1
    out = np.empty(count, dtype=np.int64)
    node = end
    while node != start:
        e = via[node]
        if edge[e] >= 0:
            count -= 1
            out[count] = edge[e]
        node = np.searchsorted(indptr, e, side="right") - 1
    return out


@njit(cache=True, nogil=True)
def _node_edges(node_clip, ptr, order, trans_dst):  # noqa: ANN001, ANN202
    """The node graph in CSR form, in one pass: (indptr, indices, edge). Each node's edges are
    its playback edge to the next node of its clip first (if any; edge -1), then the transitions
    leaving it (``order[ptr[n]:ptr[n + 1]]``; edge = the transition's index)."""
    n = node_clip.size
    indptr = np.empty(n + 1, dtype=np.int64)
    count = 0
    for node in range(n):
        indptr[node] = count
        count += ptr[node + 1] - ptr[node]
        if node + 1 < n and node_clip[node + 1] == node_clip[node]:
            count += 1
    indptr[n] = count
    indices = np.empty(count, dtype=np.int64)
    edge = np.empty(count, dtype=np.int64)
    for node in range(n):
        k = indptr[node]
        if node + 1 < n and node_clip[node + 1] == node_clip[node]:
            indices[k], edge[k] = node + 1, -1
            k += 1
        for m in range(ptr[node], ptr[node + 1]):
            indices[k], edge[k] = trans_dst[order[m]], order[m]
            k += 1
    return indptr, indices, edge


@njit(cache=True, nogil=True)
def _edge_weights(indices, edge, node_frame, cost, fps, blend_seconds, cost_seconds):  # noqa: ANN001, ANN202
    """Each CSR edge's weight (at least 1e-9): a playback edge its seconds, a transition its
    blend's seconds plus ``cost_seconds`` times its cost."""
    w = np.empty(indices.size)
    for k in range(indices.size):
        if edge[k] < 0:  # to the next node of the clip: the frames between them
            node = indices[k] - 1
            w[k] = max((node_frame[node + 1] - node_frame[node]) / fps, 1e-9)
        else:
            w[k] = max(blend_seconds + cost_seconds * cost[edge[k]], 1e-9)
    return w


class LayerSearch:
    """Dijkstra over one layer's node graph; ``level`` (the layer's motion-level paths) lets a
    large graph be searched clip level first."""

    def __init__(self, graph: MotionGraph, fps: float, level: MotionLevel | None = None):
        self.graph = graph
        self.fps = fps
        self.level = level
        n = graph.n_nodes
        ptr, order = graph.out_csr()
        self._node_clip = _read_only(graph.node_clip)
        self.indptr, self.indices, self.edge = _node_edges(self._node_clip, ptr, order, _read_only(graph.trans_dst))
        self._weights: dict[bool, np.ndarray] = {}
        self.clip_first = np.searchsorted(graph.node_clip, np.arange(graph.clip_lengths.size + 1))
        self._dist = np.full(n, np.inf)
        self._via = np.full(n, -1, dtype=np.int64)
        self._node_frames = graph.node_frame.astype(np.float64)  # for landing penalties
        self._via_read = _read_only(self._via)  # what a path is walked back on, as a kept tree's
        self._touched = np.empty(n, dtype=np.int64)
        self._all_clips = np.ones(graph.clip_lengths.size, dtype=bool)
        self._trees: OrderedDict[tuple[int, bool], tuple[np.ndarray, np.ndarray, np.ndarray]] = OrderedDict()
        self._tree_limit = max(1, TREE_MEMORY_BYTES // (24 * max(n, 1)))  # distances, edges, nodes reached

    @cached_property
    def edge_from(self) -> np.ndarray:
        """Each edge's source node (for analyses; a plan finds the few it needs in ``indptr``)."""
        return np.repeat(np.arange(self.graph.n_nodes, dtype=np.int64), np.diff(self.indptr))

    @cached_property
    def transition_position(self) -> np.ndarray:
        """Each transition's position among the CSR edges (its weight is ``weights(...)[position]``)."""
        at = np.flatnonzero(self.edge >= 0)
        position = np.empty(self.graph.transitions.rms.size, dtype=np.int64)
        position[self.edge[at]] = at
        return position

    @cached_property
    def _landing_order(self) -> tuple[np.ndarray, np.ndarray]:
        """Transitions by the node they land on, and where each node's run of them starts."""
        order = np.argsort(self.graph.trans_dst, kind="stable")
        return order, np.searchsorted(self.graph.trans_dst[order], np.arange(self.graph.n_nodes + 1))

    def _landing_in(self, first: int, stop: int) -> np.ndarray:
        """The transitions that land on nodes ``first .. stop - 1``."""
        order, starts = self._landing_order
        return order[starts[first] : starts[stop]]

    def weights(self, smooth: bool) -> np.ndarray:
        """Each edge's weight: playback edges their seconds, a transition its blend's seconds plus
        its cost at ``SMOOTH_COST_SECONDS`` (``smooth``) or ``COST_SECONDS``; made on first use."""
        found = self._weights.get(smooth)
        if found is None:
            g, cost_seconds = self.graph, SMOOTH_COST_SECONDS if smooth else COST_SECONDS
            found = self._weights[smooth] = _edge_weights(
                self.indices, self.edge, _read_only(g.node_frame), _read_only(g.transitions.cost), float(self.fps),
                g.window / self.fps, cost_seconds,
            )
        return found

    def corridor(self, clip: int, targets: np.ndarray, leave: bool) -> np.ndarray:
        """Clips the local search may use: those on the cheapest clip-level paths from ``clip`` to
        its nearest targets (and, to leave and come back, through its cheapest round trip)."""
        level = self.level
        allowed = np.zeros(self.graph.clip_lengths.size, dtype=bool)
        allowed[clip] = True
        ends = []
        targets = np.asarray(targets, dtype=np.int64)
        reach = level.dist[clip, targets]
        for t in targets[np.argsort(reach, kind="stable")[:CORRIDOR_TARGETS]]:
            if np.isfinite(level.dist[clip, t]) and t != clip:
                ends.append((clip, int(t)))
        if leave or clip in targets:
            loop = level.dist[clip] + level.dist[:, clip]
            loop[clip] = np.inf
            via = int(np.argmin(loop))
            if np.isfinite(loop[via]):
                ends += [(clip, via), (via, clip)]
        for a, b in ends:
            allowed[level.path(a, b)] = True
        return allowed

    def plan(
        self,
        clip: int,
        frame: float,
        targets: np.ndarray,
        *,
        leave: bool = False,
        smooth: bool = False,
        landing_penalty: Callable[[Landings], np.ndarray] | None = None,
    ) -> Plan | None:
        """The cheapest plan from (clip, frame) to any node of a clip in ``targets``.

        With ``leave`` the plan must take at least one transition even if ``clip`` is a target
        (used to loop a clip that is about to end); ``smooth`` weighs transition quality over
        time, for plans nobody is waiting for. ``landing_penalty(landings)`` (:class:`Landings`) adds
        seconds per candidate landing (e.g. how long synchronizing from there would take).
        """
        g = self.graph
        if not leave and clip in targets:
            return Plan((), 0.0, int(clip), int(np.floor(frame)))
        start = g.node_at_or_after(clip, int(np.ceil(frame)))
        if start < 0:
            return None
        lead = (g.node_frame[start] - frame) / self.fps
        large = self.level is not None and g.n_nodes > CORRIDOR_NODES
        allowed = self.corridor(clip, targets, leave) if large else self._all_clips
        if large:
            dist, via = self._dist, self._via
            count = _dijkstra(self.indptr, self.indices, self.weights(smooth), self._node_clip, allowed, start,
                              SEARCH_LIMIT, dist, via, self._touched)
            reached = self._touched[:count].copy()
        else:
            dist, via, reached = self._tree(start, smooth)
        try:
            if leave:  # the candidates are the transitions into a target: one must be taken
                into = self._ways_in(targets, dist, start, self.clip_first[clip + 1])
                candidates = g.trans_dst[into]
                travel = dist[g.trans_src[into]] + self.weights(smooth)[self.transition_position[into]]
            else:
                candidates = reached[np.isin(g.node_clip[reached], targets)]
                into = np.full(candidates.size, -1)  # a transition taken after the path to each candidate
                travel = dist[candidates]
            if candidates.size == 0:
                return None
            total = travel
            if landing_penalty is not None:
                total = travel + landing_penalty(self._landings(candidates, into, lead + travel))
            pick = int(np.lexsort((candidates, total))[0])
            best, last = int(candidates[pick]), int(into[pick])
            upto = best if last < 0 else int(g.trans_src[last])
            walked = _path_transitions(self._via_read if large else via, self.edge, self.indptr, start, upto)
            edges = walked.tolist() + ([last] if last >= 0 else [])
            return Plan(tuple(edges), float(lead + travel[pick]), int(g.node_clip[best]), int(g.node_frame[best]))
        finally:
            if large:
                dist[reached] = np.inf
                via[reached] = -1

    def _ways_in(self, targets: np.ndarray, dist: np.ndarray, start: int, run_end: int) -> np.ndarray:
        """The transitions into a clip of ``targets`` whose source the search reached. One that
        lands ahead in the run being played (``start`` .. ``run_end`` - 1) only skips frames, so
        those count only when there is no other way on (a loop within a one-take clip)."""
        g, first = self.graph, self.clip_first
        if len(targets) == 1:  # a loop home: the common case, a crowd's thousands a second
            into = self._landing_in(int(first[targets[0]]), int(first[targets[0] + 1]))
        else:
            clips = np.unique(np.asarray(targets, dtype=np.int64))
            into = np.concatenate([self._landing_in(int(first[c]), int(first[c + 1])) for c in clips])
        into = into[np.isfinite(dist[g.trans_src[into]])]
        dst = g.trans_dst[into]
        ahead = (dst >= start) & (dst < run_end)
        return into[~ahead] if ahead.any() and not ahead.all() else into

    def landing(self, plan: Plan) -> Landings:
        """The end of a plan that must leave (its last transition's landing), as :class:`Landings`."""
        last = np.array(plan.transitions[-1:], dtype=np.int64)
        return self._landings(self.graph.trans_dst[last], last, np.array([plan.arrival]))

    def _landings(self, candidates: np.ndarray, into: np.ndarray, arrival: np.ndarray) -> Landings:
        """The candidates as :class:`Landings`; ``into`` the transition landing on each (a plan
        that must leave), or -1 for all (another plan)."""
        g, frames = self.graph, self._node_frames
        if into.size and into.min() >= 0:
            src = g.trans_src[into]
            return Landings(g.node_clip[candidates], frames[candidates], arrival, g.node_clip[src], frames[src])
        none = np.full(candidates.size, -1)
        return Landings(g.node_clip[candidates], frames[candidates], arrival, none, none.astype(np.float64))

    def _tree(self, start: int, smooth: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Distances, reaching edges and the nodes reached from ``start`` over the whole graph
        (read-only), kept for the next ask."""
        key = (start, smooth)
        found = self._trees.get(key)
        if found is not None:
            self._trees.move_to_end(key)
            return found
        count = _dijkstra(self.indptr, self.indices, self.weights(smooth), self._node_clip, self._all_clips,
                          start, SEARCH_LIMIT, self._dist, self._via, self._touched)
        reached = self._touched[:count].copy()
        found = (self._dist.copy(), self._via.copy(), reached)
        self._dist[reached] = np.inf
        self._via[reached] = -1
        for array in found:
            array.setflags(write=False)
        self._trees[key] = found
        if len(self._trees) > self._tree_limit:
            self._trees.popitem(last=False)
        return found
