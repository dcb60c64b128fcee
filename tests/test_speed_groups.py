"""Speeds that change (issue 24, point 5): a library of short pure takes, three slow walks and three
fast runs of ../shared cut to 2 s (mlmg.testing.speeds), copied into a folder, then `mlmg init`
and `mlmg build` with no edits. No transition under the ceiling joins the runs to the walks; rough
bridges do, so the Full-Body layer keeps every clip, the build and `mlmg info` flag them, the run
time blends them longer, and a character steered to run 20 m and then walk plays both."""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest
from conftest import SHARED
from matplotlib.colors import to_rgba
from matplotlib.patches import FancyArrowPatch
from typer.testing import CliRunner

from mlmg.apps.cli import app
from mlmg.apps.viz import plot_motion_graph
from mlmg.construct import threshold
from mlmg.construct.layers import build_multilayer
from mlmg.graph.store import load_graph
from mlmg.project import load_project
from mlmg.runtime.controller import Controller
from mlmg.runtime.controller.features import GraphFeatures
from mlmg.runtime.steering.goal import PointGoal
from mlmg.testing.speeds import RUNS, WALKS, write_speed_library

pytestmark = pytest.mark.skipif(not SHARED.is_dir(), reason="../shared/data/bandai-namco-1 is not here")
runner = CliRunner()
GOAL = (2000.0, 0.0)  # (20 m, 0 m) in the files' centimetres


@pytest.fixture(scope="module")
def library(tmp_path_factory):
    """(config, graph file, the loaded graph, the build's output)."""
    tmp = tmp_path_factory.mktemp("speeds")
    write_speed_library(SHARED, tmp / "clips")
    config, path = tmp / "speeds.toml", tmp / "speeds.mlmg"
    result = runner.invoke(app, ["init", str(tmp / "clips"), "-o", str(config)])
    assert result.exit_code == 0, result.output
    result = runner.invoke(app, ["build", str(config), "-o", str(path), "--no-cache"], env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    return config, path, load_graph(path), " ".join(result.output.split())


def kept_clips(graph) -> list[str]:  # noqa: ANN001 - a MultiLayerGraph
    lg = graph.layers[graph.root_layer]
    return [graph.clip_names[c] for c in lg.members if lg.graph.after.coverage[c] > 0]


def test_every_clip_is_kept_in_the_full_body_layer(library):
    _, _, graph, output = library
    assert sorted(kept_clips(graph)) == sorted(WALKS + RUNS)
    assert "Full-Body: keeps 6 of 6 clips" in output


def test_without_rough_bridges_the_runs_fall_out(library, monkeypatch):
    """The library needs them: with bridges held under the ceiling, the runs are a part of their own."""
    config, _, _, _ = library
    monkeypatch.setattr(threshold, "ROUGH", 1.0)
    assert sorted(kept_clips(build_multilayer(load_project(config)))) == sorted(WALKS)


def test_rough_bridges_join_a_run_to_a_walk_and_are_flagged(library):
    _, path, graph, output = library
    c = graph.layers[graph.root_layer].connectivity
    assert c.rough
    for b in c.rough:
        ends = {graph.clip_names[b.clip_a], graph.clip_names[b.clip_b]}
        assert len(ends & set(WALKS)) == 1 and len(ends & set(RUNS)) == 1
        assert c.ceiling < b.rms <= threshold.ROUGH * c.ceiling
    flag = f"{len(c.rough)} of them rough (above the ceiling"
    assert flag in output and "rough bridge" in output
    info = runner.invoke(app, ["info", str(path)], env={"COLUMNS": "200"})
    assert info.exit_code == 0, info.output
    assert flag in " ".join(info.output.split())


def test_the_motion_graph_plot_draws_the_rough_bridges_apart(library, tmp_path, drawn):
    """A dotted black arrow each way between the walk and the run a rough bridge joins."""
    _, _, graph, _ = library
    plot_motion_graph(graph, "Full-Body", tmp_path / "g.png")
    ax = drawn[-1].axes[0]
    dotted = [
        p for p in ax.patches if isinstance(p, FancyArrowPatch) and np.allclose(p.get_edgecolor(), to_rgba("black"))
    ]
    c = graph.layers[graph.root_layer].connectivity
    assert len(dotted) == 2 * len({(b.clip_a, b.clip_b) for b in c.rough})
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "rough bridge (above the ceiling)" in labels


def test_a_rough_bridge_is_blended_longer_than_the_feet_rule_allows(library):
    """Runs and walks never plant the same feet over the frames before a rough bridge, so the
    feet's rule alone would give it the shortest blend (lead 0)."""
    _, _, graph, _ = library
    li = graph.root_layer
    blend = GraphFeatures.of(graph).blend_lengths
    rough = np.flatnonzero(blend.rough[li])
    assert rough.size >= 2  # each way
    t = graph.layers[li].graph.transitions
    for e in rough:
        src, i, dst, j = int(t.src_clip[e]), int(t.src_frame[e]), int(t.dst_clip[e]), int(t.dst_frame[e])
        assert blend._same_feet(src, i, dst, j, blend.longest) == 0
        assert blend.lead(li, int(e)) >= graph.window


def test_a_steered_character_runs_20_m_then_walks(library):
    _, _, graph, _ = library
    c = Controller(graph, start=WALKS[0], seed=0)
    c.request("Full-Body", list(RUNS))
    c.set_goal(PointGoal(GOAL, radius=50.0, stop=False))
    played = []
    for _ in range(20 * int(graph.fps)):
        if c.goal_reached():
            break
        c.step()
        played.append(graph.clip_names[c.effective(graph.root_layer)[0]])
    assert c.goal_reached()
    assert math.dist(c.root_position(), GOAL) <= 50.0
    assert played[-1] in RUNS
    c.set_goal(None)
    c.request("Full-Body", list(WALKS))
    for _ in range(5 * int(graph.fps)):
        c.step()
    assert graph.clip_names[c.effective(graph.root_layer)[0]] in WALKS


def test_run_then_walk_from_the_command_line_plays_both(library, tmp_path):
    _, path, graph, _ = library
    out = tmp_path / "out.bvh"
    result = runner.invoke(
        app, ["run", str(path), "-c", "RUN to (20 m, 0 m)", "-c", "WALK for 5 sec", "--seconds", "30", "-o", str(out)]
    )
    assert result.exit_code == 0, result.output
    events = [e for e in json.loads(out.with_suffix(".events.json").read_text())["events"] if e["layer"] == "Full-Body"]
    # RUN's goal is steered to and reached, and only then does WALK's request come
    reached = [i for i, e in enumerate(events) if e["event"] == "goal-reached"]
    assert len(reached) == 1 and events[reached[0]]["detail"] == "to (2000.0, 0.0)"
    before, after = events[: reached[0]], events[reached[0] :]
    assert [e["clip"] for e in before if e["event"] == "arrive"][0] in RUNS
    walk = next(e for e in after if e["event"] == "request")
    assert set(walk["detail"].split(", ")) == set(WALKS)
    assert [e["clip"] for e in after if e["event"] == "arrive"][-1] in WALKS
    # the rough bridges it took (RMS above the ceiling) blended longer than a window
    ceiling = graph.layers[graph.root_layer].connectivity.ceiling
    taken = [e["detail"] for e in events if e["event"] == "transition"]
    rough = [d for d in taken if float(re.search(r"rms ([0-9.]+)", d)[1]) > ceiling]
    assert rough
    for detail in rough:
        blend = re.search(r"blended over (\d+) frames", detail)
        assert blend is not None, detail  # an event names a blend only when it is longer than the window
        assert int(blend[1]) > graph.window
