"""Motion quality with and without foot locking, cross-fade against inertialization.

Plays the demo script and each command of the runtime benchmark (12 s from its start clip, the
command held) with every combination, and reports per run: the foot-skating ratio against the
level of the source clips the run played, the velocity jump at blend boundaries against
elsewhere and inside blends against the unblended frames beside them, the transition RMS, the
knee-angle range against the clips' own, and what foot locking costs per frame (the controller's
step timed with and without it, in the same run).

    python benchmarks/quality.py [--graph bandai.mlmg] [--seconds 12]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from runtime import COMMANDS
from sample import REPO, sample_graph

from mlmg.apps.synthesis import run_script
from mlmg.motion.feet import knee_angles
from mlmg.motion.skeleton import forward_kinematics
from mlmg.runtime.controller import Controller, Settings, compose
from mlmg.runtime.footlock import FootLock
from mlmg.script import parse_script

MODES = {
    "crossfade": Settings(foot_lock=False),
    "crossfade+lock": Settings(),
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--graph", type=Path, default=None)
    parser.add_argument("--seconds", type=float, default=12.0)
    args = parser.parse_args()
    graph = sample_graph(args.graph)
    rows = []
    for name, start, script in scripts(args.seconds):
        for mode, settings in MODES.items():
            rows.append({"run": name, "mode": mode, **measure(graph, script, start, settings)})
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
    cost = lock_cost(graph)
    print(json.dumps({"runs": rows, "summary": summary, "cost": cost}, indent=1))
    print()
    print(f"{'mode':>17} {'skating/src med':>15} {'worst':>6} {'jump/else med':>13} {'worst':>6} "
          f"{'in/around blends med':>20} {'worst':>6} {'rms':>5} {'knee out':>8}")
    for mode, s in summary.items():
        print(f"{mode:>17} {s['skating_ratio_median']:>15.2f} {s['skating_ratio_worst']:>6.2f} "
              f"{s['jump_ratio_median']:>13.2f} {s['jump_ratio_worst']:>6.2f} "
              f"{s['blend_jump_ratio_median']:>20.2f} {s['blend_jump_ratio_worst']:>6.2f} {s['rms_mean']:>5.2f} "
              f"{s['knee_outside_deg_max']:>7.2f}d")
    print(f"foot locking adds {cost['lock_us_per_frame']:.1f} us per frame (contact {cost['contact_us']:.1f}, "
          f"IK {cost['lock_apply_us']:.1f}); a whole step takes {cost['step_us']:.0f} us here")


if __name__ == "__main__":
    main()
