"""Motion quality with and without foot locking, cross-fade against inertialization.

Plays the demo script and each command of the runtime benchmark (12 s from its start clip, the
command held) with every combination, and the default's one-window cross-fades as the reference
for the blend length (blend_length), and reports per run: the foot-skating ratio against the
level of the source clips the run played, the velocity jump at blend boundaries against
elsewhere and inside blends against the unblended frames beside them, the transition RMS, the
knee-angle range against the clips' own, how long each layer's blends are, and what foot locking
costs per frame (the controller's step timed with and without it, in the same run). ``--plot``
draws the velocity jump of a standing run with either blend length, and each layer's lengths.

    python benchmarks/quality.py [--graph bandai.mlmg] [--seconds 12] [--plot docs/img/blend-length.png]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from runtime import COMMANDS
from sample import REPO, sample_graph

from mlmg.apps.synthesis import run_script
from mlmg.apps.viz.plots import save_figure
from mlmg.motion.feet import detect_contacts, knee_angles
from mlmg.motion.skeleton import forward_kinematics
from mlmg.runtime.controller import Controller, Settings, compose
from mlmg.runtime.controller.blend_length import MAX_WINDOWS
from mlmg.runtime.controller.features import GraphFeatures
from mlmg.runtime.footlock import FootLock
from mlmg.runtime.metrics import velocity_jumps
from mlmg.script import parse_script

MODES = {
    "crossfade": Settings(foot_lock=False),
    "crossfade+lock": Settings(),
    "window+lock": Settings(adaptive_blends=False),  # the default with every blend one window long
    "inertialize": Settings(blending="inertialize", foot_lock=False),
    "inertialize+lock": Settings(blending="inertialize"),
}


def scripts(seconds: float) -> list[tuple[str, str | None, str]]:
    """(name, start clip, script) for the demo script and every runtime-benchmark command."""
    out = [("demo.ms", None, (REPO / "examples" / "demo.ms").read_text())]
    for layers, commands in COMMANDS.items():
        for start, command in commands:
            out.append((f"{layers}L {start}: {command}", start, f"{command} for {seconds:g} sec"))
    return out


def measure(graph, script: str, start: str | None, settings: Settings) -> dict:
    run = run_script(graph, parse_script(script), start=start, seed=0, settings=settings)
    m = run.metrics
    _, positions = forward_kinematics(graph.skeleton, run.clip.rotations, run.clip.translations)
    knees = knee_angles(positions, graph.feet.legs)
    lo, hi = graph.feet.knee_range[:, 0], graph.feet.knee_range[:, 1]
    outside = float(np.maximum(np.maximum(lo - knees, knees - hi), 0.0).max())
    return {
        "positions": positions,  # for planted_lift; not printed
        "skating": m.foot_skating_ratio,
        "skating_source": run.source_foot_skating,
        "skating_ratio": m.foot_skating_ratio / max(run.source_foot_skating, 1e-9),
        "jump_blend": m.velocity_jump_boundary,
        "jump_elsewhere": m.velocity_jump_elsewhere,
        "jump_ratio": m.velocity_jump_boundary / max(m.velocity_jump_elsewhere, 1e-9),
        "jump_in_blends": m.velocity_jump_in_blends,
        "jump_around_blends": m.velocity_jump_around_blends,
        "blend_jump_ratio": m.velocity_jump_in_blends / max(m.velocity_jump_around_blends, 1e-9),
        "rms_mean": m.transition_rms_mean,
        "knee_outside_deg": float(np.degrees(outside)),
    }


def planted_lift(graph, locked: np.ndarray, free: np.ndarray) -> np.ndarray:
    """How far above the unlocked run's toes the locked run holds them, over the frames an
    unlocked toe is planted (the same plan: locking changes no search). A pin the leg cannot
    reach lifts the foot off the floor. ``locked``, ``free``: the runs' world positions (F, J, 3)."""
    legs = graph.feet.legs
    toes = [leg.toe for leg in legs]
    planted = detect_contacts(free, graph.skeleton, legs, graph.fps)
    return (locked[:, toes, 1] - free[:, toes, 1])[planted]


def lock_cost(graph, steps: int = 1500, repeats: int = 5) -> dict:
    """Microseconds per frame that foot locking adds: reading the contact and FootLock.apply on a
    recorded pose stream (best of ``repeats``), next to a whole controller step for scale."""
    c = Controller(graph, start="walk_normal", seed=0, settings=Settings(foot_lock=False))
    c.request("Full-Body", "walk_proud")
    poses, contacts = [], []
    t0 = time.perf_counter()
    for _ in range(steps):
        poses.append(c.step())
        contacts.append(compose.foot_contacts(c.state))
    step_us = (time.perf_counter() - t0) / steps * 1e6
    best_contact = best_apply = np.inf
    for _ in range(repeats):
        lock = FootLock(graph.skeleton, graph.feet.knee_range, graph.fps)
        work = [(r.copy(), t.copy()) for r, t in poses]
        t0 = time.perf_counter()
        for _ in range(steps):
            compose.foot_contacts(c.state)
        best_contact = min(best_contact, (time.perf_counter() - t0) / steps)
        t0 = time.perf_counter()
        for (r, t), (shown, other) in zip(work, contacts, strict=True):
            lock.apply(r, t, shown, True, other)  # the whole cost: as inside a blend
        best_apply = min(best_apply, (time.perf_counter() - t0) / steps)
    return {"step_us": step_us, "contact_us": best_contact * 1e6, "lock_apply_us": best_apply * 1e6,
            "lock_us_per_frame": (best_contact + best_apply) * 1e6}


def blend_lengths(graph) -> dict:
    """Per layer, how many frames each transition's cross-fade lasts (blend_length)."""
    leads = GraphFeatures.of(graph).blend_lengths
    out = {}
    for li, lg in enumerate(graph.layers):
        frames = graph.window + np.array([leads.lead(li, e) for e in range(lg.graph.transitions.src_clip.size)])
        out[lg.name] = {
            "longer_share": float(np.mean(frames > graph.window)),
            "median_frames": float(np.median(frames)),
            "counts": np.bincount(frames).tolist(),
        }
    return out


def plot(graph, lengths: dict, path: Path) -> None:
    """The velocity jump over a standing run (bow_normal, IDLE with the upper body talking) with
    one-window and with adaptive blends; below, each layer's blend lengths."""
    fig = Figure(figsize=(10, 6.5))
    top, bottom = fig.subplots(2, 1, gridspec_kw={"height_ratios": [3, 2]})
    script = parse_script(f"IDLE with Upper-Body TALK for {12:g} sec")
    for name, settings, color in (("one window", MODES["window+lock"], "tab:red"),
                                  ("adaptive", MODES["crossfade+lock"], "tab:blue")):  # fmt: skip
        run = run_script(graph, script, seconds=12.0, start="bow_normal", seed=0, settings=settings)
        _, positions = forward_kinematics(graph.skeleton, run.clip.rotations, run.clip.translations)
        jumps = velocity_jumps(positions, graph.fps)
        seconds = (np.arange(jumps.size) + 1) / graph.fps
        m = run.metrics
        top.plot(seconds, jumps, color=color, lw=1, label=f"{name}: inside / beside blends "
                 f"{m.velocity_jump_in_blends / m.velocity_jump_around_blends:.2f}")  # fmt: skip
    top.set(xlabel="seconds", ylabel="velocity jump (units/s per frame)",
            title="bow_normal: IDLE with Upper-Body TALK, 12 s")  # fmt: skip
    top.legend()
    width = 0.8 / len(lengths)
    for i, (layer, n) in enumerate(lengths.items()):
        counts = np.array(n["counts"], dtype=float)
        frames = np.arange(counts.size)
        bottom.bar(frames + i * width, counts / counts.sum(), width=width, label=layer)
    bottom.set(xlabel=f"blend length, frames (window {graph.window})", ylabel="share of transitions",
               xlim=(graph.window - 1, graph.window * MAX_WINDOWS + 1))  # fmt: skip
    bottom.set_yscale("log")
    bottom.legend()
    fig.tight_layout()
    save_figure(fig, path)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--graph", type=Path, default=None)
    parser.add_argument("--seconds", type=float, default=12.0)
    parser.add_argument("--plot", type=Path, default=None, help="a PNG of the blend lengths")
    args = parser.parse_args()
    graph = sample_graph(args.graph)
    rows = []
    for name, start, script in scripts(args.seconds):
        for mode, settings in MODES.items():
            rows.append({"run": name, "mode": mode, **measure(graph, script, start, settings)})
    free = {(r["run"], r["mode"]): r["positions"] for r in rows if "+" not in r["mode"]}
    lifts: dict[str, list[np.ndarray]] = {}
    for r in rows:
        positions = r.pop("positions")
        unlocked = (r["run"], r["mode"].removesuffix("+lock"))
        if unlocked in free and unlocked[1] != r["mode"]:  # window+lock has no unlocked twin
            lift = planted_lift(graph, positions, free[unlocked])
            r["planted_lift_max"] = float(lift.max(initial=0.0))
            lifts.setdefault(r["mode"], []).append(lift)
    summary = {}
    for mode in MODES:
        mine = [r for r in rows if r["mode"] == mode]
        summary[mode] = {
            "skating_ratio_worst": max(r["skating_ratio"] for r in mine),
            "skating_ratio_median": float(np.median([r["skating_ratio"] for r in mine])),
            "jump_ratio_worst": max(r["jump_ratio"] for r in mine),
            "jump_ratio_median": float(np.median([r["jump_ratio"] for r in mine])),
            "blend_jump_ratio_worst": max(r["blend_jump_ratio"] for r in mine),
            "blend_jump_ratio_median": float(np.median([r["blend_jump_ratio"] for r in mine])),
            "rms_mean": float(np.mean([r["rms_mean"] for r in mine])),
            "knee_outside_deg_max": max(r["knee_outside_deg"] for r in mine),
        }
        if mode in lifts:
            lift = np.concatenate(lifts[mode])
            summary[mode] |= {"planted_lift_p95": float(np.percentile(lift, 95)), "planted_lift_max": float(lift.max())}
    cost = lock_cost(graph)
    lengths = blend_lengths(graph)
    print(json.dumps({"runs": rows, "summary": summary, "cost": cost, "blend_lengths": lengths}, indent=1))
    print()
    print(f"{'mode':>17} {'skating/src med':>15} {'worst':>6} {'jump/else med':>13} {'worst':>6} "
          f"{'in/around blends med':>20} {'worst':>6} {'rms':>5} {'knee out':>8}")
    for mode, s in summary.items():
        print(f"{mode:>17} {s['skating_ratio_median']:>15.2f} {s['skating_ratio_worst']:>6.2f} "
              f"{s['jump_ratio_median']:>13.2f} {s['jump_ratio_worst']:>6.2f} "
              f"{s['blend_jump_ratio_median']:>20.2f} {s['blend_jump_ratio_worst']:>6.2f} {s['rms_mean']:>5.2f} "
              f"{s['knee_outside_deg_max']:>7.2f}d")
    for mode, s in summary.items():
        if "planted_lift_p95" in s:
            print(f"{mode}: a planted toe held above the unlocked run's by {s['planted_lift_p95']:.2f} (p95), "
                  f"{s['planted_lift_max']:.2f} at most (units of the clips)")
    for layer, n in lengths.items():
        print(f"{layer} blends: {n['longer_share'] * 100:.0f} % of its transitions longer than a window, "
              f"median {n['median_frames']:g} frames (window {graph.window})")
    if args.plot:
        plot(graph, lengths, args.plot)
    print(f"foot locking adds {cost['lock_us_per_frame']:.1f} us per frame (contact {cost['contact_us']:.1f}, "
          f"IK {cost['lock_apply_us']:.1f}); a whole step takes {cost['step_us']:.0f} us here")


if __name__ == "__main__":
    main()
