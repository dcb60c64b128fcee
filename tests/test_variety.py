"""Long motion does not repeat the graph's shortest loop, and stays deterministic for a seed."""

from __future__ import annotations

import numpy as np

from mlmg.runtime.controller import Controller, Settings


def _loops(graph, settings: Settings, seed: int = 1, seconds: float = 40.0) -> list[tuple[int, int]]:
    c = Controller(graph, start="run_proud", seed=seed, settings=settings)
    for _ in range(int(seconds * graph.fps)):
        c.step()
    return [(s, e) for s, li, e in c.taken if li == graph.root_layer]


def test_a_loop_shorter_than_the_minimum_loses_to_a_longer_one(sample_graph):
    shortest = _loops(sample_graph, Settings(min_loop_seconds=0.0, loop_margin=0.0))
    varied = _loops(sample_graph, Settings(min_loop_seconds=2.0))
    gap_short = np.diff([s for s, _ in shortest]) / sample_graph.fps
    gap_varied = np.diff([s for s, _ in varied]) / sample_graph.fps
    assert gap_short.min() < 1.0  # the run's cleanest loop replays under a second
    assert gap_varied.min() >= 2.0  # with the rule, no stretch shorter than the minimum repeats


def test_variety_is_deterministic_for_a_seed(sample_graph):
    assert _loops(sample_graph, Settings(loop_margin=3.0), seed=5) == _loops(
        sample_graph, Settings(loop_margin=3.0), seed=5
    )
