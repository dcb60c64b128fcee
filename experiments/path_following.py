"""Path following (Kovar, Gleicher & Pighin 2002, section 5), as a top-down picture.

A steered character (runtime/steering: trajectory matching at the Full-Body transitions plus a
bounded heading warp) is sent along five paths from fixed seeds (a straight line, an L, an S
curve, a loop and a random smooth 15 m path as benchmarks/steering.py makes them) and to three
points, each run from a walk 1 s in; then along the S curve again playing
``WALK with Upper-Body WAVE``, to show the arm keeps its own motion while the root follows. One
panel per run, in metres from where the goal was set (the start heading up): the asked path,
the root's ground track, the Full-Body transitions taken and where it came to rest 1 s after
arriving. The JSON has per run the mean and p95 distance of the track from the path, the
distance left at rest, and the time to arrive against the asked length at the walking clips'
mean speed.

    python experiments/path_following.py [--graph bandai.mlmg] [--out experiments/out] [--unit 100]
"""

from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass, field

import numpy as np
from common import arguments, save_json
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from steering import smooth_path, walking, walking_speed, waving

from mlmg.apps.viz.plots import save_figure
from mlmg.runtime.controller import Controller
from mlmg.runtime.steering.aim import Path as Polyline
from mlmg.runtime.steering.goal import PathGoal, PointGoal
from mlmg.runtime.steering.planner import SteerGraph
from mlmg.script.goals import ARRIVAL_RADIUS_M
from mlmg.script.runner import ScriptRunner

SEED = 0
RANDOM_PATH_SEED = 1004  # benchmarks/steering.py's path generator; this one hooks round 160 degrees
WARMUP_S = 1.0  # walking before the goal is set
SETTLE_S = 1.0  # where it rests is measured this long after arriving
# the asked paths, in metres (right of the start heading, ahead of the start)
S_CURVE = [(1.5 * math.sin(2 * math.pi * f / 12), f) for f in np.linspace(0, 12, 25)]
PATHS = {
    "straight line": [(0.0, 0.0), (0.0, 10.0)],
    "L": [(0.0, 0.0), (0.0, 6.0), (5.0, 6.0)],
    "S curve": S_CURVE,
    "loop": [(2.5 * math.cos(t) - 2.5, 2.5 * math.sin(t)) for t in np.linspace(0, 1.85 * math.pi, 40)],
}
POINTS = {"4 m right, 3 m ahead": (4.0, 3.0), "5 m left, 2 m ahead": (-5.0, 2.0), "2 m right, 6 m back": (2.0, -6.0)}
WAVE = "WALK with Upper-Body WAVE"
POINTS_PANEL = "to three points"
UPPER_COLOURS = ["C1", "C6", "C8", "C9", "C5"]  # not the tracks' C0, C2, C4 nor the stops' C3


@dataclass
class Run:
    """One steered run: the asked path (world units), the root's track and what it took."""

    asked: np.ndarray
    track: list[tuple[float, float]] = field(default_factory=list)
    frames: list[int] = field(default_factory=list)  # the output frame of each track point
    rest: tuple[float, float] = (0.0, 0.0)
    reached: bool = False
    steps: int = 0
    turned: float = 0.0  # radians of heading warp
    upper: list[int] = field(default_factory=list)  # the Upper-Body's clip at each track point (waving runs)
    switches: list[tuple[int, bool]] = field(default_factory=list)  # Full-Body transitions: (frame, into standing)


class Frame:
    """The ground frame a run is drawn in: metres from the start, the start heading up."""

    def __init__(self, origin: tuple[float, float], heading: float, unit: float):
        self.origin, self.unit = np.array(origin), unit
        self.ahead = np.array([math.sin(heading), math.cos(heading)])
        self.right = np.array([-math.cos(heading), math.sin(heading)])  # Y up: +X is a +Z facer's left

    def world(self, local: list[tuple[float, float]]) -> np.ndarray:
        p = np.asarray(local, dtype=np.float64)
        return self.origin + self.unit * (p[:, :1] * self.right + p[:, 1:] * self.ahead)

    def local(self, world: np.ndarray) -> np.ndarray:
        d = (np.asarray(world, dtype=np.float64).reshape(-1, 2) - self.origin) / self.unit
        return np.stack([d @ self.right, d @ self.ahead], axis=1)


def start(graph, walks: list[int], wave: bool) -> tuple[Controller, ScriptRunner | None]:  # noqa: ANN001
    """A character walking for WARMUP_S, through the script runner when it also waves."""
    c = Controller(graph, start=graph.clip_names[walks[SEED % len(walks)]], seed=SEED)
    runner = None
    if wave:
        runner = ScriptRunner(c, record=False)
        runner.submit(WAVE)
    else:
        c.request(graph.root_layer, walks)
    for _ in range(round(WARMUP_S * graph.fps)):
        (runner or c).step()
    return c, runner


def play(graph, goal, c: Controller, runner: ScriptRunner | None, asked: np.ndarray, limit: int) -> Run:  # noqa: ANN001
    """Step until the goal is reached (or ``limit`` steps), then SETTLE_S more."""
    run, taken = Run(asked), len(c.taken)
    upper = graph.layer_index("Upper-Body") if runner is not None else -1
    c.set_goal(goal)
    while run.steps < limit and not c.goal_reached():
        (runner or c).step()
        run.track.append(c.root_position())
        run.frames.append(c.n_steps - 1)
        run.steps += 1
        if upper >= 0:
            run.upper.append(c.effective(upper)[0])
    run.reached = c.goal_reached()
    if run.reached:
        for _ in range(round(SETTLE_S * graph.fps)):
            (runner or c).step()
    run.rest, run.turned = c.root_position(), c.steering.turned
    standing = SteerGraph.of(graph).is_standing
    into = SteerGraph.of(graph).table.dst_clip
    run.switches = [(f, bool(standing[int(into[e])])) for f, li, e in c.taken[taken:] if li == c.root]
    return run


def summary(run: Run, fps: float, speed: float, unit: float, waves: set[int]) -> dict:
    """Deviation from the asked path, distance left at rest, time against the asked length at
    walking speed (for a point: the straight line to it); for a waving run, the share of its
    frames whose upper body played a WAVE clip."""
    line = Polyline(run.asked)
    track = np.array(run.track)
    gap = line.distance(track[:, 0], track[:, 1]) / unit
    end = run.asked[-1]
    straight = line.total / speed
    seconds = run.steps / fps
    figures = {
        "length_m": line.total / unit,
        "deviation_m_mean": float(gap.mean()),
        "deviation_m_p95": float(np.percentile(gap, 95)),
        "arrival_m": math.hypot(run.rest[0] - end[0], run.rest[1] - end[1]) / unit,
        "reached": run.reached,
        "time_s": seconds,
        "straight_time_s": straight,
        "time_ratio": seconds / straight if run.reached else None,
        "transitions": sum(not s for _, s in run.switches),
        "warp_deg_per_s": math.degrees(run.turned) / max(seconds, 1e-9),
    }
    if run.upper:
        figures["upper_wave_share"] = float(np.isin(run.upper, list(waves)).mean())
    return figures


def measure(graph, unit: float) -> tuple[dict[str, tuple[Frame, list[Run]]], dict]:  # noqa: ANN001
    """Every run, with the frame it is drawn in, and the JSON of the figures."""
    walks = walking(graph)
    speed = walking_speed(graph, walks)
    radius = ARRIVAL_RADIUS_M * unit

    def limit(length: float) -> int:
        return int((2.5 * length / speed + 10) * graph.fps)

    panels: dict[str, tuple[Frame, list[Run]]] = {}
    asked = dict(PATHS)
    asked["random 15 m"] = None
    asked[f"S curve, {WAVE}"] = S_CURVE
    for name, local in asked.items():
        c, runner = start(graph, walks, wave=name.endswith(WAVE))
        frame = Frame(c.root_position(), c.root_heading(), unit)
        if local is None:
            points = smooth_path(np.random.default_rng(RANDOM_PATH_SEED), c.root_position(), c.root_heading(), unit)
        else:
            points = frame.world(local)
        run = play(graph, PathGoal(points, radius), c, runner, points, limit(Polyline(points).total))
        panels[name] = (frame, [run])
    runs = []
    for target in POINTS.values():
        c, _ = start(graph, walks, wave=False)
        frame = Frame(c.root_position(), c.root_heading(), unit)
        here, there = frame.world([(0.0, 0.0), target])
        runs.append(play(graph, PointGoal(tuple(there), radius), c, None, np.array([here, there]),
                         limit(float(np.linalg.norm(there - here)))))  # fmt: skip
    panels[POINTS_PANEL] = (frame, runs)
    waves = set(waving(graph).tolist())
    data = {
        "walking_speed_m_s": speed / unit,
        "radius_m": ARRIVAL_RADIUS_M,
        "seed": SEED,
        "random_path_seed": RANDOM_PATH_SEED,
        "start_clip": graph.clip_names[walks[SEED % len(walks)]],
        "paths": {n: summary(r[0], graph.fps, speed, unit, waves) for n, (_, r) in panels.items() if n != POINTS_PANEL},
        "points": {n: summary(r, graph.fps, speed, unit, waves) for n, r in zip(POINTS, runs, strict=True)},
    }
    plain, waved = (np.array(panels[n][1][0].track) for n in ("S curve", f"S curve, {WAVE}"))
    n = min(len(plain), len(waved))
    data["paths"][f"S curve, {WAVE}"]["root_vs_without_wave_m_max"] = float(
        np.linalg.norm(plain[:n] - waved[:n], axis=1).max() / unit
    )
    return panels, data


def draw(panels: dict[str, tuple[Frame, list[Run]]], data: dict, clip_names: list[str]) -> Figure:
    fig = Figure(figsize=(16, 9))
    axes = fig.subplots(2, 4).ravel()
    colours = ["C0", "C2", "C4"]
    for ax, (name, (frame, runs)) in zip(axes, panels.items(), strict=False):
        for i, run in enumerate(runs):
            colour = colours[i] if len(runs) > 1 else "C0"
            asked = frame.local(run.asked)
            track = frame.local(np.array(run.track))
            ax.plot(asked[:, 0], asked[:, 1], "-", color="0.8", lw=6, solid_capstyle="round", zorder=1)
            ax.plot(asked[-1, 0], asked[-1, 1], "x", color="0.3", ms=9, mew=2, zorder=2)
            if run.upper:
                _by_upper_clip(ax, track, run.upper, clip_names)
            else:
                label = f"{list(POINTS)[i]}" if len(runs) > 1 else None
                ax.plot(track[:, 0], track[:, 1], "-", color=colour, lw=1.8, zorder=3, label=label)
            at = {f: k for k, f in enumerate(run.frames)}
            for f, stop in run.switches:
                k = at.get(f, at.get(f - 1))
                if k is not None:
                    ax.plot(*track[k], "s" if stop else "^", color="C3" if stop else "k", ms=5, zorder=4)
            rest = frame.local(np.array(run.rest))[0]
            ax.plot(*rest, "o", color=colour, mec="k", ms=8, zorder=5)
        ax.plot(0, 0, "*", color="gold", mec="k", ms=12, zorder=6)
        if len(runs) > 1 or runs[0].upper:
            ax.legend(loc="lower left" if runs[0].upper else "lower right", fontsize=7.5, framealpha=0.85,
                      title="upper body plays" if runs[0].upper else None, title_fontsize=7.5)  # fmt: skip
        ax.set_title(name + _caption(name, data), fontsize=10)
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, color="0.9")
        ax.tick_params(labelsize=8)
    for ax in axes[len(panels) :]:
        ax.axis("off")
    for ax in axes[4:]:
        ax.set_xlabel("right of the start heading (m)", fontsize=9)
    for ax in axes[::4]:
        ax.set_ylabel("ahead of the start (m)", fontsize=9)
    legend = [
        Line2D([], [], color="0.8", lw=6, label="asked path (for a point: the straight line)"),
        Line2D([], [], marker="x", ls="", color="0.3", mew=2, ms=9, label="asked end"),
        Line2D([], [], color="C0", lw=1.8, label="walked: root ground track"),
        Line2D([], [], marker="^", ls="", color="k", ms=5, label="Full-Body transition taken"),
        Line2D([], [], marker="s", ls="", color="C3", ms=5, label="transition into a standing clip (stop)"),
        Line2D([], [], marker="o", ls="", color="C0", mec="k", ms=8, label=f"at rest, {SETTLE_S:.0f} s after arriving"),
        Line2D([], [], marker="*", ls="", color="gold", mec="k", ms=12, label="where the goal was set"),
    ]  # fmt: skip
    spare = axes[len(panels)] if len(panels) < len(axes) else axes[-1]
    spare.legend(handles=legend, loc="center", frameon=False, fontsize=9.5)
    fig.suptitle(
        f"Path following: asked and walked paths (from {data['start_clip']}, seed {SEED}; walking speed "
        f"{data['walking_speed_m_s']:.2f} m/s; arrival radius {data['radius_m']:.2f} m)",
        fontsize=12,
    )
    fig.tight_layout()
    return fig


def _by_upper_clip(ax, track: np.ndarray, upper: list[int], clip_names: list[str]) -> None:  # noqa: ANN001 - Axes
    """The track in one colour per Upper-Body clip, each stretch joined to the next."""
    clips = np.asarray(upper)
    cuts = np.flatnonzero(np.diff(clips)) + 1
    order = list(dict.fromkeys(clips.tolist()))
    labelled: set[int] = set()
    for lo, hi in zip(np.r_[0, cuts], np.r_[cuts, clips.size], strict=True):
        clip = int(clips[lo])
        colour = UPPER_COLOURS[order.index(clip) % len(UPPER_COLOURS)]
        label = None if clip in labelled else clip_names[clip]
        labelled.add(clip)
        ax.plot(track[lo : hi + 1, 0], track[lo : hi + 1, 1], "-", color=colour, lw=2.2, zorder=3, label=label)


def _caption(name: str, data: dict) -> str:
    if name in data["paths"]:
        s = data["paths"][name]
        line = f"\ndeviation mean {s['deviation_m_mean']:.2f} m, p95 {s['deviation_m_p95']:.2f} m"
        if name.endswith(WAVE):
            line += (f"\nupper body on a WAVE clip {s['upper_wave_share']:.0%} of the time,"
                     f"\nroot within {s['root_vs_without_wave_m_max']:.2f} m of the S curve's above")  # fmt: skip
        return line + f"\nat rest {s['arrival_m']:.2f} m from the end, time {_ratio(s)}"
    left = ", ".join(f"{s['arrival_m']:.2f}" for s in data["points"].values())
    times = ", ".join(_ratio(s) for s in data["points"].values())
    return f"\nat rest from the point (m): {left}\ntime: {times}"


def _ratio(s: dict) -> str:
    return "not reached" if s["time_ratio"] is None else f"{s['time_ratio']:.2f}x"


def check(graph) -> None:  # noqa: ANN001
    """The runs need WALK clips on the body and WAVE clips on an Upper-Body layer (the sample's
    tags): say so in one line (exit 2) on a graph without them."""
    names = [layer.name for layer in graph.layers]
    problem = None
    if not walking(graph):
        problem = f"no clip tagged WALK on {names[graph.root_layer]}: nothing to steer"
    elif waving(graph) is None:
        problem = f"no clip tagged WAVE on an Upper-Body layer (layers: {', '.join(names)})"
    if problem:
        print(f"error: {problem}", file=sys.stderr)
        sys.exit(2)


def main() -> None:
    args, graph = arguments(__doc__, unit=100)
    check(graph)
    panels, data = measure(graph, float(args.unit))
    save_figure(draw(panels, data, list(graph.clip_names)), args.out / "path_following.png")
    save_json(data, args.out / "path_following.json")
    print(json.dumps(data, indent=1))
    print(f"wrote {args.out / 'path_following.png'}")


if __name__ == "__main__":
    main()
