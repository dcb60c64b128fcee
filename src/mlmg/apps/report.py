"""Human-readable summaries for the terminal (rich tables and trees)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from rich.console import Console
from rich.table import Table
from rich.text import Text
from rich.tree import Tree

from mlmg.graph.layer_tree import LayerTree
from mlmg.graph.multilayer import MultiLayerGraph
from mlmg.project import Project


def _rich_tree(tree: LayerTree, label: Callable[[int], Text]) -> Tree:
    """A rich Tree of the layers, parents before children."""
    nodes: dict[int, Tree] = {}
    for i in (int(i) for i in tree.order):
        parent = int(tree.parents[i])
        nodes[i] = Tree(label(i)) if parent < 0 else nodes[parent].add(label(i))
    return nodes[tree.root]


def layer_tree(project: Project) -> Tree:
    """The layers as a tree by containment, with each layer's root joint and joint count."""

    def label(i: int) -> Text:
        layer = project.layers[i]
        return Text.assemble((layer.name, "bold"), " ", (f"root {layer.root}, {len(layer.joints)} joints", "dim"))

    return _rich_tree(LayerTree.from_parents(project.parents), label)


def print_project_summary(project: Project, console: Console) -> None:
    """Clips with frames and per-layer tags, and the layer tree."""
    table = Table(title=f"{project.config.name}: {len(project.clips)} clips")
    table.add_column("clip")
    table.add_column("frames", justify="right")
    table.add_column("seconds", justify="right")
    for layer in project.layers:
        table.add_column(f"{layer.name} tags")
    for i, clip in enumerate(project.clips):
        tags = [" ".join(project.tags(i, j)) for j in range(len(project.layers))]
        table.add_row(clip.name, str(clip.n_frames), f"{clip.duration:.1f}", *tags)
    console.print(table)
    frames = sum(c.n_frames for c in project.clips)
    fps = project.clips[0].fps
    console.print(f"{frames} frames in all, {frames / fps:.1f} s at {fps:g} fps")
    console.print(layer_tree(project))


def print_graph_info(graph: MultiLayerGraph, console: Console) -> None:
    """Layers as a tree with graph sizes before/after SCC pruning, clips and best OMS matches."""
    names = graph.clip_names
    frames = sum(c.n_frames for c in graph.clips)
    console.print(
        Text.assemble(
            (graph.name, "bold"),
            f": {len(graph.clips)} clips, {frames} frames at {graph.fps:g} fps, "
            f"window {graph.window}, OMS segment {graph.oms_segment}",
        )
    )

    def label(i: int) -> Text:
        lg = graph.layers[i]
        b, a = lg.graph.before, lg.graph.after
        return Text.assemble(
            (lg.name, "bold"),
            " ",
            (f"(root {lg.layer.root}, {len(lg.layer.joints)} joints, threshold {lg.threshold:.2f})", "dim"),
            f" nodes {b.nodes}->{a.nodes}, transitions {b.transition_edges}->{a.transition_edges}, "
            f"clips {b.clips}->{a.clips}",
        )

    console.print(_rich_tree(graph.tree, label))
    table = Table(title="clips (coverage after pruning, per layer)")
    table.add_column("clip")
    table.add_column("frames", justify="right")
    for lg in graph.layers:
        table.add_column(lg.name)
    for c, clip in enumerate(graph.clips):
        cells = []
        for lg in graph.layers:
            cov = lg.graph.after.coverage[c]
            tags = " ".join(lg.tags[c])
            cells.append(Text(f"{cov:4.0%} {tags}") if cov > 0 else Text.assemble(("--", "red"), f" {tags}"))
        table.add_row(names[c], str(clip.n_frames), *cells)
    console.print(table)
    for lg in graph.layers:
        if lg.parent < 0:
            continue
        rows = []
        for c in lg.members:
            others = [o for o in lg.members if o != c and np.isfinite(lg.oms[c, o])]
            if others:
                best = min(others, key=lambda o: lg.oms[c, o])
                rows.append(f"{names[c]} -> {names[best]} ({lg.oms[c, best]:.2f})")
        more = " ..." if len(rows) > 8 else ""
        console.print(Text.assemble((lg.name, "bold"), " best OMS match: " + "; ".join(rows[:8]) + more))
