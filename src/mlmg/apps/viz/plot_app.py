"""`mlmg plot ...`, the command line's plot commands (``plot_app``): pictures of a built graph.
Mounted by mlmg.apps.cli as ``app.add_typer(plot_app, name="plot")``.

matplotlib and the graph are imported inside the commands so that `mlmg --help` stays fast.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from mlmg.apps.console import console
from mlmg.apps.errors import user_errors

plot_app = typer.Typer(
    help="Pictures of a built graph (distance heatmaps, OMS tables, motion-level graphs, connectivity), of a BVH "
    "file's feet and of a run's timeline (PNG).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

GraphArg = Annotated[Path, typer.Argument(metavar="GRAPH", help="A .mlmg graph.")]
LayerOpt = Annotated[str | None, typer.Option("--layer", "-l", help="Layer; default: the root layer.")]


@plot_app.command()
@user_errors
def distance(
    graph_path: GraphArg,
    clip_a: Annotated[str, typer.Argument(metavar="A", help="Clip on the rows (any case).")],
    clip_b: Annotated[str, typer.Argument(metavar="B", help="Clip on the columns (any case).")],
    output: Annotated[Path, typer.Option("-o", "--output", help="PNG to write.")] = Path("distance.png"),
    layer: LayerOpt = None,
) -> None:
    """Heatmap of the windowed distance between two clips, with the graph's transitions marked."""
    from mlmg.apps.viz.plots import plot_distance
    from mlmg.graph.store import load_graph

    console.print(f"wrote {plot_distance(load_graph(graph_path), clip_a, clip_b, layer, output)}")


@plot_app.command()
@user_errors
def oms(
    graph_path: GraphArg,
    layer: Annotated[str | None, typer.Option("--layer", "-l", help="Layer; default: the first child layer.")] = None,
    output: Annotated[Path, typer.Option("-o", "--output", help="PNG to write.")] = Path("oms.png"),
) -> None:
    """A layer's Overall Motion Similarity table, best match per row marked."""
    from mlmg.apps.viz.plots import plot_oms
    from mlmg.graph.store import load_graph

    graph = load_graph(graph_path)
    if layer is None:
        children = graph.tree.children[graph.root_layer]
        layer = graph.layers[children[0] if children else graph.root_layer].name
    console.print(f"wrote {plot_oms(graph, layer, output)}")


@plot_app.command("graph")
@user_errors
def motion_graph(
    graph_path: GraphArg,
    layer: LayerOpt = None,
    output: Annotated[Path, typer.Option("-o", "--output", help="PNG to write.")] = Path("graph.png"),
) -> None:
    """A layer's motion-level graph: clips, clip-to-clip transitions, clips pruned by SCC."""
    from mlmg.apps.viz.plots import plot_motion_graph
    from mlmg.graph.store import load_graph

    console.print(f"wrote {plot_motion_graph(load_graph(graph_path), layer, output)}")


@plot_app.command()
@user_errors
def connectivity(
    graph_path: GraphArg,
    layer: LayerOpt = None,
    output: Annotated[Path, typer.Option("-o", "--output", help="PNG to write.")] = Path("connectivity.png"),
) -> None:
    """A layer's coverage against threshold: the chosen threshold, the target, the ceiling, the bridges."""
    from mlmg.apps.viz.plots import plot_connectivity
    from mlmg.graph.store import load_graph

    console.print(f"wrote {plot_connectivity(load_graph(graph_path), layer, output)}")


@plot_app.command()
@user_errors
def feet(
    bvh_path: Annotated[Path, typer.Argument(metavar="BVH", help="A BVH clip (e.g. what mlmg run wrote).")],
    output: Annotated[Path, typer.Option("-o", "--output", help="PNG to write.")] = Path("feet.png"),
) -> None:
    """Foot height and speed over time with the planted frames shaded."""
    from mlmg.apps.viz.feet import plot_feet
    from mlmg.motion.axes import upright
    from mlmg.motion.bvh import load_bvh

    console.print(f"wrote {plot_feet(upright(load_bvh(bvh_path)), output)}")


@plot_app.command()
@user_errors
def timeline(
    events_path: Annotated[Path, typer.Argument(metavar="EVENTS", help="A run's NAME.events.json (from mlmg run).")],
    output: Annotated[Path, typer.Option("-o", "--output", help="PNG to write.")] = Path("timeline.png"),
) -> None:
    """One lane per layer: the clip it played over time, its blends, the commands as flags."""
    from mlmg.apps.timeline import read_timeline
    from mlmg.apps.viz.timeline import plot_timeline

    console.print(f"wrote {plot_timeline(read_timeline(events_path), output, title=events_path.name)}")
