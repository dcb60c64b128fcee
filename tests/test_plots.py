"""Plots of the sample graph: real PNGs of a readable size, the right numbers, clear name errors."""

from __future__ import annotations

import dataclasses

import matplotlib.image as mpimg
import numpy as np
import pytest
import typer
from matplotlib.collections import PathCollection
from matplotlib.colors import to_rgba
from matplotlib.patches import Circle, FancyArrowPatch, Rectangle
from typer.testing import CliRunner

from mlmg.apps.viz import PlotError, distance_matrix, plot_distance, plot_motion_graph, plot_oms
from mlmg.apps.viz.plot_app import plot_app
from mlmg.construct.distance import reference_window_distance
from mlmg.errors import MlmgError
from mlmg.motion.clip import cloud_mask, layer_points

pytestmark = pytest.mark.long  # runs first under pytest-xdist (tests/numba_cache.py)


def _check_png(path, min_h: int = 500, min_w: int = 700) -> None:
    assert path.stat().st_size > 20_000
    image = mpimg.imread(path)
    assert image.ndim == 3 and image.shape[2] in (3, 4)
    assert min_h <= image.shape[0] <= 3000 and min_w <= image.shape[1] <= 3000
    assert image[..., :3].std() > 0.05  # not a blank canvas
    assert not list(path.parent.glob(f".{path.name}.*"))  # no temp file left by the atomic write


def _markers(ax, colour: str) -> set[tuple[float, float]]:  # noqa: ANN001 - matplotlib Axes
    """Where the markers drawn in ``colour`` are, (x, y)."""
    rgba = to_rgba(colour)
    return {
        (float(x), float(y))
        for c in ax.collections
        if isinstance(c, PathCollection) and any(np.allclose(e, rgba) for e in (*c.get_edgecolor(), *c.get_facecolor()))
        for x, y in c.get_offsets()
    }


@pytest.mark.parametrize(
    ("a", "b", "layer"), [("walk_normal", "walk_proud", None), ("Bye_Happy", "guide_normal", "upper-body")]
)
def test_plot_distance_draws_the_distance_and_the_transitions(sample_graph, tmp_path, drawn, a, b, layer):
    """The heatmap is the windowed distance; a cyan ring sits on each A -> B transition's cell
    (x: B's landing window, y: A's leaving frame), a green cross on each B -> A one, read across."""
    g = sample_graph
    out = plot_distance(g, a, b, layer, tmp_path / "d.png")
    assert out == tmp_path / "d.png"
    _check_png(out)
    ax = drawn[-1].axes[0]
    np.testing.assert_array_equal(np.asarray(ax.images[0].get_array()), distance_matrix(g, a, b, layer))
    t = g.layers[g.root_layer if layer is None else g.layer_index(layer)].graph.transitions
    ia, ib = (g.clip_index(name.lower()) for name in (a, b))
    fwd, back = (t.src_clip == ia) & (t.dst_clip == ib), (t.src_clip == ib) & (t.dst_clip == ia)
    assert fwd.any() and back.any()
    assert _markers(ax, "#00e5ff") == set(zip(t.dst_frame[fwd].tolist(), t.src_frame[fwd].tolist(), strict=True))
    assert _markers(ax, "#7cff4d") == set(zip(t.src_frame[back].tolist(), t.dst_frame[back].tolist(), strict=True))


def test_plot_oms_draws_the_table_and_boxes_each_rows_best_match(sample_graph, tmp_path, drawn):
    g = sample_graph
    _check_png(plot_oms(g, "Upper-Body", tmp_path / "oms.png"), min_h=900, min_w=900)
    ax = drawn[-1].axes[0]
    lg = g.layers[g.layer_index("Upper-Body")]
    table = lg.oms[np.ix_(lg.members, lg.members)]
    np.testing.assert_array_equal(np.ma.filled(ax.images[0].get_array(), np.inf), table)
    off = table + np.diag(np.full(table.shape[0], np.inf))  # a clip is not its own best match
    boxes = {(round(p.get_y() + 0.5), round(p.get_x() + 0.5)) for p in ax.patches if isinstance(p, Rectangle)}
    assert boxes == {(r, int(np.argmin(off[r]))) for r in range(table.shape[0])}


@pytest.mark.parametrize("layer", ["Full-Body", "left-arm"])
def test_plot_motion_graph_draws_every_clip_and_edge(sample_graph, tmp_path, drawn, layer):
    """One circle per member clip, grey exactly for the clips pruning removed, and one arrow per
    pair of clips some transition joins."""
    g = sample_graph
    _check_png(plot_motion_graph(g, layer, tmp_path / "g.png"), min_h=900, min_w=1000)
    ax = drawn[-1].axes[0]
    lg = g.layers[g.layer_index(layer)]
    pruned = np.setdiff1d(lg.members, lg.clips_in_graph())
    assert pruned.size > 0  # the sample loses a few clips on these layers: the grey is seen
    circles = [p for p in ax.patches if isinstance(p, Circle)]
    grey = [p for p in circles if np.allclose(p.get_facecolor(), to_rgba("#dddddd"))]
    assert (len(circles), len(grey)) == (lg.members.size, pruned.size)
    cost = lg.level.cost[np.ix_(lg.members, lg.members)]
    joined = int((np.isfinite(cost) & ~np.eye(cost.shape[0], dtype=bool)).sum())
    assert joined > 0
    assert sum(isinstance(p, FancyArrowPatch) for p in ax.patches) == joined


@pytest.mark.parametrize("layer", ["Full-Body", "Upper-Body", "Left-Arm"])
def test_distance_matrix_is_the_reference_distance(sample_graph, layer):
    g = sample_graph
    lg = g.layers[g.layer_index(layer)]
    a, b = g.clip_index("walk_normal"), g.clip_index("bye_happy")
    d = distance_matrix(g, "walk_normal", "bye_happy", layer)
    k = g.window
    assert d.shape == (g.clips[a].n_frames - k + 1, g.clips[b].n_frames - k + 1)
    pa, pb = (layer_points(*g.clips[c].global_transforms(), g.skeleton, lg.layer) for c in (a, b))
    w = lg.weights[cloud_mask(g.skeleton, lg.layer)]
    rng = np.random.default_rng(1)
    cells = [(0, 0), (d.shape[0] - 1, d.shape[1] - 1)] + [tuple(rng.integers(d.shape)) for _ in range(6)]
    for i, j in cells:
        ref = reference_window_distance(pa, pb, i, j, w, k, align=lg.parent < 0)[0]
        assert d[i, j] == pytest.approx(ref, rel=1e-7, abs=1e-9)


def test_transitions_sit_on_their_cells(sample_graph):
    """The build's transition rms equals the heatmap at (leaving frame, landing window)."""
    g = sample_graph
    a, b = g.clip_index("walk_normal"), g.clip_index("walk_proud")
    d = distance_matrix(g, "walk_normal", "walk_proud")
    t = g.layers[g.root_layer].graph.transitions
    fwd = np.flatnonzero((t.src_clip == a) & (t.dst_clip == b))
    assert fwd.size > 0
    np.testing.assert_allclose(d[t.src_frame[fwd], t.dst_frame[fwd]], t.rms[fwd], rtol=1e-3, atol=1e-3)


def test_bad_names_are_plot_errors(sample_graph, tmp_path):
    with pytest.raises(PlotError, match="did you mean walk_normal"):
        plot_distance(sample_graph, "walk_nromal", "walk_proud", None, tmp_path / "x.png")
    with pytest.raises(MlmgError, match="no layer named 'Torso'"):
        plot_oms(sample_graph, "Torso", tmp_path / "x.png")
    with pytest.raises(MlmgError, match="did you mean Upper-Body"):
        plot_motion_graph(sample_graph, "upper", tmp_path / "x.png")
    with pytest.raises(PlotError, match="does not exist"):
        plot_oms(sample_graph, "Upper-Body", tmp_path / "missing" / "x.png")
    assert not list(tmp_path.iterdir())


def test_clip_left_out_of_a_layer(sample_graph, tmp_path):
    g = sample_graph
    li = g.layer_index("Upper-Body")
    walk = g.clip_index("walk_normal")
    lg = dataclasses.replace(g.layers[li], members=g.layers[li].members[g.layers[li].members != walk])
    layers = list(g.layers)
    layers[li] = lg
    trimmed = dataclasses.replace(g, layers=layers)
    with pytest.raises(PlotError, match="left out of layer 'Upper-Body'"):
        plot_distance(trimmed, "walk_normal", "walk_proud", "Upper-Body", tmp_path / "x.png")
    _check_png(plot_oms(trimmed, "Upper-Body", tmp_path / "oms.png"), min_h=900, min_w=900)


def _app() -> typer.Typer:
    app = typer.Typer()
    app.add_typer(plot_app, name="plot")

    @app.callback()
    def main() -> None:
        """Stands in for the mlmg app."""

    return app


def test_cli_plots_and_errors(sample_graph_path, tmp_path):
    runner = CliRunner()
    app = _app()
    for command, args in (("distance", ["WALK_NORMAL", "walk_happy"]), ("oms", []), ("graph", ["-l", "Right-Arm"])):
        out = tmp_path / f"{command}.png"
        result = runner.invoke(app, ["plot", command, str(sample_graph_path), *args, "-o", str(out)])
        assert result.exit_code == 0, result.output
        assert str(out) in result.output
        _check_png(out, min_h=400, min_w=600)
    result = runner.invoke(app, ["plot", "oms", str(sample_graph_path), "--layer", "Torso"])
    assert result.exit_code == 2
    assert result.output.strip().startswith("error: no layer named 'Torso'")
    assert len(result.output.strip().splitlines()) == 1


def test_titles_lie_inside_the_picture_and_say_the_threshold_as_the_report_does(sample_graph, tmp_path, drawn):
    """Each plot's title, however long its clip names, is wrapped to lie inside the figure (a line wider
    than the picture is cut at both edges), and the threshold reads as `mlmg info` prints it (12.67)."""
    g = sample_graph
    plot_distance(g, "respond_normal", "byebye_normal", "Upper-Body", tmp_path / "d.png")
    plot_motion_graph(g, "Upper-Body", tmp_path / "g.png")
    plot_oms(g, "Upper-Body", tmp_path / "o.png")
    threshold = g.layers[g.layer_index("Upper-Body")].threshold
    assert len(drawn) == 3
    for fig in drawn:
        title = fig.axes[0].title
        extent = title.get_window_extent(fig.canvas.get_renderer())
        assert fig.bbox.x0 <= extent.x0 and extent.x1 <= fig.bbox.x1 and extent.y1 <= fig.bbox.y1, title.get_text()
    distance_title, graph_title = (fig.axes[0].title.get_text().replace("\n", " ") for fig in drawn[:2])
    assert f"threshold {threshold:.2f} cm" in distance_title and f"threshold {threshold:.2f} cm" in graph_title
