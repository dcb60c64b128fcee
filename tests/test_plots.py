"""Plots of the sample graph: real PNGs of a readable size, the right numbers, clear name errors."""

from __future__ import annotations

import dataclasses

import matplotlib.image as mpimg
import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from mlmg.apps.viz import PlotError, distance_matrix, plot_distance, plot_motion_graph, plot_oms
from mlmg.apps.viz.cli import plot_app
from mlmg.construct.distance import reference_window_distance
from mlmg.errors import MlmgError
from mlmg.motion.clip import cloud_mask, layer_points


def _check_png(path, min_h: int = 500, min_w: int = 700) -> None:
    assert path.stat().st_size > 20_000
    image = mpimg.imread(path)
    assert image.ndim == 3 and image.shape[2] in (3, 4)
    assert min_h <= image.shape[0] <= 3000 and min_w <= image.shape[1] <= 3000
    assert image[..., :3].std() > 0.05  # not a blank canvas
    assert not list(path.parent.glob(f".{path.name}.*"))  # no temp file left by the atomic write


@pytest.mark.parametrize(
    ("a", "b", "layer"), [("walk_normal", "walk_proud", None), ("Bye_Happy", "guide_normal", "upper-body")]
)
def test_plot_distance_writes_png(sample_graph, tmp_path, a, b, layer):
    out = plot_distance(sample_graph, a, b, layer, tmp_path / "d.png")
    assert out == tmp_path / "d.png"
    _check_png(out)


def test_plot_oms_writes_png(sample_graph, tmp_path):
    _check_png(plot_oms(sample_graph, "Upper-Body", tmp_path / "oms.png"), min_h=900, min_w=900)


@pytest.mark.parametrize("layer", ["Full-Body", "left-arm"])
def test_plot_motion_graph_writes_png(sample_graph, tmp_path, layer):
    _check_png(plot_motion_graph(sample_graph, layer, tmp_path / "g.png"), min_h=900, min_w=1000)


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
