"""The timeline plot (`mlmg plot timeline`): one lane per layer with the clip it showed over
time, its blends hatched, the commands as flags above, from a run's events file (the lanes
themselves: :mod:`mlmg.apps.timeline`).

Labels are measured as they render and elided ("…") to the room they have, so a minute of many
clips stays readable: a bar too short for a letter is left unlabelled, a command's flag text
ends before the next flag of its row.
"""

from __future__ import annotations

import os
from pathlib import Path

from matplotlib import colormaps
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg, RendererAgg
from matplotlib.colors import to_hex
from matplotlib.figure import Figure
from matplotlib.font_manager import FontProperties
from matplotlib.patches import Patch, Rectangle

from mlmg.apps.timeline import Timeline
from mlmg.apps.viz import plots
from mlmg.apps.viz.plots import DPI

WIDTH_INCHES = 14.0
LANE_INCHES = 0.55
FLAG_ROWS = 3  # command labels take turns over this many rows, so a label may run past its neighbours
BAR = 0.72  # a bar's height, in lanes
_LEFT, _RIGHT = 1.5, 0.25  # inches beside the lanes: the lane names, and a margin
_PALETTE = [to_hex(c) for c in colormaps["tab20"].colors[0::2] + colormaps["tab20"].colors[1::2]]  # strong ones first
ELLIPSIS = "…"


def plot_timeline(tl: Timeline, out: str | os.PathLike[str] = "timeline.png", title: str = "timeline") -> Path:
    """Draw ``tl`` (one bar per segment of each lane, tagged ``gid`` ``"segment"``, its clip its
    label) and write the PNG atomically."""
    n = len(tl.lanes)
    flags_h, axis_h, title_h = 0.25 * FLAG_ROWS + 0.2, 0.9, 0.45
    height = title_h + flags_h + LANE_INCHES * n + axis_h
    fig = Figure(figsize=(WIDTH_INCHES, height), dpi=DPI)
    renderer = FigureCanvasAgg(fig).get_renderer()
    left, right = _LEFT / WIDTH_INCHES, 1 - _RIGHT / WIDTH_INCHES
    lanes_ax = fig.add_axes((left, axis_h / height, right - left, LANE_INCHES * n / height))
    flags_ax = fig.add_axes((left, (axis_h + LANE_INCHES * n) / height, right - left, flags_h / height),
                            sharex=lanes_ax)  # fmt: skip
    end = max(tl.seconds, 1e-3)
    lanes_ax.set_xlim(0, end)
    px_per_s = (right - left) * WIDTH_INCHES * DPI / end
    colours = _colours(tl)
    font = FontProperties(size=8)
    for k, lane in enumerate(tl.lanes):
        y = n - 1 - k
        for s in lane.segments:
            colour = colours[s.clip]
            lanes_ax.add_patch(Rectangle((s.start, y - BAR / 2), s.end - s.start, BAR, facecolor=colour,
                                         alpha=1.0 if s.own else 0.35, edgecolor="white", linewidth=0.6,
                                         gid="segment", label=s.clip))  # fmt: skip
            label = _elided(s.clip, (s.end - s.start) * px_per_s - 6, font, renderer)
            if label:
                lanes_ax.text((s.start + s.end) / 2, y, label, ha="center", va="center", fontproperties=font,
                              color="black" if s.own else "#444444", clip_on=True)  # fmt: skip
        for b in lane.blends:
            lanes_ax.add_patch(Rectangle((b.start, y - BAR / 2), b.end - b.start, BAR, facecolor="none",
                                         hatch="////", edgecolor="#222222" if b.own else "#777777", linewidth=0,
                                         gid="blend"))  # fmt: skip
    names = [_elided(lane.name, _LEFT * DPI - 20, font, renderer) for lane in tl.lanes]
    lanes_ax.set_yticks(range(n - 1, -1, -1), names, fontsize=9)
    lanes_ax.set_ylim(-0.6, n - 0.4)
    lanes_ax.set_xlabel("seconds")
    lanes_ax.grid(axis="x", color="#dddddd", linewidth=0.6)
    lanes_ax.set_axisbelow(True)
    _flags(flags_ax, lanes_ax, tl, px_per_s, renderer)
    fig.legend(
        handles=[Patch(facecolor="#7f7f7f", label="plays its own motion"),
                 Patch(facecolor="#7f7f7f", alpha=0.35, label="shows its parent's"),
                 Patch(facecolor="white", edgecolor="#222222", hatch="////", label="blend"),
                 Patch(facecolor="#c2410c", label="command")],
        loc="lower right", ncol=4, fontsize=8, frameon=False, bbox_to_anchor=(right, 0.0),
    )  # fmt: skip
    heading = f"{len(tl.lanes)} layers, {tl.seconds:.1f} s, {len(tl.commands)} commands"
    room = WIDTH_INCHES * DPI - 40 - _width(f": what each layer played ({heading})", FontProperties(size=11), renderer)
    fig.suptitle(f"{_elided(title, room, FontProperties(size=11), renderer)}: what each layer played ({heading})",
                 fontsize=11, y=1 - 0.12 / height, va="top")  # fmt: skip
    return plots.save_figure(fig, out)


def _flags(ax: Axes, lanes_ax: Axes, tl: Timeline, px_per_s: float, renderer: RendererAgg) -> None:
    """Each command a flag: a line down through the lanes and its text, elided before the next flag of its row."""
    ax.set_ylim(0, FLAG_ROWS)
    ax.set_axis_off()
    font = FontProperties(size=8)
    rows = min(FLAG_ROWS, max(1, len(tl.commands)))
    for i, flag in enumerate(tl.commands):
        row = FLAG_ROWS - 1 - i % rows
        later = tl.commands[i + rows].time if i + rows < len(tl.commands) else tl.seconds
        lanes_ax.axvline(flag.time, color="#c2410c", linewidth=0.8, linestyle=":")
        ax.plot([flag.time, flag.time], [0, row + 0.85], color="#c2410c", linewidth=0.8)
        text = _elided(flag.text, (later - flag.time) * px_per_s - 8, font, renderer)
        if text:
            ax.text(flag.time, row + 0.45, " " + text, ha="left", va="center", fontproperties=font,
                    color="#7c2d12", clip_on=False)  # fmt: skip


def _colours(tl: Timeline) -> dict[str, str]:
    """One colour per clip, the same clip the same colour in every lane."""
    clips = sorted({s.clip for lane in tl.lanes for s in lane.segments})
    return {clip: _PALETTE[i % len(_PALETTE)] for i, clip in enumerate(clips)}


def _width(text: str, font: FontProperties, renderer: RendererAgg) -> float:
    return renderer.get_text_width_height_descent(text, font, ismath=False)[0]


def _elided(text: str, room: float, font: FontProperties, renderer: RendererAgg) -> str:
    """``text`` if it fits in ``room`` pixels, else its longest start that fits with "…" after it
    (at least two characters), else nothing."""
    if room <= 0:
        return ""
    if _width(text, font, renderer) <= room:
        return text
    lo, hi = 0, len(text)
    while lo < hi:  # the longest prefix that fits, with the ellipsis
        mid = (lo + hi + 1) // 2
        if _width(text[:mid] + ELLIPSIS, font, renderer) <= room:
            lo = mid
        else:
            hi = mid - 1
    return text[:lo] + ELLIPSIS if lo >= 2 else ""
