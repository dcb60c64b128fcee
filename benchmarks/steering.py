"""Steering (runtime/steering) against two baselines in the same run: a plain graph walk (WALK,
no goal) and "turn the root to face the goal" (the heading snapped toward the goal every frame,
no planner; a standing clip requested once within the radius).

Per method, from fixed seeds: for goals 3-20 m away in random directions, the distance left at
the end (1 s after the goal is reached, or when the run's time is up; median, p90) and the time
to arrive against the straight-line distance at the walking clips' speed (the mean root speed
over the WALK clips' frames); on random smooth 15 m paths (a spline through points 3 m apart,
each turning up to 50 degrees), the mean and p95 distance of the root from the path; over all
those runs, foot skating against the clips' own (by the frames each clip gave), the mean
Full-Body transition RMS (less the stops into a standing clip) against the plain walk's, and
the steering's cost per decision: p50 and p99 ms of the thread's CPU time (other programs on a
shared machine do not count; the wall-clock p99 is beside it in the JSON) of each step that
planned (every third one) or searched the stops near a target (one in three between), the whole
steering step with its warp and arrival check. Prints JSON and a table.

    python benchmarks/steering.py [--graph bandai.mlmg] [--goals 20] [--paths 10] [--unit 100] [--max-turn 120]
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np
from sample import sample_graph
from scipy.interpolate import CubicSpline

from mlmg.runtime.controller import Controller
from mlmg.runtime.metrics import evaluate, source_foot_skating
from mlmg.runtime.steering.aim import Path as Polyline
from mlmg.runtime.steering.goal import PathGoal, PointGoal
from mlmg.runtime.steering.planner import SteerGraph
from mlmg.runtime.steering.steerer import MAX_TURN_DEGREES, Steerer

WARMUP_STEPS = 30  # walking before the goal is set
RADIUS_M = 0.2
SETTLE_SECONDS = 1.0  # the distance left is measured this long after the goal is reached
METHODS = ("steer", "face", "plain")


def walking(graph) -> list[int]:  # noqa: ANN001 - MultiLayerGraph
    tags = graph.layers[graph.root_layer].tags
    present = set(graph.layers[graph.root_layer].graph.clips_present().tolist())
    return [c for c in sorted(present) if "WALK" in {t.upper() for t in tags[c]}]


def walking_speed(graph, walks: list[int]) -> float:  # noqa: ANN001
    """Mean root speed over the walking clips' frames, units per second."""
    traj = SteerGraph.of(graph).traj
    return float(np.mean(np.concatenate([traj.speed[traj.clip_start[c] : traj.clip_start[c + 1]] for c in walks])))


def character(graph, method: str, seed: int, walks: list[int], turn: float) -> Controller:  # noqa: ANN001
    c = Controller(graph, start=graph.clip_names[walks[seed % len(walks)]], seed=seed)
    if method == "face":
        c.steering = Steerer(max_turn_degrees=1e6, turn_gain=graph.fps, plan=False)
    elif turn != MAX_TURN_DEGREES:
        c.steering = Steerer(max_turn_degrees=turn)
    c.request(graph.root_layer, walks)
    for _ in range(WARMUP_STEPS):
        c.step()
    return c


def play(c: Controller, goal, method: str, limit: int, costs: list[float]) -> dict:  # noqa: ANN001
    """Step until the goal is reached (or ``limit`` steps); the root track, poses and timings."""
    if method != "plain":
        c.set_goal(goal)
    rot, trans, track = [], [], []
    steer = c.steering
    before = steer.before_step

    def timed(state) -> None:  # noqa: ANN001
        t0, c0, made = time.perf_counter(), time.thread_time(), steer.decisions
        before(state)
        if steer.decisions != made:
            costs.append((time.thread_time() - c0, time.perf_counter() - t0))

    steer.before_step = timed  # type: ignore[method-assign]
    steps, settle = 0, round(SETTLE_SECONDS * c.fps)
    while steps < limit and not (method != "plain" and c.goal_reached()):
        r, t = c.step()
        rot.append(r)
        trans.append(t)
        track.append(c.root_position())
        steps += 1
    played = c.frames_played.copy()  # of the frames measured (not of those settling)
    if c.goal_reached():  # where it comes to rest
        for _ in range(settle):
            c.step()
    return {"steps": steps, "rest": c.root_position(), "played": played, "rot": np.array(rot), "trans": np.array(trans),
            "track": np.array(track), "reached": c.goal_reached(), "turned": steer.turned}  # fmt: skip


def walking_rms(c: Controller) -> list[float]:
    """The RMS of the Full-Body transitions taken, less those into a standing clip (the stop on
    arrival, which the plain walk never makes)."""
    sg = SteerGraph.of(c.graph)
    into = sg.table.dst_clip
    return [r for (_, li, e), r in zip(c.taken, c.transition_rms(), strict=True)
            if li == c.root and int(into[e]) not in sg.standing]  # fmt: skip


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


def quality(graph, runs: list[dict], played: np.ndarray) -> tuple[float, float, float]:  # noqa: ANN001
    """Foot skating of the runs, the clips' own over the frames they gave, the mean transition RMS."""
    skating, low = 0.0, 0
    for run in runs:
        m = evaluate(graph.skeleton, run["rot"], run["trans"], graph.fps, [], [])
        skating += m.foot_skating_ratio * run["steps"]
        low += run["steps"]
    source = source_foot_skating(graph.skeleton, list(graph.clips), played)
    rms = [r for run in runs for r in run["rms"]]
    return skating / max(low, 1), source, float(np.mean(rms)) if rms else 0.0


def measure(graph, method: str, goals: int, paths: int, unit: float, turn: float = MAX_TURN_DEGREES) -> dict:  # noqa: ANN001
    walks = walking(graph)
    speed = walking_speed(graph, walks)
    arrival, ratio, deviation, runs, costs = [], [], [], [], []
    played = np.zeros(len(graph.clips), dtype=np.int64)
    for seed in range(goals):
        rng = np.random.default_rng(seed)
        c = character(graph, method, seed, walks, turn)
        x, z = c.root_position()
        d, a = rng.uniform(3.0, 20.0) * unit, rng.uniform(-math.pi, math.pi)
        target = (x + d * math.sin(a), z + d * math.cos(a))
        straight = d / speed
        run = play(c, PointGoal(target, RADIUS_M * unit), method, int((2.5 * straight + 10) * graph.fps), costs)
        end = run["rest"]
        arrival.append(math.hypot(end[0] - target[0], end[1] - target[1]) / unit)
        ratio.append(run["steps"] / graph.fps / straight if run["reached"] else math.inf)
        run["rms"] = walking_rms(c)
        played += run["played"]
        runs.append(run)
    for seed in range(paths):
        rng = np.random.default_rng(1000 + seed)
        c = character(graph, method, seed, walks, turn)
        points = smooth_path(rng, c.root_position(), c.root_heading(), unit)
        line = Polyline(points)
        run = play(
            c, PathGoal(points, RADIUS_M * unit), method, int((2.5 * line.total / speed + 10) * graph.fps), costs
        )
        deviation.append(line.distance(run["track"][:, 0], run["track"][:, 1]) / unit)
        run["rms"] = walking_rms(c)
        played += run["played"]
        runs.append(run)
    skating, source, rms = quality(graph, runs, played)
    dev = np.concatenate(deviation) if deviation else np.zeros(1)
    finite = np.array(ratio)[np.isfinite(ratio)]
    ms = np.array(costs) * 1e3 if costs else np.zeros((1, 2))
    seconds = sum(r["steps"] for r in runs) / graph.fps
    return {
        "arrival_m_median": float(np.median(arrival)), "arrival_m_p90": float(np.percentile(arrival, 90)),
        "reached_share": float(np.isfinite(ratio).mean()),
        "time_ratio_median": float(np.median(finite)) if finite.size else math.inf,
        "time_ratio_p90": float(np.percentile(finite, 90)) if finite.size else math.inf,
        "path_deviation_m_mean": float(np.mean([d.mean() for d in deviation])) if deviation else 0.0,
        "path_deviation_m_p95": float(np.percentile(dev, 95)),
        "skating": skating, "skating_source": source, "skating_ratio": skating / max(source, 1e-9),
        "transition_rms_mean": rms,
        "plan_ms_p50": float(np.percentile(ms[:, 0], 50)), "plan_ms_p99": float(np.percentile(ms[:, 0], 99)),
        "plan_wall_ms_p99": float(np.percentile(ms[:, 1], 99)),
        "walking_speed_m_s": speed / unit,
        "warp_deg_per_s_mean": float(np.degrees(sum(r["turned"] for r in runs)) / seconds),
    }  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--graph", type=Path, default=None)
    parser.add_argument("--goals", type=int, default=20)
    parser.add_argument("--paths", type=int, default=10)
    parser.add_argument("--unit", type=float, default=100.0, help="graph units per metre (Bandai: cm)")
    parser.add_argument("--max-turn", type=float, default=MAX_TURN_DEGREES, help="the heading warp's bound, deg/s")
    args = parser.parse_args()
    graph = sample_graph(args.graph)
    result = {m: measure(graph, m, args.goals, args.paths, args.unit, args.max_turn) for m in METHODS}
    plain_rms = result["plain"]["transition_rms_mean"]
    for r in result.values():
        r["rms_vs_plain"] = r["transition_rms_mean"] / max(plain_rms, 1e-9)
    print(json.dumps(result, indent=1))
    print()
    print(f"{'method':>6} {'arrive m med':>12} {'p90':>6} {'time x med':>10} {'p90':>6} {'path m mean':>11} "
          f"{'p95':>6} {'skate/src':>9} {'rms/plain':>9} {'plan ms p50':>11} {'p99':>6}")  # fmt: skip
    for m in METHODS:
        r = result[m]
        print(f"{m:>6} {r['arrival_m_median']:>12.2f} {r['arrival_m_p90']:>6.2f} {r['time_ratio_median']:>10.2f} "
              f"{r['time_ratio_p90']:>6.2f} {r['path_deviation_m_mean']:>11.2f} {r['path_deviation_m_p95']:>6.2f} "
              f"{r['skating_ratio']:>9.2f} {r['rms_vs_plain']:>9.2f} {r['plan_ms_p50']:>11.3f} "
              f"{r['plan_ms_p99']:>6.3f}")  # fmt: skip


if __name__ == "__main__":
    main()
