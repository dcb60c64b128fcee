"""Graph structure on hand-made transition tables: nodes, SCC pruning, the motion-level paths."""

from __future__ import annotations

import numpy as np
import pytest

from mlmg.construct.candidates import BRIDGE_PENALTY, Candidates, layer_transitions
from mlmg.construct.clip_paths import motion_level
from mlmg.construct.coverage import Connector, Layout
from mlmg.construct.distance.pairs import WindowPairs
from mlmg.construct.prune import build_graph
from mlmg.construct.threshold import ThresholdRule
from mlmg.errors import BuildError
from mlmg.graph.transitions import TransitionTable
from mlmg.motion.alignment import inverse_alignment


def table(edges: list[tuple[int, int, int, int]], cost: float = 0.1) -> TransitionTable:
    e = np.array(edges, dtype=np.int32).reshape(-1, 4)
    n = len(edges)
    return TransitionTable(
        src_clip=e[:, 0],
        src_frame=e[:, 1],
        dst_clip=e[:, 2],
        dst_frame=e[:, 3],
        rms=np.full(n, 1.0),
        theta=np.zeros(n),
        x0=np.zeros(n),
        z0=np.zeros(n),
        cost=np.full(n, cost),
    )


def test_scc_prunes_a_dead_end():
    k = 5
    # clips 0 and 1 form a cycle; clip 2 is entered from clip 0 but never left: a dead end
    edges = [(0, 40, 1, 10), (1, 60, 0, 5), (0, 20, 2, 10)]
    graph = build_graph("Full-Body", table(edges), np.array([100, 100, 100]), k)
    assert graph.before.nodes == 6 and graph.before.transition_edges == 3
    assert set(graph.clips_present().tolist()) == {0, 1}
    assert graph.after.transition_edges == 2 and graph.after.clips == 2
    # every kept node has a way on: a playback successor or a transition
    for n in range(graph.n_nodes):
        assert graph.next_node(n) >= 0 or graph.out_transitions(n).size > 0
    # the landing node is the frame after the blend
    e = int(np.flatnonzero(graph.transitions.src_clip == 0)[0])
    assert graph.node_frame[graph.trans_dst[e]] == 10 + k
    assert graph.after.coverage[2] == 0


def test_motion_level_paths():
    edges = [(0, 40, 1, 10), (1, 60, 2, 5), (2, 60, 0, 5), (1, 70, 0, 50)]
    graph = build_graph("Full-Body", table(edges, cost=0.2), np.array([100, 100, 100]), 5)
    level = motion_level(graph, 4)
    assert level.path(0, 2) == [0, 1, 2]
    assert level.path(2, 1) == [2, 0, 1]
    assert level.path(0, 3) == [] and level.path(3, 3) == [3]
    assert np.isclose(level.dist[0, 2], 0.4)


def one_pair(allowed: np.ndarray, theta: float = 0.3, x0: float = 10.0, z0: float = -4.0) -> Candidates:
    """One window pair, clip 0 frame 30 ~ clip 1 frame 12, rms 2, under the rules ``allowed``."""
    pair = WindowPairs(
        np.array([0]), np.array([30]), np.array([1]), np.array([12]), np.array([2.0]),
        np.array([theta]), np.array([x0]), np.array([z0]),
    )  # fmt: skip
    return Candidates.from_pairs(pair, allowed=allowed)


def transitions(cands: Candidates, threshold: float = 3.0, bridged: bool = False) -> TransitionTable:
    """The build's transitions of the candidates: accepted under ``threshold``, or as bridges."""
    kept, as_bridge = cands.accepted(threshold), np.full(cands.size, bridged)
    return layer_transitions(cands, kept & ~as_bridge, kept & as_bridge, threshold)


def test_both_directions_and_groups():
    allowed = np.ones((2, 2), dtype=bool)
    t = transitions(one_pair(allowed))
    assert t.size == 2
    back = int(np.flatnonzero(t.src_clip == 1)[0])
    assert (t.src_frame[back], t.dst_clip[back], t.dst_frame[back]) == (12, 0, 30)
    th, x, z = inverse_alignment(np.array([0.3]), np.array([10.0]), np.array([-4.0]))
    assert np.allclose([t.theta[back], t.x0[back], t.z0[back]], [th[0], x[0], z[0]])
    assert np.allclose(t.cost, 1 - np.exp(-2.0 / 3.0))
    allowed[0, 1] = False
    t = transitions(one_pair(allowed, 0.0, 0.0, 0.0))
    assert t.size == 1 and t.src_clip[0] == 1


def test_a_bridge_costs_the_penalty_more():
    plain = transitions(one_pair(np.ones((2, 2), dtype=bool)))
    bridge = transitions(one_pair(np.ones((2, 2), dtype=bool)), bridged=True)
    np.testing.assert_allclose(bridge.cost, plain.cost + BRIDGE_PENALTY)


def test_a_threshold_that_keeps_nothing_says_what_would():
    """A fixed threshold under every pair: the build stops, naming the quantiles to try."""
    cands = one_pair(np.ones((2, 2), dtype=bool))
    conn = Connector(cands, Layout(np.array([0, 1]), np.array([100, 100]), 5))
    rule = ThresholdRule("fixed", 1.0, None, 0.95, 10.0, np.full((2, 2), np.nan))
    with pytest.raises(BuildError, match=r"threshold 1 leaves no transition.*try threshold = 2"):
        rule.choose(conn, lambda q: 2.0, "L")
    assert ThresholdRule("fixed", 3.0, None, 0.95, 10.0, rule.marks).choose(conn, lambda q: 2.0, "L") == (3.0, 1)


def test_inverse_alignment_undoes_the_alignment():
    rng = np.random.default_rng(1)
    pts = rng.normal(size=(20, 3))
    th, x0, z0 = 0.7, 3.0, -2.0

    def apply(p, th, x0, z0):
        c, s = np.cos(th), np.sin(th)
        return np.stack([c * p[:, 0] + s * p[:, 2] + x0, p[:, 1], -s * p[:, 0] + c * p[:, 2] + z0], axis=1)

    inv = inverse_alignment(np.array(th), np.array(x0), np.array(z0))
    assert np.allclose(apply(apply(pts, th, x0, z0), *[float(v) for v in inv]), pts)
