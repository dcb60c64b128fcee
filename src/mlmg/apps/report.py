"""Human-readable summaries for the terminal (rich tables and trees)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from rich.console import Console
from rich.table import Table
from rich.text import Text
from rich.tree import Tree

from mlmg.construct.profile import Profile
from mlmg.graph.layer_tree import LayerTree
from mlmg.graph.multilayer import MultiLayerGraph
from mlmg.graph.plausibility import MEASURE_WORDS, MEASURES
from mlmg.names import plain
from mlmg.project import Project
from mlmg.runtime.controller import Settings

MAX_CLIP_ROWS = 60  # a larger library's clip table shows its least covered clips only
HARD_TO_REACH_SECONDS = Settings.fade_in_seconds  # a clip this far away is named (parts blend in past it)
# clips named in one line at most (a lost clip's part on a 2,921-clip library held hundreds: one
# such line per lost clip made `mlmg info` print megabytes)
NAMED_CLIPS = 6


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
        return Text.assemble((plain(layer.name), "bold"), " ",
                             (f"root {plain(layer.root)}, {len(layer.joints)} joints", "dim"))  # fmt: skip

    return _rich_tree(LayerTree.from_parents(project.parents), label)


def print_project_summary(project: Project, console: Console) -> None:
    """Clips with frames and per-layer tags, and the layer tree."""
    table = Table(title=f"{plain(project.config.name)}: {len(project.clips)} clips")
    table.add_column("clip")
    table.add_column("frames", justify="right")
    table.add_column("seconds", justify="right")
    for layer in project.layers:
        table.add_column(f"{plain(layer.name)} tags")
    for i, clip in enumerate(project.clips):
        tags = [plain(" ".join(project.tags(i, j))) for j in range(len(project.layers))]
        table.add_row(plain(clip.name), str(clip.n_frames), f"{clip.duration:.1f}", *tags)
    console.print(table)
    frames = sum(c.n_frames for c in project.clips)
    fps = project.clips[0].fps
    console.print(f"{frames} frames in all, {frames / fps:.1f} s at {fps:g} fps")
    console.print(layer_tree(project))


def print_graph_info(graph: MultiLayerGraph, console: Console) -> None:
    """Layers as a tree with graph sizes before/after SCC pruning, clips and best OMS matches
    (names from the file with every character a terminal would act on escaped)."""
    names = [plain(n) for n in graph.clip_names]
    frames = sum(c.n_frames for c in graph.clips)
    console.print(
        Text.assemble(
            (plain(graph.name), "bold"),
            f": {len(graph.clips)} clips, {frames} frames at {graph.fps:g} fps, "
            f"window {graph.window}, OMS segment {graph.oms_segment}",
        )
    )
    up = graph.skeleton.up
    if up != "y":
        how = "detected from the motion" if graph.build_info.get("up_detected") else "as the config says"
        console.print(f"up is {up.upper()} in the clip files ({how}): Y-up inside, turned back in what is written")
    resampled = graph.build_info.get("resampled", {})
    if resampled:
        rates = ", ".join(sorted({f"{r:g}" for r in resampled.values()}))
        console.print(f"resampled {len(resampled)} clips from {rates} fps to the project's {graph.fps:g} fps (slerp)")

    def label(i: int) -> Text:
        lg = graph.layers[i]
        b, a = lg.graph.before, lg.graph.after
        return Text.assemble(
            (plain(lg.name), "bold"),
            " ",
            (f"(root {plain(lg.layer.root)}, {len(lg.layer.joints)} joints, threshold {lg.threshold:.2f})", "dim"),
            f" nodes {b.nodes}->{a.nodes}, transitions {b.transition_edges}->{a.transition_edges}, "
            f"clips {b.clips}->{a.clips}",
        )

    console.print(_rich_tree(graph.tree, label))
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
        table.add_column(plain(lg.name))
    for c in shown:
        cells = []
        for li, lg in enumerate(graph.layers):
            cov = coverage[c, li]
            tags = plain(" ".join(lg.tags[c]))
            cells.append(Text(f"{cov:4.0%} {tags}") if cov > 0 else Text.assemble(("--", "red"), f" {tags}"))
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
        more = " ..." if len(rows) > 8 else ""
        console.print(Text.assemble((plain(lg.name), "bold"), " best OMS match: " + "; ".join(rows[:8]) + more))
    print_plausibility(graph, console)
    print_connectivity(graph, console)
    profile = graph.build_info.get("profile")  # a build's Profile, or the JSON a file keeps of it
    profile = profile if isinstance(profile, Profile) else Profile.from_json(profile)
    if profile is not None:
        console.print(profile_table(profile, f"where the build's {profile.seconds:.0f} s and memory went"))


def profile_table(profile: Profile, title: str) -> Table:
    """A build's phases: seconds per layer and in all, and each phase's peak resident memory."""
    layers = list(dict.fromkeys(p.layer for p in profile.phases if p.layer is not None))
    table = Table(title=f"{title} (seconds; peak resident memory in GB)")
    table.add_column("phase", no_wrap=True)
    for name in layers:
        table.add_column(plain(name), justify="right")
    table.add_column("all", justify="right", no_wrap=True)
    table.add_column("share", justify="right", no_wrap=True)
    table.add_column("peak", justify="right", no_wrap=True)
    total = max(profile.seconds, 1e-9)
    for phase, (seconds, peak) in profile.totals().items():
        per = {p.layer: p.seconds for p in profile.phases if p.phase == phase}
        cells = [f"{per[name]:.1f}" if name in per else "" for name in layers]
        table.add_row(plain(phase), *cells, f"{seconds:.1f}", f"{seconds / total:.0%}", f"{peak / 1e9:.2f}")
    how = "" if profile.per_phase_peak else " (peaks since the build started)"
    table.add_row(Text("build", style="bold"), *[""] * len(layers), f"{profile.seconds:.1f}", "100%",
                  f"{profile.peak_bytes / 1e9:.2f}{how}")  # fmt: skip
    return table


def print_plausibility(graph: MultiLayerGraph, console: Console, worst: int = 5) -> None:
    """Per child layer, how many of the (parent clip, part clip) pairs it can play the build
    flagged as implausible, by measure, and the worst of them (the run time avoids them)."""
    names = [plain(n) for n in graph.clip_names]
    for lg in graph.layers:
        if lg.parent < 0:
            continue
        table = lg.plausibility
        head = Text.assemble((plain(lg.name), "bold"), " plausibility:")
        if table is None:
            console.print(head, "not measured (a file from before schema 4: rebuild it to have it)")
            continue
        ratios, flagged = table.ratios, table.flagged
        counts = ", ".join(f"{m} {int(n)}" for m, n in zip(MEASURES, (ratios > 1.0).sum(axis=0), strict=True))
        bounds = " / ".join(f"{b:.1f}" for b in table.bounds)
        order = np.argsort(-ratios.max(axis=1), kind="stable")[: min(worst, int(flagged.sum()))]
        shown = []
        for i in order.tolist():
            m = int(np.argmax(ratios[i]))
            parent, part = (int(x) for x in table.pairs[:, i])
            shown.append(f"{names[parent]} + {names[part]} ({MEASURE_WORDS[MEASURES[m]]}, {table.depths[i, m]:.1f})")
        console.print(head, f"{int(flagged.sum())} of {flagged.size} (parent clip + part clip) pairs flagged "
                      f"({counts}; bounds {bounds})" + (": worst " + "; ".join(shown) if shown else ""))


def _at(graph: MultiLayerGraph, clip: int, frame: int) -> str:
    return f"{plain(graph.clip_names[clip])} {frame / graph.fps:.2f} s"


def coverage_line(graph: MultiLayerGraph, li: int) -> Text:
    """One layer's coverage: clips kept, the share of their frames the graph plays (from each
    clip's first node to its last), the threshold and how it was chosen."""
    lg = graph.layers[li]
    lengths = lg.graph.clip_lengths
    held = np.flatnonzero(lg.graph.after.coverage > 0)
    members = lg.members
    share = held.size / members.size
    played = (lg.graph.after.coverage * lengths)[members].sum() / lengths[members].sum()
    text = Text.assemble(
        (plain(lg.name), "bold"),
        f": keeps {held.size} of {members.size} clips ({share:.0%}; it plays {played:.0%} of their frames) "
        f"at threshold {lg.threshold:.2f}",
    )
    c = lg.connectivity
    if c is None:
        return text
    how = {
        "auto": f"the smallest keeping {c.target:.0%} of the clips and of what the ceiling plays",
        "fixed": "set in the config",
        "quantile": "a quantile of the minima",
    }[c.mode]
    text.append(f" ({how}; ceiling {c.ceiling:.1f}, figure height {c.height:.1f})")
    if c.bridges:
        text.append(f"; {len(c.bridges)} bridge{'s' * (len(c.bridges) > 1)} up to {max(b.rms for b in c.bridges):.2f}")
    if c.rough:
        text.append(f", {len(c.rough)} of them rough (above the ceiling: no bridge under it joins what they join; "
                    "blended longer)")
    return text


def connectivity_notes(graph: MultiLayerGraph, li: int) -> list[Text]:
    """The layer's bridges with their error, and why each lost clip is lost."""
    lg = graph.layers[li]
    c = lg.connectivity
    if c is None:
        return []
    names = [plain(n) for n in graph.clip_names]
    lines = [
        Text(f"  {'rough bridge' if b.rms > c.ceiling else 'bridge'} {_at(graph, b.clip_a, b.frame_a)} <-> "
             f"{_at(graph, b.clip_b, b.frame_b)}, RMS {b.rms:.2f}")
        for b in c.bridges
    ]
    for lost in c.lost:
        others = [names[x] for x in lost.component if x != lost.clip]
        more = f" and {len(others) - NAMED_CLIPS} more" if len(others) > NAMED_CLIPS else ""
        where = (
            f"in a strong part with {', '.join(others[:NAMED_CLIPS])}{more}" if others
            else "in a strong part of its own" if lost.component
            else "in no strong part (every way through it is one-way)"
        )  # fmt: skip
        if lost.keep_at is None:
            fix = ": raise build.ceiling, or drop the clip" if c.mode == "auto" else " (the build looks no further)"
            why = f"no threshold up to {c.reach:.1f} would keep it{fix}"
        elif lost.keep_at > c.ceiling:
            why = f"a threshold of {lost.keep_at:.2f} would keep it, above the ceiling {c.ceiling:.1f}"
        else:
            why = f"a threshold of {lost.keep_at:.2f} would keep it"
        lines.append(Text.assemble("  ", ("lost", "red"), f" {names[lost.clip]}: {where}; {why}"))
    return lines


def hard_to_reach(
    graph: MultiLayerGraph, li: int, seconds: float = HARD_TO_REACH_SECONDS
) -> list[tuple[int, float, int]]:
    """The layer's clips that a typical other clip reaches only in more than ``seconds`` (the
    median over the other clips of its clip-level shortest path, which a path from a given frame
    only exceeds): (clip, those seconds, transitions into it from other clips), the farthest first."""
    lg = graph.layers[li]
    present = lg.graph.clips_present()  # a clip pruned away is reported as lost, not here
    ways = np.array(lg.level.dist, dtype=np.float64)[np.ix_(present, present)]  # (from, to)
    ways[~np.isfinite(ways)] = np.nan
    np.fill_diagonal(ways, np.nan)
    reached = ~np.isnan(ways).all(axis=0)
    typical = np.full(present.size, np.inf)
    typical[reached] = np.nanmedian(ways[:, reached], axis=0)
    t = lg.graph.transitions
    other = t.src_clip != t.dst_clip
    into = np.bincount(t.dst_clip[other], minlength=len(graph.clips))
    far = np.flatnonzero(typical > seconds)
    far = far[np.argsort(-typical[far], kind="stable")]
    return [(int(present[i]), float(typical[i]), int(into[present[i]])) for i in far]


def print_connectivity(graph: MultiLayerGraph, console: Console) -> None:
    """Per layer, a coverage line, then its bridges and lost clips, and the clips hard to reach."""
    for li in [int(i) for i in graph.tree.order]:
        console.print(coverage_line(graph, li), highlight=False)
        for line in connectivity_notes(graph, li):
            console.print(line, highlight=False)
        far = hard_to_reach(graph, li)
        if far:
            listed = ", ".join(f"{plain(graph.clip_names[c])} ({s:.1f} s, {n} transition{'s' * (n != 1)} in)"
                               for c, s, n in far[:NAMED_CLIPS])  # fmt: skip
            more = f" and {len(far) - NAMED_CLIPS} more" if len(far) > NAMED_CLIPS else ""
            then = "the body takes that long to get there" if li == graph.root_layer else (
                "a part asked for one blends in from its parent's motion (fade_in_seconds)")
            console.print(f"  hard to reach from the other clips (typically over {HARD_TO_REACH_SECONDS:g} s): "
                          f"{listed}{more}; {then}", highlight=False)  # fmt: skip
