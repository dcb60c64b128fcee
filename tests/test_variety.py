"""Long motion does not repeat the graph's shortest loop, and stays deterministic for a seed."""

from __future__ import annotations

import numpy as np
from conftest import SAMPLES

from mlmg.construct.layers import build_multilayer
from mlmg.project import load_project
from mlmg.runtime.controller import Controller, Settings
from mlmg.script.runner import ScriptRunner


def _loops(graph, settings: Settings, seed: int = 1, seconds: float = 40.0) -> list[tuple[int, int]]:
    c = Controller(graph, start="run_proud", seed=seed, settings=settings)
    for _ in range(int(seconds * graph.fps)):
        c.step()
    return [(s, e) for s, li, e in c.taken if li == graph.root_layer]


def test_a_loop_shorter_than_the_minimum_loses_to_a_longer_one(sample_graph):
    shortest = _loops(sample_graph, Settings(min_loop_seconds=0.0, loop_margin=0.0))
    varied = _loops(sample_graph, Settings(min_loop_seconds=2.0))
    gap_short = np.diff([s for s, _ in shortest])  # frames between the loops' starts
    gap_varied = np.diff([s for s, _ in varied])
    assert gap_short.min() < sample_graph.fps  # the run's cleanest loop replays under a second
    assert gap_varied.min() >= round(2.0 * sample_graph.fps)  # with the rule, no shorter stretch repeats


def test_variety_is_deterministic_for_a_seed(sample_graph):
    """The same seed takes the same loops; another seed draws other ones among the near-ties, so
    the seed is what decides (40 s of running takes a loop every few seconds)."""
    settings = Settings(loop_margin=3.0)
    first = _loops(sample_graph, settings, seed=5)
    assert len(first) >= 5
    assert _loops(sample_graph, settings, seed=5) == first
    assert _loops(sample_graph, settings, seed=6) != first


def _short_and_long_stroll(tmp_path):
    """A project whose STROLL is a 2.2 s cut of one walk and the whole of another."""
    config = tmp_path / "stroll.toml"
    config.write_text(
        f'name = "stroll"\nclip_dir = "{SAMPLES.as_posix()}"\n[build]\nwindow = 10\nthreshold = 8.0\n'
        '[[layers]]\nname = "Full-Body"\nroot = "joint_Root"\n'
        '[[clips]]\nfile = "dataset-1_walk_normal_001.bvh"\nname = "stroll_short"\nend = 2.2\ntags = ["STROLL"]\n'
        '[[clips]]\nfile = "dataset-1_walk_happy_001.bvh"\nname = "stroll_long"\ntags = ["STROLL"]\n'
        '[[clips]]\nfile = "dataset-1_walk_proud_001.bvh"\nname = "proud"\n'
    )
    return build_multilayer(load_project(config))


def test_a_request_walks_on_in_every_clip_that_answers_it(tmp_path):
    """STROLL from its 2.2 s clip: rather than repeat that clip's short loops, the way on goes to
    the other STROLL clip, and no loop replays less than the minimum."""
    g = _short_and_long_stroll(tmp_path)
    short, long = g.clip_index("stroll_short"), g.clip_index("stroll_long")
    c = Controller(g, start="stroll_short", seed=0)
    runner = ScriptRunner(c)
    runner.submit("STROLL")
    played = np.zeros(len(g.clips), dtype=int)
    for _ in range(int(20 * g.fps)):
        runner.step()
        played[c.tracks[g.root_layer].clip] += 1
    assert played[long] > played[short]
    starts = [s for s, li, _ in c.taken if li == g.root_layer]
    assert np.diff(starts).min() >= round(Settings().min_loop_seconds * g.fps)


def test_a_clip_too_short_for_the_minimum_takes_its_longest_loop(sample_graph):
    """With a minimum longer than the clip (run_proud: 4.7 s), loops are not the cheapest (the shortest
    cycles) but the longest the clip has."""
    cheapest = _loops(sample_graph, Settings(min_loop_seconds=0.0, loop_margin=0.0))
    longest = _loops(sample_graph, Settings(min_loop_seconds=10.0, loop_margin=0.0))
    assert np.diff([s for s, _ in cheapest]).min() < sample_graph.fps
    assert np.diff([s for s, _ in longest]).min() > 3 * sample_graph.fps
