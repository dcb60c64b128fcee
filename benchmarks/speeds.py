"""Speeds that change: a library of short pure walks and runs (mlmg.testing.speeds: no clip between
the two speeds), built as a user would (`mlmg init`'s config, then the build, no edits), where only
rough bridges (above the layer's ceiling) join the runs to the walks.

Per seed, the character starts in a walk, is sent `RUN to (20 m, 0 m)` (steered, plays on when
there) and then `WALK` for 5 s. Every Full-Body transition taken is classed as ordinary (under the
threshold), a bridge under the ceiling, or a rough bridge; per class: how many, their RMS and blend
length, the foot skating over their blend frames (the metrics' skating ratio: frames a low toe
slides, of the frames it is low) and the velocity jump inside their blends against the motion
beside them (runtime.metrics.blend_jumps, per transition). The rough bridges are measured twice:
blended as the run time does (longer, the feet's rule aside) and as an ordinary transition would
be (the variant "rough as ordinary"). The source clips' own skating is the scale.

    python benchmarks/speeds.py [--data DIR] [--seeds 8] [--workdir DIR] [--walks A,B,C] [--runs X,Y,Z]

(``--runs dash_masculinity_001,dash_chimpira_001,dash_musical_001 --walks
walk_old_001,walk_sad_001,walk_not-confident_001``: the slow walks and dashes, rougher bridges.)
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import numpy as np
from scale_library import DEFAULT_DATA

from mlmg.construct.candidates import BRIDGE_PENALTY
from mlmg.construct.layers import build_multilayer
from mlmg.motion.skeleton import forward_kinematics
from mlmg.project import load_project
from mlmg.project.init import write_default_config
from mlmg.runtime.controller import Controller
from mlmg.runtime.controller.features import GraphFeatures
from mlmg.runtime.metrics import blend_jumps, foot_joints, skating_frames, source_foot_skating, velocity_jumps
from mlmg.runtime.steering.goal import PointGoal
from mlmg.testing.speeds import RUNS, WALKS, write_speed_library

GOAL = (2000.0, 0.0)  # 20 m in the files' centimetres
RADIUS = 50.0
RUN_SECONDS, WALK_SECONDS = 20.0, 5.0
SPAN = (30, 15)  # frames measured before and after the end of each transition's blend (1 s, 0.5 s)


def build(data: Path, workdir: Path, walks: tuple[str, ...], runs: tuple[str, ...]):  # noqa: ANN201 - the graph
    folder = workdir / "clips"
    write_speed_library(data, folder, names=walks + runs)
    [(config, _, _)] = write_default_config(folder, workdir / "speeds.toml", overwrite=True)
    return build_multilayer(load_project(config))


def play(graph, seed: int, walks: tuple[str, ...], runs: tuple[str, ...]):  # noqa: ANN001, ANN201 - the graph
    """One seed's run: RUN to the goal, then WALK; the output's world positions, its clips and
    whether the goal was reached."""
    c = Controller(graph, start=walks[seed % len(walks)], seed=seed)
    poses, clips = [], []

    def step() -> None:
        poses.append(c.step())
        clips.append(graph.clip_names[c.effective(graph.root_layer)[0]])

    c.request("Full-Body", list(runs))
    c.set_goal(PointGoal(GOAL, radius=RADIUS, stop=False))
    for _ in range(int(RUN_SECONDS * graph.fps)):
        if c.goal_reached():
            break
        step()
    reached = c.goal_reached()
    c.set_goal(None)
    c.request("Full-Body", list(walks))
    for _ in range(int(WALK_SECONDS * graph.fps)):
        step()
    rot, trans = np.stack([p[0] for p in poses]), np.stack([p[1] for p in poses])
    return c, forward_kinematics(graph.skeleton, rot, trans)[1], clips, reached


def classes(graph, c: Controller) -> list[str]:  # noqa: ANN001 - the graph
    lg = graph.layers[graph.root_layer]
    t = lg.graph.transitions
    rough = lg.connectivity.rough_mask(t)
    out = []
    for _, li, e in c.taken:
        if li != graph.root_layer:
            out.append("part")
        else:
            out.append("rough bridge" if rough[e] else "bridge" if t.cost[e] >= BRIDGE_PENALTY else "ordinary")
    return out


def measure(graph, seeds: int, walks: tuple[str, ...], runs: tuple[str, ...]) -> dict:  # noqa: ANN001 - the graph
    rows: dict[str, dict[str, list]] = {}
    arrived, ran, walked = 0, 0, 0
    for seed in range(seeds):
        c, positions, clips, reached = play(graph, seed, walks, runs)
        arrived += int(reached)
        ran += int(any(n in runs for n in clips))
        walked += int(clips[-1] in walks)
        feet = foot_joints(graph.skeleton, positions[0])
        low, skating = skating_frames(positions, feet, graph.fps)
        jumps = velocity_jumps(positions, graph.fps)
        for (start, _, _), n, rms, kind in zip(c.taken, c.taken_frames, c.transition_rms(), classes(graph, c),
                                               strict=True):  # fmt: skip
            mask = np.zeros(positions.shape[0], dtype=bool)
            mask[start : start + n] = True
            inside, beside = blend_jumps(jumps, mask[: jumps.size + 2])
            end = start + n  # a blend ends where its window ends, however early it starts
            span = slice(max(end - SPAN[0] - 1, 0), end + SPAN[1] - 1)  # skating_frames' / jumps' rows
            row = rows.setdefault(kind, {"rms": [], "frames": [], "low": [], "skating": [], "jump": [], "peak": []})
            row["rms"].append(rms)
            row["frames"].append(n)
            row["low"].append(int(low[span].sum()))
            row["skating"].append(int(skating[span].sum()))
            row["peak"].append(float(jumps[span].max() / np.median(jumps)))
            if beside > 0:
                row["jump"].append(inside / beside)
    table = {
        kind: {
            "count": len(r["rms"]),
            "rms_mean": float(np.mean(r["rms"])),
            "blend_frames_mean": float(np.mean(r["frames"])),
            "skating_around": float(np.sum(r["skating"]) / max(np.sum(r["low"]), 1)),
            "jump_in_over_beside": float(np.median(r["jump"])) if r["jump"] else float("nan"),
            "peak_jump": float(np.median(r["peak"])),
        }
        for kind, r in sorted(rows.items())
    }
    return {"seeds": seeds, "reached_goal": arrived, "played_a_run": ran, "ended_walking": walked, "by_class": table}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=DEFAULT_DATA)
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--workdir", type=Path, default=None)
    ap.add_argument("--walks", default=",".join(WALKS))
    ap.add_argument("--runs", default=",".join(RUNS))
    args = ap.parse_args()
    walks, runs = tuple(args.walks.split(",")), tuple(args.runs.split(","))
    with tempfile.TemporaryDirectory() as tmp:
        graph = build(args.data, args.workdir or Path(tmp), walks, runs)
    lg = graph.layers[graph.root_layer]
    c = lg.connectivity
    kept = int(np.count_nonzero(lg.graph.after.coverage[lg.members] > 0))
    out = {
        "clips": len(graph.clips),
        "full_body_kept": kept,
        "ceiling": c.ceiling,
        "threshold": lg.threshold,
        "rough_bridges": [b.rms for b in c.rough],
        "source_skating": source_foot_skating(graph.skeleton, list(graph.clips)),
        "walks": walks,
        "runs": runs,
        "as built": measure(graph, args.seeds, walks, runs),
    }
    blend = GraphFeatures.of(graph).blend_lengths
    blend.rough = [np.zeros_like(r) for r in blend.rough]  # rough bridges blended as ordinary ones
    blend._leads.clear()
    out["rough as ordinary"] = measure(graph, args.seeds, walks, runs)
    print(json.dumps(out, indent=1))
    print(
        f"\nFull-Body keeps {kept} of {len(graph.clips)} clips; ceiling {c.ceiling:.1f}, rough bridges "
        f"{', '.join(f'{r:.1f}' for r in out['rough_bridges'])}; source clips' skating {out['source_skating']:.3f}"
    )
    print(
        f"{'variant':18} {'class':13} {'count':>5} {'RMS':>6} {'blend':>6} {'skating':>8} {'jump in/beside':>15} "
        f"{'peak jump':>9}"
    )
    for variant in ("as built", "rough as ordinary"):
        for kind, r in out[variant]["by_class"].items():
            print(
                f"{variant:18} {kind:13} {r['count']:5d} {r['rms_mean']:6.2f} {r['blend_frames_mean']:6.1f} "
                f"{r['skating_around']:8.3f} {r['jump_in_over_beside']:15.2f} {r['peak_jump']:9.2f}"
            )
    for variant in ("as built", "rough as ordinary"):
        m = out[variant]
        print(
            f"{variant}: {m['reached_goal']}/{m['seeds']} reached (20 m, 0), {m['played_a_run']} ran, "
            f"{m['ended_walking']} ended walking"
        )


if __name__ == "__main__":
    main()
