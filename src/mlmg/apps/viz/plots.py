"""Pictures of a built graph, for people: the distance between two clips (thesis fig. 3.3), a
layer's OMS table, its motion-level graph and its coverage against threshold.

Everything is drawn on a bare :class:`matplotlib.figure.Figure` with the Agg canvas, never
through pyplot, so no display or global backend state is involved and plots can be made from
threads (the server). Each function renders the PNG to memory and writes it atomically, so a
viewer never sees half a file. Darker always means more similar (smaller distance or cost).
"""

from __future__ import annotations

import io
import math
import os
import textwrap
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.cm import ScalarMappable
from matplotlib.colors import Normalize
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, FancyArrowPatch, Rectangle

from mlmg.construct.candidates import BRIDGE_PENALTY as BRIDGE_COST
from mlmg.construct.distance import distance_block, find_local_minima
from mlmg.errors import MlmgError
from mlmg.fileio import atomic_write_bytes
from mlmg.graph.multilayer import LayerGraph, MultiLayerGraph
from mlmg.motion.clip import cloud_mask, layer_points
from mlmg.names import NameIndex

__all__ = [
    "PlotError",
    "distance_matrix",
    "plot_connectivity",
    "plot_distance",
    "plot_motion_graph",
    "plot_oms",
    "save_figure",
]

DPI = 120
CMAP = "magma"  # dark = similar, in every plot
_MAX_ANNOTATED = 30  # OMS tables up to this many clips get their values written in the cells
_PALETTE = [f"C{i}" for i in (0, 1, 2, 3, 4, 5, 6, 8, 9)]  # tab10 without its grey, which means "pruned"


class PlotError(MlmgError):
    """A plot request naming a clip or layer the graph does not have, or an unwritable output."""


# --------------------------------------------------------------------------------------------
# Names
# --------------------------------------------------------------------------------------------


def _pick(kind: str, name: str, choices: list[str]) -> int:
    """Index of ``name`` among ``choices`` ignoring case, or a PlotError with close matches."""
    return NameIndex(choices, kind, PlotError).find(name)


def _layer(graph: MultiLayerGraph, layer: str | None) -> LayerGraph:
    """The named layer (any case), the root layer when None."""
    if layer is None:
        return graph.layers[graph.root_layer]
    return graph.layers[_pick("layer", layer, [lg.name for lg in graph.layers])]


def _member_clip(graph: MultiLayerGraph, lg: LayerGraph, name: str) -> int:
    clip = _pick("clip", name, graph.clip_names)
    if clip not in lg.members:
        raise PlotError(f"clip {graph.clip_names[clip]!r} is left out of layer {lg.name!r} (see its config)")
    return clip


# --------------------------------------------------------------------------------------------
# Output
# --------------------------------------------------------------------------------------------


TITLE_MARGIN_PX = 4  # room a title keeps from the figure's edges
TITLE_REFITS = 6  # wrapping rounds at most (one or two suffice: each narrows by the measured overflow)


def fit_titles(fig: Figure) -> None:
    """Wrap each axes title at spaces until it lies inside the figure: the layout makes room for a
    title's height but not its width, so a line wider than the picture is cut at both edges."""
    renderer = fig.canvas.get_renderer()
    texts = {ax.title: ax.title.get_text() for ax in fig.axes if ax.title.get_text()}
    widths = {title: max(map(len, text.splitlines())) for title, text in texts.items()}
    for _ in range(TITLE_REFITS):
        fig.draw_without_rendering()
        fits = True
        for title, text in texts.items():
            extent = title.get_window_extent(renderer)
            centre = (extent.x0 + extent.x1) / 2
            room = 2 * (min(centre - fig.bbox.x0, fig.bbox.x1 - centre) - TITLE_MARGIN_PX)
            if extent.width <= room:
                continue
            fits = False
            widths[title] = max(1, min(widths[title] - 1, int(widths[title] * room / extent.width)))
            title.set_text("\n".join(w for line in text.splitlines() for w in textwrap.wrap(line, widths[title])))
        if fits:
            return


def save_figure(fig: Figure, out: str | os.PathLike[str]) -> Path:
    """Render to PNG bytes (its titles fitted), then write atomically: a viewer never sees half a picture."""
    path = Path(out)
    if not path.parent.is_dir():
        raise PlotError(f"cannot write {path}: folder {path.parent} does not exist")
    FigureCanvasAgg(fig)
    fit_titles(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI)
    try:
        atomic_write_bytes(path, buf.getvalue())
    except OSError as exc:
        raise PlotError(f"cannot write {path}: {exc.strerror}") from None
    return path


def _text_colour(rgba: tuple[float, ...]) -> str:
    """Black on light cells, white on dark ones (perceived luminance)."""
    r, g, b = rgba[:3]
    return "black" if 0.299 * r + 0.587 * g + 0.114 * b > 0.5 else "white"


# --------------------------------------------------------------------------------------------
# Distance between two clips (thesis fig. 3.3)
# --------------------------------------------------------------------------------------------


def distance_matrix(graph: MultiLayerGraph, clip_a: str, clip_b: str, layer: str | None = None) -> np.ndarray:
    """RMS point error of every window of clip A against every window of clip B on a layer.

    Recomputed from the motion stored in the graph with the same points, weights and
    alignment rule as the build, so the picture shows what the build saw. Rows are A's window
    starts, columns B's.
    """
    lg = _layer(graph, layer)
    return _distance(graph, lg, _member_clip(graph, lg, clip_a), _member_clip(graph, lg, clip_b))


def _distance(graph: MultiLayerGraph, lg: LayerGraph, a: int, b: int) -> np.ndarray:
    weights = lg.weights[cloud_mask(graph.skeleton, lg.layer)]
    pa, pb = (layer_points(*graph.clips[c].global_transforms(), graph.skeleton, lg.layer) for c in (a, b))
    rms, *_ = distance_block(pa, pb, weights, graph.window, align=lg.parent < 0)
    return rms


def plot_distance(
    graph: MultiLayerGraph,
    clip_a: str,
    clip_b: str,
    layer: str | None = None,
    out: str | os.PathLike[str] = "distance.png",
    *,
    units: str = "cm",
) -> Path:
    """Heatmap of the windowed distance between two clips with the graph's transitions on it.

    Each transition of the layer's graph between the two clips sits on the cell of its window
    pair: A->B at (A's leaving frame, B's landing window), B->A at the same cell read the other
    way. Strict local minima under the layer threshold that the graph does not use (pruned by
    SCC, or ruled out by the config) are drawn too, so a missing edge can be explained. The
    white line is the layer threshold.
    """
    lg = _layer(graph, layer)
    a, b = _member_clip(graph, lg, clip_a), _member_clip(graph, lg, clip_b)
    d = _distance(graph, lg, a, b)
    name_a, name_b = graph.clip_names[a], graph.clip_names[b]
    n_a, n_b = d.shape
    t = lg.graph.transitions
    fwd = (t.src_clip == a) & (t.dst_clip == b)
    back = (t.src_clip == b) & (t.dst_clip == a) & (a != b)
    used = set(zip(t.src_frame[fwd].tolist(), t.dst_frame[fwd].tolist(), strict=True))
    used |= set(zip(t.dst_frame[back].tolist(), t.src_frame[back].tolist(), strict=True))
    rows, cols = find_local_minima(d)
    spare = (d[rows, cols] <= lg.threshold) & ((a != b) | (np.abs(rows - cols) >= graph.window))
    spare &= np.array([(r, c) not in used for r, c in zip(rows.tolist(), cols.tolist(), strict=True)], dtype=bool)

    ratio = min(max(n_a / n_b, 0.35), 1.3)
    fig = Figure(figsize=(8.6, 2.6 + 5.8 * ratio), layout="constrained")
    ax = fig.add_subplot()
    vmax = float(np.quantile(d, 0.98))
    extent = (-0.5, n_b - 0.5, -0.5, n_a - 0.5)
    image = ax.imshow(
        d, cmap=CMAP, vmin=0.0, vmax=vmax, origin="lower", aspect="auto", extent=extent, interpolation="nearest"
    )
    bar = fig.colorbar(image, ax=ax, extend="max" if d.max() > vmax else "neither", shrink=0.9)
    bar.set_label(f"RMS point error over {graph.window} frames ({units}); darker = more similar")
    bar.ax.axhline(lg.threshold, color="white", lw=1.2)
    if d.min() < lg.threshold:
        ax.contour(d, levels=[lg.threshold], colors="white", linewidths=0.8, origin="lower", extent=extent)
    ax.scatter(cols[spare], rows[spare], s=14, marker="s", facecolors="none", edgecolors="#bbbbbb", lw=0.8)
    ax.scatter(t.dst_frame[fwd], t.src_frame[fwd], s=36, marker="o", facecolors="none", edgecolors="#00e5ff", lw=1.1)
    if a != b:
        ax.scatter(t.src_frame[back], t.dst_frame[back], s=30, marker="+", color="#7cff4d", lw=1.0)
    ax.set_xlim(extent[0], extent[1])
    ax.set_ylim(extent[2], extent[3])
    ax.set_xlabel(f"{name_b}: first frame of the window")
    ax.set_ylabel(f"{name_a}: first frame of the window")
    lines = [
        f"{lg.name}: {name_a} vs {name_b}, window {graph.window}, threshold {lg.threshold:.2f} {units}",
        f"{int(fwd.sum())} transitions {name_a} \u2192 {name_b}"
        + (f", {int(back.sum())} {name_b} \u2192 {name_a}" if a != b else "")
        + f"; smallest distance {d.min():.2f} {units}",
    ]
    worst = float(t.rms[fwd | back].max(initial=0.0))
    if worst > lg.threshold * (1 + 1e-9):
        lines.append(f"transitions up to {worst:.1f} {units}: the config sets a looser threshold for this pair")
    pruned = [name for name, c in ((name_a, a), (name_b, b)) if c not in lg.clips_in_graph()]
    if pruned:
        lines.append(f"{' and '.join(dict.fromkeys(pruned))}: pruned from the graph by SCC")
    ax.set_title("\n".join(lines), fontsize=11)
    handles = [
        Line2D([], [], ls="none", marker="o", mfc="none", mec="#00e5ff", label=f"transition {name_a} \u2192 {name_b}"),
        Line2D([], [], ls="none", marker="s", mfc="none", mec="#999999", label="local minimum below threshold, unused"),
        Line2D([], [], color="black", lw=1.0, label=f"threshold {lg.threshold:.2f} {units} (white on the map)"),
    ]
    if a != b:
        handles.insert(
            1, Line2D([], [], ls="none", marker="+", color="#3cb81e", label=f"transition {name_b} \u2192 {name_a}")
        )
    fig.legend(handles=handles, loc="outside lower center", ncol=2, fontsize=8, frameon=False)
    return save_figure(fig, out)


# --------------------------------------------------------------------------------------------
# OMS table
# --------------------------------------------------------------------------------------------


def plot_oms(
    graph: MultiLayerGraph,
    layer: str | None = None,
    out: str | os.PathLike[str] = "oms.png",
    *,
    units: str = "cm",
) -> Path:
    """A layer's Overall Motion Similarity table over its member clips, best match per row boxed.

    The best match of a row is the other clip with the lowest OMS (the clip itself, on the
    diagonal, is the reference and is left out), which is what the run time picks for that
    layer when the parent plays the row's clip.
    """
    lg = _layer(graph, layer)
    members = np.asarray(lg.members)
    names = [graph.clip_names[c] for c in members]
    table = lg.oms[np.ix_(members, members)]
    n = members.size
    cell = 0.48 if n <= _MAX_ANNOTATED else max(0.08, 12.0 / n)
    label_room = 0.075 * max(len(s) for s in names) + 0.3
    side = n * cell
    fig = Figure(figsize=(side + label_room + 1.6, side + label_room + 1.1), layout="constrained")
    ax = fig.add_subplot()
    finite = table[np.isfinite(table)]
    norm = Normalize(vmin=float(finite.min()), vmax=float(finite.max())) if finite.size else Normalize(0, 1)
    image = ax.imshow(np.ma.masked_invalid(table), cmap=CMAP, norm=norm, interpolation="nearest")
    bar = fig.colorbar(image, ax=ax, shrink=0.8, pad=0.01)
    bar.set_label(f"OMS ({units}): mean over segment pairs of the smallest RMS error; darker = more similar")
    font = 9 if n <= 15 else 8 if n <= 24 else min(7.0, 0.8 * 72 * cell)  # labels no taller than a cell
    ticks = np.arange(n)
    rotation = 60 if n <= _MAX_ANNOTATED else 90
    ax.set_xticks(ticks, names, rotation=rotation, ha="right", va="center", rotation_mode="anchor", fontsize=font)
    ax.set_yticks(ticks, names, fontsize=font)
    ax.set_xlabel("candidate clip")
    ax.set_ylabel("parent's current clip (reference)")
    if n <= _MAX_ANNOTATED:
        for r in range(n):
            for c in range(n):
                if np.isfinite(table[r, c]):
                    colour = _text_colour(image.cmap(norm(table[r, c])))
                    style = "italic" if r == c else "normal"
                    ax.text(
                        c,
                        r,
                        f"{table[r, c]:.1f}",
                        ha="center",
                        va="center",
                        fontsize=font - 1,
                        color=colour,
                        fontstyle=style,
                        in_layout=False,  # inside its cell: the layout need not measure each of n * n texts
                    )
    off = table.copy()
    np.fill_diagonal(off, np.inf)
    for r in range(n):
        if np.isfinite(off[r]).any():
            c = int(np.argmin(off[r]))
            ax.add_patch(Rectangle((c - 0.5, r - 0.5), 1, 1, fill=False, edgecolor="#00e5ff", lw=1.8))
    flagged = _flagged_cells(lg, members)
    rows, cols = np.nonzero(flagged)
    ax.plot(cols, rows, linestyle="none", marker="x", color="#ff2d55", markersize=max(3.0, 0.55 * 72 * cell),
            markeredgewidth=1.4)
    ax.set_title(
        f"{lg.name}: Overall Motion Similarity, {graph.oms_segment}-frame segments, {n} clips\n"
        "lower = more similar; cyan box = best match per row (diagonal"
        + (", in italics," if n <= _MAX_ANNOTATED else "")
        + " left out)"
        + ("" if lg.plausibility is None else f"; red x = looks implausible ({rows.size} pairs, avoided at run time)"),
        fontsize=10,
    )
    return save_figure(fig, out)


def _flagged_cells(lg: LayerGraph, members: np.ndarray) -> np.ndarray:
    """The OMS table's cells (parent's clip, candidate) whose pair the build flagged as implausible."""
    if lg.plausibility is None:
        return np.zeros((members.size, members.size), dtype=bool)
    return lg.plausibility.badness(members[:, None], members[None, :]) > 1.0


# --------------------------------------------------------------------------------------------
# Motion-level graph
# --------------------------------------------------------------------------------------------


def _group(tags: tuple[str, ...]) -> str:
    return tags[0] if tags else "(no tag)"


def _rough_pairs(lg: LayerGraph) -> set[tuple[int, int]]:
    """The (source, destination) clips whose cheapest transition is a rough bridge."""
    c = lg.connectivity
    if c is None or not c.rough:
        return set()
    t = lg.graph.transitions
    out = set()
    for e in np.flatnonzero(c.rough_mask(t)):
        a, b = int(t.src_clip[e]), int(t.dst_clip[e])
        if t.cost[e] <= lg.level.cost[a, b]:
            out.add((a, b))
    return out


def plot_motion_graph(
    graph: MultiLayerGraph,
    layer: str | None = None,
    out: str | os.PathLike[str] = "graph.png",
    *,
    units: str = "cm",
) -> Path:
    """A layer's clip-to-clip graph: clips on a circle grouped by their first tag, an arrow
    a -> b where some transition leaves a for b, drawn darker and thicker the cheaper the
    cheapest one is. Member clips the SCC pruning removed are grey: no walk reaches them.
    """
    lg = _layer(graph, layer)
    members = [int(c) for c in lg.members]
    present = set(lg.clips_in_graph().tolist())
    order = sorted(members, key=lambda c: (_group(lg.tags[c]), graph.clip_names[c]))
    n = len(order)
    angle = {c: math.pi / 2 - 2 * math.pi * i / n for i, c in enumerate(order)}
    pos = {c: (math.cos(angle[c]), math.sin(angle[c])) for c in order}
    radius = min(0.07, 0.9 * math.sin(math.pi / n)) if n > 1 else 0.07
    groups = sorted({_group(lg.tags[c]) for c in order})
    colour = {g: _PALETTE[i % len(_PALETTE)] for i, g in enumerate(groups)}

    cost = lg.level.cost
    edges = [(a, b, float(cost[a, b])) for a in order for b in order if a != b and np.isfinite(cost[a, b])]
    bridges = [e for e in edges if e[2] >= BRIDGE_COST]  # the cheapest way between the two is a bridge
    edges = [e for e in edges if e[2] < BRIDGE_COST]
    side = min(max(8.0, 0.09 * n), 16.0)  # drawing area, inches: room for many labels
    fig = Figure(figsize=(side + 3.0, side + 1.0), layout="constrained")
    ax = fig.add_subplot()
    ax.set_aspect("equal")
    ax.axis("off")
    costs = [e[2] for e in edges]
    norm = Normalize(vmin=min(costs, default=0.0), vmax=max(costs, default=1.0) + 1e-9)
    scale = ScalarMappable(norm=norm, cmap="viridis")
    fig.colorbar(scale, ax=ax, shrink=0.6, pad=0.02).set_label(
        "cheapest transition cost 1 - exp(-s/\u03c3); darker, thicker = cheaper"
    )
    for a, b, c in sorted(edges, key=lambda e: -e[2]):  # cheap edges last, on top
        start, end = np.array(pos[a]), np.array(pos[b])
        rim = radius * (end - start) / np.linalg.norm(end - start)  # start and end on the node rims
        strength = 1.0 - norm(c)
        ax.add_patch(
            FancyArrowPatch(
                start + rim,
                end - rim,
                connectionstyle="arc3,rad=0.12",
                arrowstyle="-|>",
                mutation_scale=8 + 8 * strength,
                lw=0.3 + 2.0 * strength,
                color=scale.to_rgba(c),
                alpha=0.35 + 0.6 * strength,
                shrinkA=0,
                shrinkB=1,
                zorder=1,
            )
        )
    rough = _rough_pairs(lg)
    for a, b, _ in bridges:
        start, end = np.array(pos[a]), np.array(pos[b])
        rim = radius * (end - start) / np.linalg.norm(end - start)
        ax.add_patch(
            FancyArrowPatch(
                start + rim, end - rim, connectionstyle="arc3,rad=0.12", arrowstyle="-|>", mutation_scale=10,
                lw=1.2, ls=":" if (a, b) in rough else "--", color="black" if (a, b) in rough else "C3",
                shrinkA=0, shrinkB=1, zorder=2,
            )
        )  # fmt: skip
    font = 9 if n <= 24 else 7 if n <= 48 else 6
    for c in order:
        x, y = pos[c]
        alive = c in present
        face = colour[_group(lg.tags[c])] if alive else "#dddddd"
        ax.add_patch(
            Circle(
                (x, y),
                radius,
                facecolor=face,
                edgecolor="black" if alive else "#999999",
                lw=1.0,
                ls="-" if alive else "--",
                zorder=3,
            )
        )
        deg = math.degrees(angle[c]) % 360
        left = 90 < deg < 270
        lx, ly = (1.0 + radius + 0.04) * x, (1.0 + radius + 0.04) * y
        ax.text(
            lx,
            ly,
            graph.clip_names[c],
            fontsize=font,
            color="black" if alive else "#888888",
            ha="right" if left else "left",
            va="center",
            rotation=deg - 180 if left else deg,
            rotation_mode="anchor",
            zorder=4,
        )
    # labels stick out radially: solve reach = 1 + gap + label * (2 * reach / axes size) for reach
    label_in = 0.6 * font / 72 * max(len(graph.clip_names[c]) for c in order)
    reach = (1.0 + radius + 0.06) / max(1.0 - 2.0 * label_in / side, 0.3)
    ax.set_xlim(-reach, reach)
    ax.set_ylim(-reach, reach)
    handles = [Line2D([], [], ls="none", marker="o", ms=9, mfc=colour[g], mec="black", label=g) for g in groups]
    handles.append(
        Line2D([], [], ls="--", marker="o", ms=9, mfc="#dddddd", mec="#999999", color="#999999", label="pruned by SCC")
    )
    if any((a, b) not in rough for a, b, _ in bridges):
        handles.append(Line2D([], [], ls="--", color="C3", label="bridge (joins a group the threshold left out)"))
    if any((a, b) in rough for a, b, _ in bridges):
        handles.append(Line2D([], [], ls=":", color="black", label="rough bridge (above the ceiling)"))
    ax.legend(
        handles=handles, title="first tag", loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=8, frameon=False
    )
    ax.set_title(
        f"{lg.name}: motion-level graph, {len(present & set(order))} of {n} clips kept, "
        f"{len(edges) + len(bridges)} clip-to-clip edges (threshold {lg.threshold:.2f} {units})",
        fontsize=11,
    )
    return save_figure(fig, out)


# --------------------------------------------------------------------------------------------
# Connectivity: coverage against threshold
# --------------------------------------------------------------------------------------------


def plot_connectivity(
    graph: MultiLayerGraph, layer: str | None = None, out: str | os.PathLike[str] = "connectivity.png"
) -> Path:
    """Share of the clips and of the frames it plays in the largest strong component against the
    threshold (from the build's record, measured at the dots), with the chosen threshold, the
    target, the ceiling and what the bridges added marked."""
    lg = _layer(graph, layer)
    c = lg.connectivity
    if c is None or c.curve.size == 0:
        raise PlotError(f"layer {lg.name!r} has no connectivity record: rebuild the graph with this mlmg")
    held = np.flatnonzero(lg.graph.after.coverage > 0)
    final = held.size / lg.members.size
    fig = Figure(figsize=(8.5, 5.0), layout="constrained")
    ax = fig.add_subplot()
    x, clips, frames = c.curve.T
    # measured at the dots (the build's probes); between two dots the share is somewhere in between
    ax.step(x, clips, where="post", color="C0", lw=2.0, marker=".", ms=4, label="clips in the largest strong component")
    ax.step(x, frames, where="post", color="C1", lw=1.4, ls="--", label="the frames it plays")
    ax.axvspan(c.ceiling, max(float(x.max()), c.ceiling) * 1.05, color="#cccccc", alpha=0.6, lw=0)
    ax.axvline(c.ceiling, color="#777777", lw=1.0, label=f"ceiling {c.ceiling:.1f} (figure height {c.height:.0f})")
    if c.mode == "auto":
        ax.axhline(c.target, color="C2", lw=1.0, ls=":", label=f"target {c.target:.0%}")
        at_ceiling = float(frames[max(np.searchsorted(x, c.ceiling, side="right") - 1, 0)])
        ax.axhline(c.target * at_ceiling, color="C1", lw=1.0, ls=":",
                   label=f"frames: {c.target:.0%} of what the ceiling plays")  # fmt: skip
    at = float(clips[np.searchsorted(x, c.threshold, side="right") - 1])
    how = {"auto": "chosen", "fixed": "set in the config", "quantile": "quantile"}[c.mode]
    ax.plot([c.threshold], [at], "o", ms=9, mfc="C3", mec="black", zorder=5, label=f"{how}: {c.threshold:.2f}")
    ax.axvline(c.threshold, color="C3", lw=0.8, alpha=0.6)
    if c.bridges:
        worst = max(b.rms for b in c.bridges)
        ax.plot(
            [c.threshold], [final], "*", ms=14, mfc="C4", mec="black", zorder=6,
            label=f"with {len(c.bridges)} bridge{'s' * (len(c.bridges) > 1)} (up to {worst:.1f}): {final:.0%}",
        )  # fmt: skip
    ax.set_xlim(0, max(float(x.max()), c.ceiling) * 1.05)
    ax.set_ylim(0, 1.04)
    ax.set_xlabel("threshold (RMS point error, skeleton units)")
    ax.set_ylabel("share of the layer's clips / frames")
    ax.yaxis.set_major_formatter(lambda v, _: f"{v:.0%}")
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    title = f"{lg.name}: {held.size} of {lg.members.size} clips kept"
    if c.lost:
        names = ", ".join(graph.clip_names[x.clip] for x in c.lost[:6]) + (" ..." if len(c.lost) > 6 else "")
        title += f"; lost: {names}"
    ax.set_title(title, fontsize=11)
    return save_figure(fig, out)
