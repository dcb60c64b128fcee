"""Steering on ../shared's 174 clips as `mlmg init` sees them (no IDLE tags: the standing clips
are the slow ones). Some walk styles there (walk_musical_00x) reach a standing clip only through
two or three other walks, 3-4 s away; a character started in one still comes to rest at its goal."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from conftest import SHARED

from mlmg.construct.layers import build_multilayer
from mlmg.project import load_project
from mlmg.project.init import write_default_config
from mlmg.runtime.controller import Controller
from mlmg.runtime.steering.goal import PointGoal
from mlmg.runtime.steering.planner import SEEN_SECONDS, SteerGraph

pytestmark = [
    pytest.mark.slow,
    pytest.mark.long,
    pytest.mark.skipif(not SHARED.is_dir(), reason="../shared/data/bandai-namco-1 is not here"),
]
FPS = 30
RADIUS = 20.0  # cm, as benchmarks/steering.py
# (start clip, seed of the goal): the two musical walks, and two walks that stop through one more
STARTS = [("walk_musical_001", 16), ("walk_musical_002", 17), ("walk_active_001", 0), ("walk_happy_001", 12)]


@pytest.fixture(scope="module")
def graph(tmp_path_factory):
    """The 174 clips' Full-Body layer (steering reads no other), built as `mlmg init` configures it."""
    config = tmp_path_factory.mktemp("shared174") / "project.toml"
    write_default_config(SHARED, config)
    text = config.read_text()
    config.write_text(re.sub(r"layers = \[.*?\n\]", 'layers = [{ name = "Full-Body", root = "joint_Root" }]', text,
                             flags=re.S))  # fmt: skip
    return build_multilayer(load_project(config))


def walks(graph) -> list[int]:  # noqa: ANN001 - MultiLayerGraph
    return [c for c, name in enumerate(graph.clip_names) if name.startswith("walk_")]


def test_the_musical_walks_stop_only_past_what_two_hops_see(graph):
    allowed = np.zeros(len(graph.clips), dtype=bool)
    allowed[walks(graph)] = True
    sg = SteerGraph.of(graph)
    wait = sg.stop_time(allowed)
    for name in ("walk_musical_001", "walk_musical_002"):
        c = graph.clip_index(name)
        rows = wait[sg.traj.clip_start[c] : sg.traj.clip_start[c + 1]]
        assert np.median(rows) > SEEN_SECONDS  # the fixture has the case this file is about


@pytest.mark.parametrize(("start", "seed"), STARTS)
def test_arrival_within_half_a_metre_from_fixed_seeds(graph, start, seed):
    asked = walks(graph)
    c = Controller(graph, start=start, seed=seed)
    c.request("Full-Body", asked)
    for _ in range(FPS):
        c.step()
    rng = np.random.default_rng(seed)
    x, z = c.root_position()
    d, a = rng.uniform(300.0, 2000.0), rng.uniform(-math.pi, math.pi)
    target = (x + d * math.sin(a), z + d * math.cos(a))
    c.set_goal(PointGoal(target, RADIUS))
    for _ in range(int((2.5 * d / 100.0 + 10) * FPS)):
        if c.goal_reached():
            break
        c.step()
    assert c.goal_reached()
    for _ in range(FPS):  # where it comes to rest
        c.step()
    x, z = c.root_position()
    assert math.hypot(x - target[0], z - target[1]) <= 50.0
