"""Human-readable summaries for the terminal (rich tables and trees)."""

from __future__ import annotations

import numpy as np
from rich.console import Console
from rich.table import Table
from rich.tree import Tree

from mlmg.graph.multilayer import MultiLayerGraph
from mlmg.project import Project

MAX_CLIP_ROWS = 60  # a larger library's clip table shows its least covered clips only


def layer_tree(project: Project) -> Tree:
    """The layers as a tree by containment, with each layer's root joint and joint count."""
    root = project.root_layer
    nodes: dict[int, Tree] = {}

    def label(i: int) -> str:
        layer = project.layers[i]
        return f"[bold]{layer.name}[/] [dim]root {layer.root}, {len(layer.joints)} joints[/]"

    tree = Tree(label(root))
    nodes[root] = tree
    pending = [i for i in range(len(project.layers)) if i != root]
    while pending:
        for i in list(pending):
            if project.parents[i] in nodes:
                nodes[i] = nodes[project.parents[i]].add(label(i))
                pending.remove(i)
    return tree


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
        f"[bold]{graph.name}[/]: {len(graph.clips)} clips, {frames} frames at {graph.fps:g} fps, "
        f"window {graph.window}, OMS segment {graph.oms_segment}"
    )
    nodes: dict[int, Tree] = {}

    def label(i: int) -> str:
        lg = graph.layers[i]
        b, a = lg.graph.before, lg.graph.after
        return (
            f"[bold]{lg.name}[/] [dim](root {lg.layer.root}, {len(lg.layer.joints)} joints, "
            f"threshold {lg.threshold:.2f})[/] nodes {b.nodes}->{a.nodes}, "
            f"transitions {b.transition_edges}->{a.transition_edges}, clips {b.clips}->{a.clips}"
        )

    root = graph.root_layer
    tree = Tree(label(root))
    nodes[root] = tree
    for i in [int(i) for i in graph.tree.order]:
        if i != root:
            nodes[i] = nodes[graph.layers[i].parent].add(label(i))
    console.print(tree)
    coverage = np.stack([lg.graph.after.coverage for lg in graph.layers], axis=1)
    shown = np.arange(len(graph.clips))
    title = "clips (coverage after pruning, per layer)"
    if shown.size > MAX_CLIP_ROWS:  # a large library: the least covered clips, where problems are
        shown = np.sort(np.argsort(coverage.min(axis=1), kind="stable")[:MAX_CLIP_ROWS])
        title += f": the {MAX_CLIP_ROWS} least covered of {len(graph.clips)}"
    table = Table(title=title)
    table.add_column("clip")
    table.add_column("frames", justify="right")
    for lg in graph.layers:
        table.add_column(lg.name)
    for c in shown:
        cells = []
        for li, lg in enumerate(graph.layers):
            cov = coverage[c, li]
            tags = " ".join(lg.tags[c])
            cells.append(f"{cov:4.0%} {tags}" if cov > 0 else f"[red]--[/] {tags}")
        table.add_row(names[c], str(graph.clips[c].n_frames), *cells)
    console.print(table)
    for lg in graph.layers:
        if lg.parent < 0:
            continue
        rows = []
        for c in lg.members[:9]:
            fit = np.asarray(lg.oms[c, lg.members], dtype=np.float64).copy()
            fit[lg.members == c] = np.inf
            if np.isfinite(fit).any():
                best = lg.members[int(np.argmin(fit))]
                rows.append(f"{names[c]} -> {names[best]} ({lg.oms[c, best]:.2f})")
        more = " ..." if len(lg.members) > 8 else ""
        console.print(f"[bold]{lg.name}[/] best OMS match: " + "; ".join(rows[:8]) + more)
