"""Steering (runtime/steering) against two baselines in the same run: a plain graph walk (WALK,
no goal) and "turn the root to face the goal" (the heading snapped toward the goal every frame,
no planner; a standing clip requested once within the radius).

With ``wave`` (when the graph's Upper-Body has WAVE clips) the steered character plays
``WALK with Upper-Body WAVE`` through a script runner, and the share of its frames whose upper
body shows a WAVE clip is reported too.

Per method, from fixed seeds: for goals 3-20 m away in random directions, the distance left at the
end (1 s after the goal is reached, or when the run's time is up; median, p90) and the time to
arrive (until the standing clip plays) against the straight-line distance at the speed of the walks
it played (the clips' own root speed over the frames before the stop began: the time lost to turns,
detours and the stop), and beside it against the WALK clips' mean speed (which also counts the walk
style each seed starts in: the sample's walks go 0.74-1.37 m/s); on random smooth 15 m paths (a
spline through points 3 m apart, each turning up to 50 degrees), the mean and p95 distance of the
root from the path; over all those runs, foot skating against the clips' own (by the frames each
clip gave), the mean Full-Body transition RMS before the stop began (the plain walk never stops;
with the stops' transitions too in the JSON) against the plain walk's, and the steering's cost per
decision: p50 and p99 ms of the thread's CPU time (other programs on a shared machine do not count;
the wall-clock p99 is beside it in the JSON) of each step that planned (every third one) or
searched the stops near a target (one in three between), the whole steering step with its warp and
arrival check. Stick turns (steer only): from a walk, the stick turns 60-150 degrees; seconds until
the heading has turned 10 degrees toward it and until it is within 20 degrees. With ``--sweep``,
those turns and the steered runs' quality per heading warp bound and transition cost weight (issue
24, point 5: latency against transition RMS against skating). Prints JSON and a table.

    python benchmarks/steering.py [--graph bandai.mlmg] [--goals 20] [--paths 10] [--unit 100] [--max-turn 120]
    python benchmarks/steering.py --sweep [--goals 12 --paths 6]
    python benchmarks/steering.py --variant 120fps   # the sample's clips as libraries.py turns them
                                                     # (120fps, mirrored, z-up, ...), through mlmg init
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from libraries import VARIANTS, write_variant
from sample import REPO, sample_graph
from scipy.interpolate import CubicSpline

from mlmg.construct.layers import build_multilayer
from mlmg.graph.store import load_graph, save_graph
from mlmg.project import load_project
from mlmg.project.init import write_default_config
from mlmg.runtime.controller import Controller
from mlmg.runtime.metrics import evaluate, source_foot_skating
from mlmg.runtime.steering.aim import Path as Polyline
from mlmg.runtime.steering.goal import PathGoal, PointGoal
from mlmg.runtime.steering.planner import COST_WEIGHT, SteerGraph
from mlmg.runtime.steering.steerer import MAX_TURN_DEGREES, Steerer
from mlmg.runtime.steering.trajectory import wrap
from mlmg.script.runner import ScriptRunner

WARMUP_STEPS = 30  # walking before the goal is set
RADIUS_M = 0.2
SETTLE_SECONDS = 1.0  # the distance left is measured this long after the goal is reached
METHODS = ("steer", "face", "plain", "wave")  # wave: steer with the upper body waving (if the graph has WAVE)
WAVE_COMMAND = "WALK with Upper-Body WAVE"
WAVE_WARMUP_SECONDS = 4.0  # the runner's command has every part there before the goal is set


def walking(graph) -> list[int]:  # noqa: ANN001 - MultiLayerGraph
    tags = graph.layers[graph.root_layer].tags
    present = set(graph.layers[graph.root_layer].graph.clips_present().tolist())
    return [c for c in sorted(present) if "WALK" in {t.upper() for t in tags[c]}]


def walking_speed(graph, walks: list[int]) -> float:  # noqa: ANN001
    """Mean root speed over the walking clips' frames, units per second."""
    traj = SteerGraph.of(graph).traj
    return float(np.mean(np.concatenate([traj.speed[traj.clip_start[c] : traj.clip_start[c + 1]] for c in walks])))


def character(  # noqa: ANN001 - graph: MultiLayerGraph
    graph, method: str, seed: int, walks: list[int], turn: float, weight: float = COST_WEIGHT
) -> tuple[Controller, Callable]:
    """A walking character and what steps it: the controller, or (``wave``) a script runner
    playing ``WALK with Upper-Body WAVE``, whose part has arrived before the goal is set."""
    c = Controller(graph, start=graph.clip_names[walks[seed % len(walks)]], seed=seed)
    if method == "face":
        c.state.steering = Steerer(max_turn_degrees=1e6, turn_gain=graph.fps, plan=False)
    elif turn != MAX_TURN_DEGREES or weight != COST_WEIGHT:
        c.state.steering = Steerer(max_turn_degrees=turn, cost_weight=weight)
    step = c.step
    if method == "wave":
        runner = ScriptRunner(c, record=False)
        runner.submit(WAVE_COMMAND)
        step = runner.step
        for _ in range(round(WAVE_WARMUP_SECONDS * c.fps)):
            step()
    else:
        c.request(graph.root_layer, walks)
    for _ in range(WARMUP_STEPS):
        step()
    return c, step


def waving(graph) -> np.ndarray | None:  # noqa: ANN001
    """The clips tagged WAVE on the Upper-Body layer (None: the graph has no such layer or tag)."""
    names = [lg.name.lower() for lg in graph.layers]
    if "upper-body" not in names:
        return None
    tags = graph.layers[names.index("upper-body")].tags
    clips = [c for c in range(len(graph.clips)) if "WAVE" in {t.upper() for t in tags[c]}]
    return np.array(clips) if clips else None


def play(c: Controller, step, goal, method: str, limit: int, costs: list[float]) -> dict:  # noqa: ANN001
    """Step until the goal is reached (or ``limit`` steps); the root track, poses, timings and the
    Upper-Body's clip per frame (-1 without that layer)."""
    if method != "plain":
        c.set_goal(goal)
    rot, trans, track, upper, speed = [], [], [], [], []
    layers = [lg.name.lower() for lg in c.graph.layers]
    body = layers.index("upper-body") if "upper-body" in layers else -1
    steer = c.steering
    before = steer.before_step
    traj, root = SteerGraph.of(c.graph).traj, c.state.tracks[c.root]

    def timed(state) -> None:  # noqa: ANN001
        t0, c0, made = time.perf_counter(), time.thread_time(), steer.decisions
        before(state)
        if steer.decisions != made:
            costs.append((time.thread_time() - c0, time.perf_counter() - t0))
        if steer.stopping and not stop_at:
            stop_at.append(state.n_steps)
            stop_index.append(len(rot))

    stop_at: list[int] = []  # the step the stop began (its transitions are the arrival's)
    stop_index: list[int] = []  # and its index among the steps measured
    steer.before_step = timed  # type: ignore[method-assign]
    steps, settle = 0, round(SETTLE_SECONDS * c.fps)
    while steps < limit and not (method != "plain" and c.goal_reached()):
        speed.append(traj.speed[traj.row_at(root.clip, int(root.frame))])
        r, t = step()
        rot.append(r)
        trans.append(t)
        track.append(c.root_position())
        upper.append(c.effective(body)[0] if body >= 0 else -1)
        steps += 1
    played = c.frames_played.copy()  # of the frames measured (not of those settling)
    if c.goal_reached():  # where it comes to rest
        for _ in range(settle):
            step()
    walked = speed[: stop_index[0]] if stop_index and stop_index[0] > 0 else speed
    return {"steps": steps, "rest": c.root_position(), "speed": float(np.mean(walked)) if walked else 0.0,
             "played": played, "stop_at": stop_at[0] if stop_at else None,
            "rot": np.array(rot), "trans": np.array(trans),
            "track": np.array(track), "reached": c.goal_reached(), "turned": steer.turned,
            "upper": np.array(upper)}  # fmt: skip


def walking_rms(c: Controller, stop_at: int | None) -> tuple[list[float], list[float]]:
    """The RMS of the Full-Body transitions taken before the stop began (the plain walk never
    stops), and of every one since, the stop's too."""
    taken = [(start, r) for (start, li, _), r in zip(c.taken, c.transition_rms(), strict=True) if li == c.root]
    return [r for start, r in taken if stop_at is None or start < stop_at], [r for _, r in taken]


def smooth_path(rng: np.random.Generator, start: tuple[float, float], heading: float, unit: float) -> np.ndarray:
    """A 15 m path from ``start`` along ``heading`` at first: a spline through points 3 m apart,
    each leg turning up to 50 degrees, sampled densely and cut at 15 m."""
    points, h = [np.array(start)], heading
    for _ in range(6):
        points.append(points[-1] + 3.0 * unit * np.array([math.sin(h), math.cos(h)]))
        h += math.radians(rng.uniform(-50, 50))
    points = np.array(points)
    spline = CubicSpline(np.arange(len(points)), points, axis=0)
    dense = spline(np.linspace(0, len(points) - 1, 2000))
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(dense, axis=0), axis=1))])
    return dense[arc <= 15.0 * unit][::5]


def quality(graph, runs: list[dict], played: np.ndarray) -> tuple[float, ...]:  # noqa: ANN001
    """Foot skating of the runs, the clips' own over the frames they gave, the mean transition
    RMS before the stops and with them."""
    skating, low = 0.0, 0
    for run in runs:
        m = evaluate(graph.skeleton, run["rot"], run["trans"], graph.fps, [], [])
        skating += m.foot_skating_ratio * run["steps"]
        low += run["steps"]
    source = source_foot_skating(graph.skeleton, list(graph.clips), played)
    rms = [r for run in runs for r in run["rms"]]
    every = [r for run in runs for r in run["rms_all"]]
    return skating / max(low, 1), source, float(np.mean(rms)) if rms else 0.0, float(np.mean(every)) if every else 0.0


def measure(  # noqa: ANN001 - graph: MultiLayerGraph
    graph, method: str, goals: int, paths: int, unit: float, turn: float = MAX_TURN_DEGREES, weight: float = COST_WEIGHT
) -> dict:
    walks = walking(graph)
    speed = walking_speed(graph, walks)
    arrival, ratio, ratio_mean, deviation, runs, costs = [], [], [], [], [], []
    played = np.zeros(len(graph.clips), dtype=np.int64)
    for seed in range(goals):
        rng = np.random.default_rng(seed)
        c, step = character(graph, method, seed, walks, turn, weight)
        x, z = c.root_position()
        d, a = rng.uniform(3.0, 20.0) * unit, rng.uniform(-math.pi, math.pi)
        target = (x + d * math.sin(a), z + d * math.cos(a))
        straight = d / speed
        run = play(c, step, PointGoal(target, RADIUS_M * unit), method, int((2.5 * straight + 10) * graph.fps), costs)
        end = run["rest"]
        arrival.append(math.hypot(end[0] - target[0], end[1] - target[1]) / unit)
        took = run["steps"] / graph.fps if run["reached"] else math.inf
        ratio.append(took / (d / max(run["speed"], 1e-9)))  # at the speed of the walks it played
        ratio_mean.append(took / straight)  # at the WALK clips' mean speed
        run["rms"], run["rms_all"] = walking_rms(c, run["stop_at"])
        played += run["played"]
        runs.append(run)
    for seed in range(paths):
        rng = np.random.default_rng(1000 + seed)
        c, step = character(graph, method, seed, walks, turn, weight)
        points = smooth_path(rng, c.root_position(), c.root_heading(), unit)
        line = Polyline(points)
        limit = int((2.5 * line.total / speed + 10) * graph.fps)
        run = play(c, step, PathGoal(points, RADIUS_M * unit), method, limit, costs)
        deviation.append(line.distance(run["track"][:, 0], run["track"][:, 1]) / unit)
        run["rms"], run["rms_all"] = walking_rms(c, run["stop_at"])
        played += run["played"]
        runs.append(run)
    skating, source, rms, rms_all = quality(graph, runs, played)
    waves = waving(graph)
    upper = np.concatenate([run["upper"] for run in runs])
    dev = np.concatenate(deviation) if deviation else np.zeros(1)
    finite = np.array(ratio)[np.isfinite(ratio)]
    mean_walk = np.array(ratio_mean)[np.isfinite(ratio_mean)]
    ms = np.array(costs) * 1e3 if costs else np.zeros((1, 2))
    seconds = sum(r["steps"] for r in runs) / graph.fps
    return {
        "arrival_m_median": float(np.median(arrival)), "arrival_m_p90": float(np.percentile(arrival, 90)),
        "reached_share": float(np.isfinite(ratio).mean()),
        "time_ratio_median": float(np.median(finite)) if finite.size else math.inf,
        "time_ratio_p90": float(np.percentile(finite, 90)) if finite.size else math.inf,
        "time_ratio_mean_walk_median": float(np.median(mean_walk)) if finite.size else math.inf,
        "time_ratio_mean_walk_p90": float(np.percentile(mean_walk, 90)) if finite.size else math.inf,
        "path_deviation_m_mean": float(np.mean([d.mean() for d in deviation])) if deviation else 0.0,
        "path_deviation_m_p95": float(np.percentile(dev, 95)),
        "skating": skating, "skating_source": source, "skating_ratio": skating / max(source, 1e-9),
        "transition_rms_mean": rms, "transition_rms_mean_with_stops": rms_all,
        "plan_ms_p50": float(np.percentile(ms[:, 0], 50)), "plan_ms_p99": float(np.percentile(ms[:, 0], 99)),
        "plan_wall_ms_p99": float(np.percentile(ms[:, 1], 99)),
        "walking_speed_m_s": speed / unit,
        "upper_body_wave_share": float(np.isin(upper, waves).mean()) if waves is not None else None,
        "warp_deg_per_s_mean": float(np.degrees(sum(r["turned"] for r in runs)) / seconds),
    }  # fmt: skip


def responsiveness(graph, trials: int, turn: float = MAX_TURN_DEGREES, weight: float = COST_WEIGHT) -> dict:  # noqa: ANN001
    """Stick turns: a character walks 0.5-3 s, then the stick turns 60-150 degrees to a side at
    the walks' speed. Seconds until the root's heading has turned 10 degrees toward it (the turn
    began) and until it is within 20 degrees of it (median, p90; inf: not within 3 s)."""
    walks, fps = walking(graph), graph.fps
    speed = walking_speed(graph, walks)
    began, within = [], []
    for seed in range(trials):
        rng = np.random.default_rng(2000 + seed)
        c, step = character(graph, "steer", seed, walks, turn, weight)
        for _ in range(round(rng.uniform(0.5, 3.0) * fps)):
            step()
        h0, side = c.root_heading(), float(rng.choice([-1.0, 1.0]))
        want = h0 + side * math.radians(rng.uniform(60.0, 150.0))
        c.steer((math.sin(want), math.cos(want)), speed)
        times = [math.inf, math.inf]
        for i in range(round(3.0 * fps)):
            step()
            h = c.root_heading()
            if times[0] == math.inf and side * float(wrap(h - h0)) >= math.radians(10.0):
                times[0] = (i + 1) / fps
            if abs(float(wrap(want - h))) <= math.radians(20.0):
                times[1] = (i + 1) / fps
                break
        began.append(times[0])
        within.append(times[1])
    return {"turn_began_s_median": float(np.median(began)),
            "turn_began_s_p90": float(np.percentile(began, 90)),
            "within_20_s_median": float(np.median(within)),
            "within_20_s_p90": float(np.percentile(within, 90))}  # fmt: skip


SWEEP_TURNS = (60.0, 120.0, 180.0, 240.0)  # the heading warp's bound, deg/s
SWEEP_WEIGHTS = (2.0, 6.0, 10.0)  # the planner's weight of a transition's cost
SWEPT = ("skating_ratio", "time_ratio_median", "time_ratio_p90", "arrival_m_median", "arrival_m_p90",
         "path_deviation_m_p95")  # fmt: skip


def sweep(graph, goals: int, paths: int, unit: float, trials: int, plain_rms: float) -> list[dict]:  # noqa: ANN001
    """Latency against transition RMS against foot skating (issue 24, point 5): per warp bound and
    transition cost weight, the stick turns' responsiveness and the steered runs' quality."""
    rows = []
    for turn in SWEEP_TURNS:
        for weight in SWEEP_WEIGHTS:
            r = measure(graph, "steer", goals, paths, unit, turn, weight)
            rows.append({"max_turn_deg_s": turn, "cost_weight": weight, **responsiveness(graph, trials, turn, weight),
                         "rms_vs_plain": r["transition_rms_mean"] / max(plain_rms, 1e-9),
                         **{k: r[k] for k in SWEPT}})  # fmt: skip
    return rows


def variant_graph(name: str, workdir: Path):  # noqa: ANN201 - MultiLayerGraph
    """The sample's clips turned as libraries.py's variant ``name``, through ``mlmg init``'s
    config (tags from the file names, no IDLE: the steering stops in its slowest clips)."""
    folder = workdir / name
    write_variant(sorted((REPO / "data" / "bandai-namco-1").glob("*.bvh")), VARIANTS[name], folder)
    config, path = folder / "project.toml", folder / "graph.mlmg"
    if not config.is_file():
        write_default_config(folder, config)
    if not path.is_file():
        save_graph(build_multilayer(load_project(config)), path)
    return load_graph(path)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--graph", type=Path, default=None)
    parser.add_argument("--goals", type=int, default=20)
    parser.add_argument("--paths", type=int, default=10)
    parser.add_argument("--unit", type=float, default=100.0, help="graph units per metre (Bandai: cm)")
    parser.add_argument("--max-turn", type=float, default=MAX_TURN_DEGREES, help="the heading warp's bound, deg/s")
    parser.add_argument("--variant", choices=sorted(VARIANTS), default=None, help="the sample's clips turned so")
    parser.add_argument("--turns", type=int, default=20, help="stick turns for the responsiveness figures")
    parser.add_argument("--methods", default=",".join(METHODS), help="which of steer,face,plain,wave (steer always)")
    parser.add_argument("--sweep", action="store_true", help="also the warp bound x cost weight table (steer only)")
    parser.add_argument("--workdir", type=Path, default=Path(tempfile.gettempdir()) / "mlmg-steering-variants")
    args = parser.parse_args()
    graph = variant_graph(args.variant, args.workdir) if args.variant else sample_graph(args.graph)
    asked = {"steer", *args.methods.split(",")}
    methods = [m for m in METHODS if m in asked and (m != "wave" or waving(graph) is not None)]
    result = {m: measure(graph, m, args.goals, args.paths, args.unit, args.max_turn) for m in methods}
    plain_rms = result["plain"]["transition_rms_mean"] if "plain" in result else math.nan
    for r in result.values():
        r["rms_vs_plain"] = r["transition_rms_mean"] / max(plain_rms, 1e-9)
    result["steer"].update(responsiveness(graph, args.turns, args.max_turn))
    if args.sweep:
        result["sweep"] = sweep(graph, args.goals, args.paths, args.unit, args.turns, plain_rms)  # type: ignore[assignment]
    print(json.dumps(result, indent=1))
    print()
    print(f"{'method':>6} {'arrive m med':>12} {'p90':>6} {'time x med':>10} {'p90':>6} {'path m mean':>11} "
          f"{'p95':>6} {'skate/src':>9} {'rms/plain':>9} {'plan ms p50':>11} {'p99':>6} {'waving':>6}")  # fmt: skip
    for m in methods:
        r = result[m]
        share = r["upper_body_wave_share"]
        wave = "-" if m != "wave" or share is None else f"{share:.2f}"
        print(f"{m:>6} {r['arrival_m_median']:>12.2f} {r['arrival_m_p90']:>6.2f} {r['time_ratio_median']:>10.2f} "
              f"{r['time_ratio_p90']:>6.2f} {r['path_deviation_m_mean']:>11.2f} {r['path_deviation_m_p95']:>6.2f} "
              f"{r['skating_ratio']:>9.2f} {r['rms_vs_plain']:>9.2f} {r['plan_ms_p50']:>11.3f} "
              f"{r['plan_ms_p99']:>6.3f} {wave:>6}")  # fmt: skip
    r = result["steer"]
    print(f"\nstick turns (steer): began {r['turn_began_s_median']:.2f} s median (p90 {r['turn_began_s_p90']:.2f}), "
          f"within 20 degrees {r['within_20_s_median']:.2f} s (p90 {r['within_20_s_p90']:.2f}); "
          f"time x at the WALK clips' mean speed {r['time_ratio_mean_walk_median']:.2f} "
          f"(p90 {r['time_ratio_mean_walk_p90']:.2f})")  # fmt: skip
    if args.sweep:
        print(f"\n{'deg/s':>6} {'weight':>6} {'began s':>7} {'p90':>5} {'in 20 s':>7} {'p90':>5} {'rms/plain':>9} "
              f"{'skate/src':>9} {'time x':>6} {'p90':>5} {'arrive p90':>10}")  # fmt: skip
        for w in result["sweep"]:
            print(f"{w['max_turn_deg_s']:>6.0f} {w['cost_weight']:>6.1f} {w['turn_began_s_median']:>7.2f} "
                  f"{w['turn_began_s_p90']:>5.2f} {w['within_20_s_median']:>7.2f} {w['within_20_s_p90']:>5.2f} "
                  f"{w['rms_vs_plain']:>9.2f} {w['skating_ratio']:>9.2f} {w['time_ratio_median']:>6.2f} "
                  f"{w['time_ratio_p90']:>5.2f} {w['arrival_m_p90']:>10.2f}")  # fmt: skip


if __name__ == "__main__":
    main()
