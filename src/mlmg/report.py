"""Human-readable summaries for the terminal (rich tables and trees)."""

from __future__ import annotations

from rich.console import Console
from rich.table import Table
from rich.tree import Tree

from mlmg.project import Project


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
    console.print(f"{frames} frames in all, {frames / project.clips[0].fps:.1f} s at {project.clips[0].fps:g} fps")
    console.print(layer_tree(project))
