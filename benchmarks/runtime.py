"""Run-time speed and responsiveness on the bundled graph.

Prints JSON and a table:

- speed: controller steps per second with 1, 2 and 3 active layers, the flat kernel path against
  the reference path (the Python code and numpy composition every frame: the controller before
  the kernel) in the same run, interleaved over repeats (medians; wall time, and CPU time of this
  process, which other processes on a shared machine disturb less); a crowd of 1, 10, 100 and
  1,000 characters with 3 active layers (character-frames per second; separate reference
  controllers beside it up to 100); memory allocated within a frame (tracemalloc peak above the
  frame's start, median bytes);
- planning time per request (p50/p99);
- latency in motion seconds from a command to every named layer playing its target ("to"; also
  to the start of the last blend, when the target begins to show), and from a plain root
  command back to a single active layer ("back", rule 2 with synchronization), for 1, 2 and 3
  layers over start/target pairs x random start frames (the thesis measured about 1.5 s, 3 s and
  4.4 s), with the RMS of every transition taken (mean, p95; all of a trial's, and those until
  arrival), by default and with quick answers (early child requests, early last transitions:
  ``QUICK``) on the same trials;
- a parent change under an active child, by the thesis' rule 2 and with the beyond-the-thesis
  option that keeps the child's motion when it fits the new parent clip.

    python benchmarks/runtime.py [--graph bandai.mlmg] [--trials 20] [--repeats 5] [--quick]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
import tracemalloc
from collections.abc import Callable
from pathlib import Path

import numpy as np
from sample import sample_graph

from mlmg.errors import MlmgError
from mlmg.runtime import search as search_module
from mlmg.runtime.controller import Controller, Settings
from mlmg.runtime.controller.reference import ReferenceController
from mlmg.runtime.crowd import Crowd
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


def blends_in(controller: Controller, layers: list[int], asked: int) -> int:
    """Frames from ``asked`` until the last of ``layers`` began its last blend since then (a
    transition or a blend-in; none: it was there already). A layer that arrived early and then
    looped counts its loop's blend, so this is an upper bound on when the target shows."""
    starts = [s for s, li, _ in controller.taken if li in layers and s >= asked]
    starts += [s for s, li, _ in controller.fades if li in layers and s >= asked]
    return max(starts, default=asked) - asked


def until(runner: ScriptRunner, done, limit_s: float = 30.0) -> float | None:
    start = runner.controller.time
    while runner.controller.time - start < limit_s:
        if done():
            return runner.controller.time - start
        runner.step()
    return None


QUICK = Settings(early_children=True, early_start=True)  # quick answers (issue 13), against Settings()


def latency(graph, layers: int, trials: int, settings: Settings, commands: list[tuple[str, str]] | None = None) -> dict:
    """Latency and transition RMS over ``commands`` ((start clip, command) pairs naming ``layers``
    layers; by default this benchmark's); a command the graph cannot resolve counts as unresolved."""
    rng = np.random.default_rng(layers)
    to, shows, back, rms, to_rms, failed, unresolved = [], [], [], [], [], 0, 0
    for start_clip, command in COMMANDS[layers] if commands is None else commands:
        for _ in range(trials):
            controller = random_start(graph, start_clip, rng, settings)
            runner = ScriptRunner(controller)
            try:
                resolution = runner.submit(command)
            except MlmgError:
                unresolved += 1
                continue
            named = [a.layer for a in resolution.assignments]
            asked = controller.n_steps
            t = until(runner, lambda c=controller, n=named: all(c.arrived(li) for li in n))
            if t is None:
                failed += 1
                continue
            to.append(t)
            shows.append(blends_in(controller, named, asked) / graph.fps)
            to_rms.extend(controller.transition_rms())
            if layers > 1:
                runner.submit(command.split(" with ")[0])  # the root layer's term alone
                t = until(
                    runner, lambda c=controller, n=named: not any(c.active(li) for li in n if li != graph.root_layer)
                )
                if t is None:
                    failed += 1
                else:
                    back.append(t)
            rms.extend(controller.transition_rms())
    return {
        "to_median_s": statistics.median(to),
        "to_blend_start_median_s": statistics.median(shows),
        "to_p90_s": float(np.percentile(to, 90)),
        "back_median_s": statistics.median(back) if back else None,
        "back_p90_s": float(np.percentile(back, 90)) if back else None,
        "rms_mean": float(np.mean(rms)),
        "rms_p95": float(np.percentile(rms, 95)),
        "transitions": len(rms),
        "to_rms_mean": float(np.mean(to_rms)),  # the transitions taken until arrival only
        "to_rms_p95": float(np.percentile(to_rms, 95)),
        "trials": len(to),
        "failed": failed,
        "unresolved": unresolved,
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


LAYER_COMMANDS = {1: "WALK", 2: "WALK with Upper-Body TALK", 3: "WALK with Upper-Body TALK with Left-Arm WAVE"}


def playing(graph, layers: int, kind: type[Controller] = Controller, frame: int | None = None, seed: int = 0):
    """A controller (``kind``) that plays ``layers`` active layers, walking."""
    controller = kind(graph, start="walk_normal", frame=frame, seed=seed)
    runner = ScriptRunner(controller, record=False)
    resolution = runner.submit(LAYER_COMMANDS[layers])
    until(runner, lambda: all(controller.arrived(a.layer) for a in resolution.assignments))
    active = sum(controller.active(li) for li in range(len(graph.layers)))
    assert active == layers, f"expected {layers} active layers, found {active}"
    return controller


def rates(step: Callable[[], object], n: int) -> tuple[float, float]:
    """Calls of ``step`` per second of wall time and of this process' CPU time, over ``n`` calls."""
    wall, cpu = time.perf_counter(), time.process_time()
    for _ in range(n):
        step()
    return n / (time.perf_counter() - wall), n / max(time.process_time() - cpu, 1e-9)


def speed(graph, repeats: int, steps: int) -> dict:
    """Steps per second, kernel path and reference path alternating, medians over ``repeats``."""
    out = {}
    for layers in (1, 2, 3):
        fast, old = playing(graph, layers), playing(graph, layers, ReferenceController)
        runs: dict[str, list[tuple[float, float]]] = {"new": [], "old": []}
        for _ in range(repeats):
            runs["new"].append(rates(fast.step, steps))
            runs["old"].append(rates(old.step, max(100, steps // 10)))
        out[layers] = {
            f"{path}_{clock}": round(statistics.median(r[i] for r in runs[path]))
            for path in runs
            for i, clock in enumerate(("wall", "cpu"))
        }
        out[layers]["ratio_cpu"] = round(out[layers]["new_cpu"] / out[layers]["old_cpu"], 1)
    return out


def start_frames(graph, n: int) -> list[int]:
    """Random start frames in walk_normal (not too near its end)."""
    g = graph.layers[graph.root_layer].graph
    frames = g.node_frame[g.node_clip == graph.clip_index("walk_normal")]
    rng = np.random.default_rng(n)
    return [int(f) for f in rng.integers(frames[0], frames[-1] - 2 * graph.fps, size=n)]


def crowd_of(graph, n: int) -> Crowd:
    """``n`` walking characters from random frames, each with 3 active layers."""
    crowd = Crowd(graph, capacity=n)
    starts = start_frames(graph, n)
    runners = [ScriptRunner(crowd.add("walk_normal", frame=f, seed=i), record=False) for i, f in enumerate(starts)]
    wanted = [(r, r.submit(LAYER_COMMANDS[3])) for r in runners]
    for _ in range(int(30 * graph.fps)):
        rot, trans = crowd.step()
        for i, runner in enumerate(runners):
            runner.played(rot[i], trans[i])
        if all(all(r.controller.arrived(a.layer) for a in res.assignments) for r, res in wanted):
            break
    active = [sum(c.active(li) for li in range(len(graph.layers))) for c in crowd]
    assert min(active) == 3, f"not every character plays 3 layers: {sorted(set(active))}"
    return crowd


def crowd_speed(graph, sizes: list[int], repeats: int, reference_up_to: int = 10) -> dict:
    """Character-frames per second of a crowd (and of as many separate reference controllers)."""
    out = {}
    for n in sizes:
        crowd = crowd_of(graph, n)
        frames = max(90, 6000 // n)  # 3 s of motion at least: slow steps come in bursts
        runs = [rates(crowd.step, frames) for _ in range(repeats)]
        row = {
            "new_wall": round(n * statistics.median(r[0] for r in runs)),
            "new_cpu": round(n * statistics.median(r[1] for r in runs)),
        }
        if n <= reference_up_to:
            starts = start_frames(graph, n)
            olds = [playing(graph, 3, ReferenceController, frame=f, seed=i) for i, f in enumerate(starts)]

            def step_each(olds: list[Controller] = olds) -> None:
                for c in olds:
                    c.step()

            old_runs = [rates(step_each, max(3, 100 // n)) for _ in range(repeats)]
            row["old_cpu"] = round(n * statistics.median(r[1] for r in old_runs))
            row["ratio_cpu"] = round(row["new_cpu"] / row["old_cpu"], 1)
        out[n] = row
    return out


def frame_allocations(step: Callable[[], object], frames: int = 300) -> int:
    """Median bytes a frame allocates on top of what it started with (tracemalloc peak)."""
    step()
    tracemalloc.start()
    sizes = []
    for _ in range(frames):
        tracemalloc.reset_peak()
        before = tracemalloc.get_traced_memory()[0]
        step()
        sizes.append(tracemalloc.get_traced_memory()[1] - before)
    tracemalloc.stop()
    return int(statistics.median(sizes))


def allocations(graph) -> dict:
    crowd = crowd_of(graph, 100)
    return {
        "controller_new_bytes": frame_allocations(playing(graph, 3).step),
        "controller_old_bytes": frame_allocations(playing(graph, 3, ReferenceController).step),
        "crowd_100_bytes": frame_allocations(crowd.step),
    }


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
    parser.add_argument("--repeats", type=int, default=5, help="timed repeats of each speed figure (medians)")
    parser.add_argument("--quick", action="store_true", help="fewer steps and trials, for a smoke run")
    args = parser.parse_args()
    trials, steps = (2, 300) if args.quick else (args.trials, 3000)
    graph = sample_graph(args.graph)
    load = os.getloadavg()
    result = {
        "graph": graph.name,
        "load_average": [round(x, 2) for x in load],
        "speed": speed(graph, args.repeats, steps),
        "crowd": crowd_speed(graph, [1, 10, 100] if args.quick else [1, 10, 100, 1000], args.repeats),
        "allocations": allocations(graph),
        "planning": planning_times(graph, trials),
        "latency": {n: latency(graph, n, trials, Settings()) for n in (1, 2, 3)},
        "latency_quick": {n: latency(graph, n, trials, QUICK) for n in (1, 2, 3)},
        "back_thesis_sync": {n: latency(graph, n, trials, Settings(sync_blend=False))["back_median_s"] for n in (2, 3)},
        "parent_switch": switch_latency(graph, trials, Settings(keep_compatible=False)),
        "parent_switch_keep_compatible": switch_latency(graph, trials, Settings(keep_compatible=True)),
        "thesis_latency_s": {1: 1.5, 2: 3.0, 3: 4.4},
        "goal_median_s": {1: 0.7, 2: 0.9, 3: 1.2},
    }
    result["load_average_after"] = [round(x, 2) for x in os.getloadavg()]
    print(json.dumps(result, indent=1))
    print()
    print_tables(result)


def print_tables(result: dict) -> None:
    print(f"load average {result['load_average']} before, {result['load_average_after']} after")
    print(f"{'layers':>6} {'new/s wall':>11} {'new/s cpu':>10} {'old/s wall':>11} {'old/s cpu':>10} {'x (cpu)':>8}")
    for n, row in result["speed"].items():
        print(
            f"{n:>6} {row['new_wall']:>11,} {row['new_cpu']:>10,} {row['old_wall']:>11,} {row['old_cpu']:>10,} "
            f"{row['ratio_cpu']:>8}"
        )
    print(f"{'crowd':>6} {'char-frames/s wall':>19} {'cpu':>10} {'old cpu':>10} {'x (cpu)':>8}")
    for n, row in result["crowd"].items():
        print(
            f"{n:>6} {row['new_wall']:>19,} {row['new_cpu']:>10,} {row.get('old_cpu', '-'):>10} "
            f"{row.get('ratio_cpu', '-'):>8}"
        )
    a = result["allocations"]
    print(
        f"allocated within a frame (median bytes): controller {a['controller_new_bytes']:,} "
        f"(reference {a['controller_old_bytes']:,}), crowd of 100 {a['crowd_100_bytes']:,}"
    )
    print("latency (s of motion) and transition RMS; 'quick' = Settings(early_children=True, early_start=True)")
    print(
        f"{'layers':>6} {'answers':>8} {'to med':>7} {'to p90':>7} {'shows':>6} {'back med':>9} {'back p90':>9} "
        f"{'rms mean':>9} {'rms p95':>8} {'to-rms mean':>12} {'to-rms p95':>11} {'thesis':>7} {'goal':>5}"
    )
    for n in (1, 2, 3):
        for label, key in (("default", "latency"), ("quick", "latency_quick")):
            lat = result[key][n]
            back_med = "-" if lat["back_median_s"] is None else f"{lat['back_median_s']:.2f}"
            back_p90 = "-" if lat["back_p90_s"] is None else f"{lat['back_p90_s']:.2f}"
            print(
                f"{n:>6} {label:>8} {lat['to_median_s']:>7.2f} {lat['to_p90_s']:>7.2f} "
                f"{lat['to_blend_start_median_s']:>6.2f} {back_med:>9} {back_p90:>9} {lat['rms_mean']:>9.3f} "
                f"{lat['rms_p95']:>8.3f} {lat['to_rms_mean']:>12.3f} {lat['to_rms_p95']:>11.3f} "
                f"{result['thesis_latency_s'][n]:>7} {result['goal_median_s'][n]:>5}"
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
