"""Connectivity on any library: the automatic threshold (exact, under the ceiling), bridges (cheap
to keep, dear to take), the hand-written rules winning, and why a lost clip is lost."""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest
import tomli_w
from conftest import EXAMPLE_CONFIG, SAMPLES
from typer.testing import CliRunner

from mlmg.apps.cli import app
from mlmg.apps.report import hard_to_reach
from mlmg.apps.viz import PlotError, plot_connectivity
from mlmg.construct import threshold
from mlmg.construct.candidates import BRIDGE_PENALTY, Candidates
from mlmg.construct.coverage import Connector, Layout
from mlmg.construct.distance import scan
from mlmg.construct.layers import build_multilayer
from mlmg.construct.prune import strong_components
from mlmg.construct.threshold import choose_threshold, covering
from mlmg.graph.store import load_graph, save_graph
from mlmg.motion.clip import cloud_mask, layer_points
from mlmg.project import load_project
from mlmg.project.init import write_default_config
from mlmg.runtime.search import LayerSearch

runner = CliRunner()
RULES = [
    {"rule": "forbid", "between": ["BOW"], "and": ["RUN"], "layers": ["Full-Body"]},
    {"rule": "threshold", "threshold": 16.0, "between": ["WALK", "RUN"], "and": ["BYE", "BOW"],
     "layers": ["Full-Body"]},
]


def sample_project(tmp_path, **build):
    """`mlmg init` of the bundled clips, with some [build] keys and config tables changed."""
    folder_config = tmp_path / "init.toml"
    [(_, config, _)] = write_default_config(SAMPLES, folder_config)
    config["build"].update({k: v for k, v in build.items() if k != "transitions"})
    if "transitions" in build:
        config["transitions"] = build["transitions"]
    path = tmp_path / "project.toml"
    path.write_bytes(tomli_w.dumps(config).encode("utf-8"))
    return path


@pytest.fixture(scope="module")
def bridged(tmp_path_factory):
    """The sample with automatic thresholds at 80 % coverage: bridges join the rest."""
    path = sample_project(tmp_path_factory.mktemp("bridged"), coverage=0.8)
    return build_multilayer(load_project(path))


def layer_connector(project, li: int) -> tuple[Connector, float]:
    layer = project.layers[li]
    members = project.members(li)
    transforms = [c.global_transforms() for c in project.clips]
    points = [layer_points(*transforms[c], project.skeleton, layer) for c in members]
    weights = project.weights[li][cloud_mask(project.skeleton, layer)]
    r = scan(points, weights, project.frames.window, align=project.parents[li] < 0, keep_below=20.0)
    cands = Candidates.from_pairs(
        r.pairs.in_clips(members),
        allowed=project.allowed_pairs(li), rule_limit=project.pair_thresholds(li, np.nan),
    )  # fmt: skip
    lengths = np.array([c.n_frames for c in project.clips])
    return Connector(cands, Layout(members, lengths, project.frames.window)), 20.0


def test_the_threshold_is_the_smallest_candidate_that_covers(tmp_path):
    """Exact: the chosen count of candidates covers 95 % of the clips and of the frames the
    ceiling's component plays, one fewer does not; and the largest component only grows with the
    threshold."""
    project = load_project(sample_project(tmp_path))
    conn, ceiling = layer_connector(project, 1)
    threshold, m = choose_threshold(conn, 0.95, ceiling)
    n = conn.layout.members.size
    top = conn.at(conn.count_below(ceiling))
    need = covering(int(np.ceil(0.95 * n)), 0.95 * top.frames[top.largest])
    assert need(conn.at(m)) and not need(conn.at(m - 1))
    assert threshold == conn.sorted_rms[m - 1] <= ceiling
    held = [conn.at(k).clips.max() for k in np.linspace(1, conn.count_below(ceiling), 25).astype(int)]
    assert all(a <= b for a, b in zip(held, held[1:], strict=False))


def test_long_takes_are_played_whole_not_through_a_short_loop_each(tmp_path):
    """The sample's clips joined into three long takes (as LaFAN1 ships its capture): a tiny loop
    inside each take joins every take at a threshold of a few units, so a component's frames
    counted as its clips' whole lengths (100 %) chose that, and the graph played a few percent of
    some takes. Counted as the frames it plays, the threshold rises until it plays nearly all."""
    from mlmg.motion.bvh import load_bvhs, save_bvh
    from mlmg.motion.clip import Clip

    clips = load_bvhs(sorted(SAMPLES.glob("*.bvh")))
    folder = tmp_path / "takes"
    folder.mkdir()
    for t in range(3):
        part = clips[t::3]
        rotations = np.concatenate([c.rotations for c in part])
        translations = np.concatenate([c.translations for c in part])
        save_bvh(Clip(part[0].skeleton, rotations, translations, part[0].fps), folder / f"take_{t}.bvh")
    [(config, _, _)] = write_default_config(folder, tmp_path / "takes.toml")
    graph = build_multilayer(load_project(config))
    for lg in graph.layers:
        lengths = lg.graph.clip_lengths
        played = (lg.graph.after.coverage * lengths).sum() / lengths.sum()
        assert played >= 0.8, (lg.name, played)
        assert lg.graph.after.coverage.min() >= 0.6, (lg.name, lg.graph.after.coverage)


def test_automatic_layers_keep_every_clip_under_the_ceiling(bridged):
    for lg in bridged.layers:
        c = lg.connectivity
        assert c.mode == "auto" and c.threshold <= c.ceiling
        assert np.all(lg.graph.after.coverage[lg.members] > 0), lg.name
        assert lg.graph.transitions.rms.max() <= c.ceiling
        assert np.isclose(c.ceiling, 0.15 * c.height)


def test_bridges_are_above_the_threshold_and_cost_more_than_four_transitions(bridged):
    assert sum(len(lg.connectivity.bridges) for lg in bridged.layers) > 0
    for lg in bridged.layers:
        c, t = lg.connectivity, lg.graph.transitions
        bridge = t.cost >= BRIDGE_PENALTY
        assert np.all(t.cost[~bridge] < 1.0) and np.all(t.rms[~bridge] <= c.threshold)
        assert np.all(t.rms[bridge] > c.threshold)
        pairs = {(b.clip_a, b.frame_a, b.clip_b, b.frame_b) for b in c.bridges}
        for e in np.flatnonzero(bridge):  # every bridge transition is one way of a listed pair
            s, sf, d, df = int(t.src_clip[e]), int(t.src_frame[e]), int(t.dst_clip[e]), int(t.dst_frame[e])
            assert (s, sf, d, df) in pairs or (d, df, s, sf) in pairs


def test_bridges_join_what_the_threshold_leaves_out_and_searches_avoid_them(bridged):
    """Without its bridges a layer holds fewer clips; between the clips its ordinary transitions
    already join, no cheapest clip-to-clip path takes a bridge."""
    assert any(lg.connectivity.bridges for lg in bridged.layers)  # the check below runs
    for lg in bridged.layers:
        t = lg.graph.transitions
        plain = t.cost < BRIDGE_PENALTY
        comp = strong_components(
            t.src_clip[plain], t.src_frame[plain], t.dst_clip[plain], t.dst_frame[plain], bridged.window
        )
        held = comp.held()
        if lg.connectivity.bridges:
            assert held.size < lg.members.size
        for a in held:
            for b in held:
                path = lg.level.path(int(a), int(b))
                assert all(lg.level.cost[x, y] < BRIDGE_PENALTY for x, y in zip(path[:-1], path[1:], strict=True))


def test_a_graph_that_needs_no_rough_bridge_is_built_as_without_them(bridged, tmp_path, monkeypatch):
    """Rough bridges (up to threshold.ROUGH x the ceiling) join only what no bridge under the
    ceiling can: where every group joins under it, the bridges and transitions are the same as
    with bridges held under the ceiling."""
    monkeypatch.setattr(threshold, "ROUGH", 1.0)
    under = build_multilayer(load_project(sample_project(tmp_path, coverage=0.8)))
    assert any(lg.connectivity.bridges for lg in bridged.layers)  # bridges to compare
    for a, b in zip(bridged.layers, under.layers, strict=True):
        assert not a.connectivity.rough
        assert a.connectivity.bridges == b.connectivity.bridges
        ta, tb = a.graph.transitions, b.graph.transitions
        for name in ("src_clip", "src_frame", "dst_clip", "dst_frame", "rms", "cost"):
            assert np.array_equal(getattr(ta, name), getattr(tb, name)), (a.name, name)


def test_hand_written_rules_win_over_the_automatic_threshold(tmp_path):
    graph = build_multilayer(load_project(sample_project(tmp_path, transitions=RULES)))
    lg = graph.layers[0]
    names = graph.clip_names
    kind = np.array([n.split("_")[0] for n in names])
    t = lg.graph.transitions
    src, dst = kind[t.src_clip], kind[t.dst_clip]
    assert not np.any(((src == "bow") & (dst == "run")) | ((src == "run") & (dst == "bow")))
    ruled = np.isin(src, ["walk", "run"]) & np.isin(dst, ["bye", "bow"]) | np.isin(dst, ["walk", "run"]) & np.isin(
        src, ["bye", "bow"]
    )
    assert np.all(t.rms[ruled] <= 16.0) and np.any(t.rms[ruled] > lg.threshold)
    assert np.all(t.cost[ruled] < 1.0)  # ordinary transitions by the rule, not bridges
    for b in lg.connectivity.bridges:  # no bridge where a rule sets the bound
        pair = {kind[b.clip_a], kind[b.clip_b]}
        assert not (pair & {"walk", "run"} and pair & {"bye", "bow"})


def test_the_sample_config_builds_as_written(sample_graph):
    """examples/bandai.toml sets its thresholds by hand: no automatic choice, no bridges, and
    each lost clip comes with the threshold that would keep it."""
    for lg, want, reach in zip(sample_graph.layers, (8.0, 8.0, 6.0, 6.0), (16.0, 12.0, 9.0, 9.0), strict=True):
        c = lg.connectivity
        assert c.mode == "fixed" and c.threshold == want and not c.bridges
        assert c.reach == reach  # 1.5 x the threshold, or the Full-Body's 16 cm rule
        assert [x.clip for x in c.lost] == np.flatnonzero(lg.graph.after.coverage == 0).tolist()
        found = [x.keep_at for x in c.lost if x.keep_at is not None]
        assert all(want < k <= reach for k in found)
    assert sum(x.keep_at is not None for lg in sample_graph.layers for x in lg.connectivity.lost) >= 8


def test_the_threshold_that_would_keep_a_lost_clip_keeps_it(sample_graph, tmp_path):
    li = sample_graph.layer_index("Left-Arm")
    lost = sample_graph.layers[li].connectivity.lost[0]
    text = EXAMPLE_CONFIG.read_text().replace('clip_dir = "bandai-namco-1"', f'clip_dir = "{SAMPLES.as_posix()}"')
    blocks = text.split("[[layers]]")
    blocks[3] = blocks[3].replace("threshold = 6.0", f"threshold = {lost.keep_at * (1 + 1e-9)!r}")
    path = tmp_path / "p.toml"
    path.write_text("[[layers]]".join(blocks))
    graph = build_multilayer(load_project(path))
    assert graph.layers[li].graph.after.coverage[lost.clip] > 0


def test_build_and_info_say_what_was_kept_lost_and_bridged(bridged, sample_graph_path, tmp_path):
    result = runner.invoke(app, ["info", str(sample_graph_path)], env={"COLUMNS": "250"})
    assert result.exit_code == 0
    for name in ("Full-Body", "Upper-Body", "Left-Arm", "Right-Arm"):
        assert re.search(rf"{name}: keeps \d+ of 21 clips", result.output)
    assert re.search(r"lost \w+: .*a threshold of [\d.]+ would keep it", result.output)
    path = tmp_path / "bridged.mlmg"
    save_graph(bridged, path)
    result = runner.invoke(app, ["info", str(path)], env={"COLUMNS": "250"})
    assert re.search(r"bridge \w+ [\d.]+ s <-> \w+ [\d.]+ s, RMS [\d.]+", result.output)
    loaded = load_graph(path)
    for a, b in zip(bridged.layers, loaded.layers, strict=True):
        assert a.connectivity.bridges == b.connectivity.bridges and a.connectivity.lost == b.connectivity.lost
        assert np.array_equal(a.connectivity.curve, b.connectivity.curve)


def test_plot_connectivity_marks_the_chosen_threshold(bridged, tmp_path):
    path = tmp_path / "g.mlmg"
    save_graph(bridged, path)
    out = tmp_path / "c.png"
    result = runner.invoke(app, ["plot", "connectivity", str(path), "--layer", "upper-body", "-o", str(out)])
    assert result.exit_code == 0, result.output
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 20_000
    graph_png = tmp_path / "g.png"
    result = runner.invoke(app, ["plot", "graph", str(path), "--layer", "Left-Arm", "-o", str(graph_png)])
    assert result.exit_code == 0 and graph_png.stat().st_size > 20_000  # bridges drawn dashed
    curve = bridged.layers[1].connectivity.curve
    assert np.all(np.diff(curve[:, 0]) > 0) and np.all(np.diff(curve[:, 1]) >= 0)
    assert bridged.layers[1].connectivity.threshold in curve[:, 0]
    layers = list(bridged.layers)
    layers[1] = dataclasses.replace(layers[1], connectivity=None)  # as in a file from before the record
    with pytest.raises(PlotError, match="no connectivity record"):
        plot_connectivity(dataclasses.replace(bridged, layers=layers), "Upper-Body", tmp_path / "x.png")


def test_the_clips_hard_to_reach_are_those_the_search_reaches_last(sample_graph):
    """`mlmg info` names the clips a typical other clip reaches only slowly. Ranked with no bound,
    the farthest by that measure is also reached later by the local search itself (from the first
    node of every other clip) than the nearest, and each count of transitions in is the table's."""
    g = sample_graph
    li = g.layer_index("Upper-Body")
    lg = g.layers[li]
    ranked = hard_to_reach(g, li, seconds=0.0)
    present = lg.graph.clips_present()
    assert sorted(c for c, _, _ in ranked) == sorted(present.tolist())
    assert [s for _, s, _ in ranked] == sorted((s for _, s, _ in ranked), reverse=True)
    t = lg.graph.transitions
    assert all(n == ((t.dst_clip == c) & (t.src_clip != c)).sum() for c, _, n in ranked)
    search = LayerSearch(lg.graph, g.fps, lg.level)

    def reached_in(target: int) -> float:
        times = []
        for c in present[present != target]:
            first = int(lg.graph.node_frame[lg.graph.node_clip == c][0])
            plan = search.plan(int(c), float(first), np.array([target]))
            times.append(plan.arrival if plan is not None else np.inf)
        return float(np.median(times))

    farthest, nearest = ranked[0][0], ranked[-1][0]
    assert reached_in(farthest) > reached_in(nearest)
    assert hard_to_reach(g, li, seconds=ranked[0][1]) == []  # the bound is strict
