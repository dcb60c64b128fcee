"""Run-time speed and responsiveness on the bundled graph.

Prints JSON and a table: controller steps per second with 1, 2 and 3 active layers; planning time
per request (p50/p99); latency in motion seconds from a command to every named layer playing its
target ("to"; also to the start of the last blend, when the target begins to show), and from a
plain root command back to a single active layer ("back", rule 2 with synchronization), for 1, 2
and 3 layers over start/target pairs x random start frames. The thesis measured about 1.5 s, 3 s
and 4.4 s. Last, a parent change under an active child, by the thesis' rule 2 and with the
beyond-the-thesis option that keeps the child's motion when it fits the new parent clip.

    python benchmarks/runtime.py [--graph bandai.mlmg] [--trials 20]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import numpy as np
from sample import sample_graph

from mlmg.runtime import search as search_module
from mlmg.runtime.controller import Controller, Settings
from mlmg.script.runner import ScriptRunner

# (start clip, command) pairs per number of layers: every command names that many layers
COMMANDS = {
    1: [
        ("walk_normal", "guide_normal"),
        ("walk_happy", "IDLE"),
        ("bye_happy", "WALK"),
        ("guide_normal", "walk_proud"),
        ("call_normal", "run_tired"),
        ("run_proud", "walk_tired"),
        ("bow_normal", "bye_normal"),
        ("respond_normal", "WALK"),
    ],
    2: [
        ("walk_normal", "WALK with Upper-Body TALK"),
        ("walk_happy", "WALK with Upper-Body WAVE"),
        ("bye_happy", "WALK with Upper-Body TALK"),
        ("guide_normal", "IDLE with Upper-Body WAVE"),
        ("call_normal", "WALK with Upper-Body WAVE"),
        ("run_proud", "WALK with Upper-Body TALK"),
        ("bow_normal", "IDLE with Upper-Body TALK"),
        ("respond_normal", "WALK with Upper-Body bye_happy"),
    ],
    3: [
        ("walk_normal", "WALK with Upper-Body TALK with Left-Arm WAVE"),
        ("walk_happy", "WALK with Upper-Body WAVE with Right-Arm CALL"),
        ("bye_happy", "WALK with Upper-Body TALK with Left-Arm WAVE"),
        ("guide_normal", "IDLE with Upper-Body WAVE with Left-Arm POINT"),
        ("call_normal", "WALK with Upper-Body WAVE with Right-Arm POINT"),
        ("run_proud", "WALK with Upper-Body TALK with Left-Arm WAVE"),
        ("bow_normal", "IDLE with Upper-Body TALK with Left-Arm WAVE"),
        ("respond_normal", "WALK with Upper-Body WAVE with Right-Arm GESTURE"),
    ],
}


def random_start(graph, clip: str, rng: np.random.Generator, settings: Settings) -> Controller:
    g = graph.layers[graph.root_layer].graph
    c = graph.clip_index(clip)
    frames = g.node_frame[g.node_clip == c]
    return Controller(graph, start=clip, frame=int(rng.integers(frames[0], frames[-1] + 1)), seed=0, settings=settings)


def until(runner: ScriptRunner, done, limit_s: float = 30.0) -> float | None:
    start = runner.controller.time
    while runner.controller.time - start < limit_s:
        if done():
            return runner.controller.time - start
        runner.step()
    return None


def latency(graph, layers: int, trials: int, settings: Settings) -> dict:
    rng = np.random.default_rng(layers)
    to, back, failed = [], [], 0
    for start_clip, command in COMMANDS[layers]:
        for _ in range(trials):
            controller = random_start(graph, start_clip, rng, settings)
            runner = ScriptRunner(controller)
            resolution = runner.submit(command)
            named = [a.layer for a in resolution.assignments]
            t = until(runner, lambda c=controller, n=named: all(c.arrived(li) for li in n))
            if t is None:
                failed += 1
                continue
            to.append(t)
            if layers > 1:
                runner.submit("WALK" if "WALK" in command else "IDLE")
                t = until(
                    runner, lambda c=controller, n=named: not any(c.active(li) for li in n if li != graph.root_layer)
                )
                if t is None:
                    failed += 1
                else:
                    back.append(t)
    blend = graph.window / graph.fps  # every arrival ends with one blend into the target
    return {
        "to_median_s": statistics.median(to),
        "to_blend_start_median_s": statistics.median([max(0.0, t - blend) for t in to]),
        "to_p90_s": float(np.percentile(to, 90)),
        "back_median_s": statistics.median(back) if back else None,
        "back_p90_s": float(np.percentile(back, 90)) if back else None,
        "trials": len(to),
        "failed": failed,
    }


SWITCHES = [
    ("walk_normal", "WALK with Upper-Body TALK", "IDLE with Upper-Body TALK"),
    ("walk_happy", "WALK with Upper-Body WAVE", "IDLE with Upper-Body WAVE"),
    ("guide_normal", "IDLE with Upper-Body WAVE", "WALK with Upper-Body WAVE"),
    ("bye_happy", "IDLE with Upper-Body TALK", "WALK with Upper-Body TALK"),
]


def switch_latency(graph, trials: int, settings: Settings) -> dict:
    """A parent change under an active child: rule 2 unwinds the child first, unless the
    beyond-the-thesis option keeps a child whose motion also fits the new parent clip."""
    rng = np.random.default_rng(7)
    times, kept, failed = [], 0, 0
    for start_clip, first, second in SWITCHES:
        for _ in range(trials):
            controller = random_start(graph, start_clip, rng, settings)
            runner = ScriptRunner(controller)
            resolution = runner.submit(first)
            if until(runner, lambda r=resolution, c=controller: all(c.arrived(a.layer) for a in r.assignments)) is None:
                failed += 1
                continue
            n_events = len(controller.events)
            resolution = runner.submit(second)
            t = until(runner, lambda r=resolution, c=controller: all(c.arrived(a.layer) for a in r.assignments))
            if t is None:
                failed += 1
                continue
            times.append(t)
            kept += not any(e.event == "return" for e in controller.events[n_events:])
    return {
        "median_s": statistics.median(times),
        "p90_s": float(np.percentile(times, 90)),
        "kept_share": kept / max(len(times), 1),
        "trials": len(times),
        "failed": failed,
    }


def steps_per_second(graph, layers: int, steps: int = 3000) -> float:
    command = {1: "WALK", 2: "WALK with Upper-Body TALK", 3: "WALK with Upper-Body TALK with Left-Arm WAVE"}[layers]
    controller = Controller(graph, start="walk_normal", seed=0)
    runner = ScriptRunner(controller)
    resolution = runner.submit(command)
    until(runner, lambda: all(controller.arrived(a.layer) for a in resolution.assignments))
    active = sum(controller.active(li) for li in range(len(graph.layers)))
    t = time.perf_counter()
    for _ in range(steps):
        controller.step()
    rate = steps / (time.perf_counter() - t)
    assert active == layers, f"expected {layers} active layers, found {active}"
    return rate


def planning_times(graph, trials: int) -> dict:
    """Wall time of every local search made while answering the latency commands."""
    durations: list[float] = []
    original = search_module.LayerSearch.plan

    def timed(self, *args, **kwargs):
        t = time.perf_counter()
        result = original(self, *args, **kwargs)
        durations.append(time.perf_counter() - t)
        return result

    search_module.LayerSearch.plan = timed
    try:
        for layers in (1, 2, 3):
            latency(graph, layers, max(2, trials // 5), Settings())
    finally:
        search_module.LayerSearch.plan = original
    ms = np.array(durations) * 1000
    return {"count": int(ms.size), "p50_ms": float(np.percentile(ms, 50)), "p99_ms": float(np.percentile(ms, 99))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--graph", type=Path, default=None, help="a .mlmg file (default: build the sample)")
    parser.add_argument("--trials", type=int, default=20, help="random start frames per start/target pair")
    args = parser.parse_args()
    graph = sample_graph(args.graph)
    result = {
        "graph": graph.name,
        "steps_per_second": {n: round(steps_per_second(graph, n)) for n in (1, 2, 3)},
        "planning": planning_times(graph, args.trials),
        "latency": {n: latency(graph, n, args.trials, Settings()) for n in (1, 2, 3)},
        "back_thesis_sync": {
            n: latency(graph, n, args.trials, Settings(sync_blend=False))["back_median_s"] for n in (2, 3)
        },
        "parent_switch": switch_latency(graph, args.trials, Settings(keep_compatible=False)),
        "parent_switch_keep_compatible": switch_latency(graph, args.trials, Settings(keep_compatible=True)),
        "thesis_latency_s": {1: 1.5, 2: 3.0, 3: 4.4},
        "goal_median_s": {1: 1.0, 2: 1.5, 3: 2.0},
    }
    print(json.dumps(result, indent=1))
    print()
    print(
        f"{'layers':>6} {'steps/s':>9} {'to med':>7} {'to p90':>7} {'shows':>6} {'back med':>9} {'back p90':>9} "
        f"{'thesis':>7} {'goal':>5}"
    )
    for n in (1, 2, 3):
        lat = result["latency"][n]
        back_med = "-" if lat["back_median_s"] is None else f"{lat['back_median_s']:.2f}"
        back_p90 = "-" if lat["back_p90_s"] is None else f"{lat['back_p90_s']:.2f}"
        print(
            f"{n:>6} {result['steps_per_second'][n]:>9} {lat['to_median_s']:>7.2f} {lat['to_p90_s']:>7.2f} "
            f"{lat['to_blend_start_median_s']:>6.2f} "
            f"{back_med:>9} {back_p90:>9} {result['thesis_latency_s'][n]:>7} {result['goal_median_s'][n]:>5}"
        )
    p = result["planning"]
    print(f"planning: {p['count']} searches, p50 {p['p50_ms']:.2f} ms, p99 {p['p99_ms']:.2f} ms")
    thesis = result["back_thesis_sync"]
    print(f"back by time-warp to the exact frame only (no sync-blend): median {thesis[2]:.2f} / {thesis[3]:.2f} s")
    for key in ("parent_switch", "parent_switch_keep_compatible"):
        k = result[key]
        print(f"{key}: median {k['median_s']:.2f} s, p90 {k['p90_s']:.2f} s, child kept in {k['kept_share']:.0%}")


if __name__ == "__main__":
    main()
