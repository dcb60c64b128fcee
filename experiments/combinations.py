"""New (full body x upper body) combinations (thesis section 6.1): how many compositions the
multi-layered graph makes that no clip holds, how many of them fit, and a contact sheet to look.

A combination is a full-body clip P with the upper body of another clip C. It can be played if
P is in the root graph, P and C are in the Upper-Body graph (rule 1) and the Upper-Body graph
leads from P to C. It is counted as usable when C's upper body fits P's by OMS as well as the
upper bodies of P's own graph neighbours do (OMS <= the Upper-Body threshold x 1.5), which
stands in for the thesis' visual judgement; the contact sheet shows each composition after one
second of play, the upper body in orange, so a person can judge too. The thesis: 8 clips gave
49 combinations, 24 visually usable.

Each combination also carries the build's plausibility flag (construct/plausibility.py: a bone
into the body, a hand into the torso or head, a joint below the floor, over their bounds), which
the run time avoids. A second sheet draws ``--judge`` random flagged and as many random clean
combinations (seed ``--seed``) at the sampled frames where each goes deepest, from the front and
from the side, so that the flags can be checked by eye. A file's table holds the 64 part clips of
the lowest OMS under each parent clip (every one on the sample); ``--remeasure 1`` measures every
playable pair again first.

    python experiments/combinations.py [--graph bandai.mlmg] [--out experiments/out] [--sheet 24]
        [--judge 12] [--seed 0] [--remeasure 1]
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
from common import arguments, save_figure, save_json

from mlmg.construct.plausibility import measure_plausibility, worst_poses
from mlmg.graph.plausibility import MEASURE_WORDS, MEASURES
from mlmg.motion.skeleton import forward_kinematics
from mlmg.runtime.controller import Controller
from mlmg.script.runner import ScriptRunner

USABLE_FACTOR = 1.5


def combinations(graph) -> list[dict]:
    """Every playable (full body, upper body) pair with its OMS, best fit first."""
    root = graph.layers[graph.root_layer]
    upper = graph.layers[graph.layer_index("Upper-Body")]
    in_root = set(root.graph.clips_present().tolist())
    in_upper = set(upper.graph.clips_present().tolist())
    table = upper.plausibility
    out = []
    for p in sorted(in_root & in_upper):
        for c in sorted(in_upper - {p}):
            if np.isfinite(upper.level.dist[p, c]):
                fit = float(upper.oms[p, c])
                measure, depth = table.worst_measure(p, c)
                out.append(
                    {
                        "body": graph.clip_names[p],
                        "upper": graph.clip_names[c],
                        "oms": fit,
                        "usable": fit <= USABLE_FACTOR * upper.threshold,
                        "flagged": bool(table.badness(p, c) > 1.0),
                        "worst": measure,
                        "depth": depth,
                    }
                )
    return sorted(out, key=lambda r: r["oms"])


def pose_after(graph, body: str, upper: str, seconds: float = 1.0) -> tuple[np.ndarray, str]:
    """World joint positions one second after the composition arrived, and the clip that plays
    the upper body then (the request may have been answered by looping)."""
    controller = Controller(graph, start=body, seed=0)
    runner = ScriptRunner(controller, record=False)
    resolution = runner.submit(f"{body} with Upper-Body {upper}")
    for _ in range(int(8 * graph.fps)):
        if all(controller.arrived(a.layer) for a in resolution.assignments):
            break
        runner.step()
    for _ in range(int(seconds * graph.fps)):
        rot, trans = runner.step()
    _, pos = forward_kinematics(graph.skeleton, rot[None], trans[None])
    li = graph.layer_index("Upper-Body")
    return pos[0], graph.clip_names[controller.effective(li)[0]]


def contact_sheet(graph, rows: list[dict], path: Path) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    sk = graph.skeleton
    upper_joints = set(graph.layers[graph.layer_index("Upper-Body")].layer.joints)
    carriers = set(sk.ancestors(sk.pelvis())[:-1])
    cols = 6
    n_rows = -(-len(rows) // cols)
    fig = Figure(figsize=(cols * 2.1, n_rows * 2.6), dpi=110)
    FigureCanvasAgg(fig)
    for i, row in enumerate(rows):
        ax = fig.add_subplot(n_rows, cols, i + 1)
        pos, playing = pose_after(graph, row["body"], row["upper"])
        pos = pos - pos[sk.pelvis()] * np.array([1.0, 0.0, 1.0])
        # look from the side the figure faces: project on the plane across its shoulders
        shoulders = pos[sk.index("Shoulder_L")] - pos[sk.index("Shoulder_R")] if "Shoulder_L" in sk.names else None
        across = np.array([1.0, 0.0, 0.0]) if shoulders is None else shoulders * np.array([1.0, 0.0, 1.0])
        across /= np.linalg.norm(across) or 1.0
        x = pos @ across
        for j in range(sk.n_joints):
            parent = int(sk.parents[j])
            if parent < 0 or j in carriers or parent in carriers:
                continue
            colour = "#f5a623" if j in upper_joints else "#8a93a6"
            ax.plot([x[parent], x[j]], [pos[parent, 1], pos[j, 1]], color=colour, lw=2.2, solid_capstyle="round")
        ax.set_xlim(-90, 90)
        ax.set_ylim(-5, 175)
        ax.set_aspect("equal")
        ax.axis("off")
        mark = "usable" if row["usable"] else "poor fit"
        ax.set_title(f"{row['body']}\n+ {playing}\nOMS {row['oms']:.1f} ({mark})", fontsize=7.5)
    fig.suptitle("Full body (grey) with another clip's upper body (orange), 1 s after arriving", fontsize=11)
    fig.tight_layout()
    save_figure(fig, path)


def judging_sheet(graph, rows: list[dict], path: Path, cols: int = 4, inch: float = 1.7) -> None:
    """Each combination at the samples where it goes deepest, front and side (upper body orange,
    bones as capsules to scale, the two segments that go deepest red), titled with its flag: the
    sheet to check the flags by eye."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    li = graph.layer_index("Upper-Body")
    parents = np.array([graph.clip_index(r["body"]) for r in rows], dtype=np.int64)
    parts = np.array([graph.clip_index(r["upper"]) for r in rows], dtype=np.int64)
    worst = worst_poses(graph, li, parents, parts)
    capsules = worst.capsules
    part_rows = np.zeros(worst.poses.shape[1], dtype=bool)
    part_rows[list(graph.layers[li].layer.joints)] = True
    part_rows[-1] = part_rows[capsules.head]
    span = 170.0  # each view spans `span` units in `inch` inches
    prefix = os.path.commonprefix(list(graph.clip_names))  # "dataset-1_" of a whole Bandai set
    n_rows = -(-len(rows) // cols)
    fig = Figure(figsize=(cols * 2 * inch, n_rows * inch * 1.15), dpi=110)
    FigureCanvasAgg(fig)
    points_per_unit = inch * 72 / span
    for i, row in enumerate(rows):
        pose = worst.poses[i]
        for view, axis in enumerate((0, 2)):  # front: across the body (x); side: along its facing (z)
            ax = fig.add_subplot(n_rows, 2 * cols, 2 * i + view + 1)
            for (a, b), radius in zip(capsules.bones, capsules.radii, strict=True):
                colour = "#f5a623" if part_rows[a] and part_rows[b] else "#8a93a6"
                ax.plot([pose[a, axis], pose[b, axis]], [pose[a, 1], pose[b, 1]], color=colour, alpha=0.55,
                        lw=max(0.8, 2 * radius * points_per_unit), solid_capstyle="round")
            for a, b in worst.segments[i]:
                ax.plot([pose[a, axis], pose[b, axis]], [pose[a, 1], pose[b, 1]], color="#e0002a", lw=1.6,
                        marker="o", markersize=2.5)
            ax.axhline(0.0, color="#444", lw=0.6)
            ax.set_xlim(-span / 2, span / 2)
            ax.set_ylim(-10, span - 10)
            ax.set_aspect("equal")
            ax.axis("off")
        k = int(worst.measure[i])
        mark = "FLAGGED" if row["flagged"] else "clean"
        names = " + ".join(row[key].removeprefix(prefix) for key in ("body", "upper"))
        title = ax.set_title(f"{i + 1}. {names}: {mark}, {MEASURES[k]} {worst.depths[i, k]:.1f}", fontsize=6.5,
                             loc="right")
        title.set_in_layout(False)  # it spans both views
    fig.suptitle("Upper body (orange) over another clip's body (grey) where the pair goes deepest, front and "
                 "side; red: the two segments that go deepest", fontsize=9)
    fig.tight_layout()
    save_figure(fig, path)


def main() -> None:
    args, graph = arguments(__doc__, sheet=24, judge=12, seed=0, remeasure=0)
    if args.remeasure:
        measure_plausibility(graph, [c.positions() for c in graph.clips],
                             graph.layers[graph.root_layer].connectivity.height, parts_per_parent=len(graph.clips))
    rows = combinations(graph)
    usable = [r for r in rows if r["usable"]]
    bodies = sorted({r["body"] for r in rows})
    result = {
        "clips": len(graph.clips),
        "bodies": len(bodies),
        "combinations": len(rows),
        "usable": len(usable),
        "usable_bound_oms": USABLE_FACTOR * graph.layers[graph.layer_index("Upper-Body")].threshold,
        "thesis": {"clips": 8, "combinations": 49, "usable": 24},
        "rows": rows,
    }
    # the best-fitting genuinely new ones (body and upper body from different kinds of clip,
    # e.g. a walk that talks), then the worst few for contrast
    kind = {c.name: graph.layers[graph.root_layer].tags[i][:1] for i, c in enumerate(graph.clips)}
    new = [r for r in usable if kind[r["body"]] != kind[r["upper"]]]
    result["usable_across_kinds"] = len(new)
    flagged = [r for r in rows if r["flagged"]]
    result["flagged"] = len(flagged)
    result["flagged_usable"] = sum(r["usable"] for r in flagged)
    result["flagged_by"] = {m: sum(r["worst"] == m for r in flagged) for m in MEASURES}
    shown = new[: max(args.sheet - 6, 0)] + rows[-6:]
    contact_sheet(graph, shown, args.out / "combinations.png")
    rng = np.random.default_rng(args.seed)
    clean = [r for r in rows if not r["flagged"]]
    judged = [flagged[i] for i in sorted(rng.permutation(len(flagged))[: args.judge].tolist())]
    judged += [clean[i] for i in sorted(rng.permutation(len(clean))[: args.judge].tolist())]
    result["judged_flagged"], result["judged_clean"] = min(args.judge, len(flagged)), min(args.judge, len(clean))
    judging_sheet(graph, judged, args.out / "combinations-flags.png")
    save_json(result, args.out / "combinations.json")
    print(json.dumps({k: v for k, v in result.items() if k != "rows"}, indent=1))
    print()
    print(
        f"{len(rows)} playable (full body x upper body) combinations of {len(graph.clips)} clips; "
        f"{len(usable)} fit (OMS <= {result['usable_bound_oms']:.1f} cm). Thesis: 49 of 8 clips, 24 usable."
    )
    print(f"{len(new)} of the usable ones join different kinds of clip (e.g. a walk with a talking upper body).")
    words = ", ".join(f"{n} {MEASURE_WORDS[m]}" for m, n in result["flagged_by"].items())
    print(f"{len(flagged)} look implausible (flagged by the build: {words}), {result['flagged_usable']} of them "
          "usable by OMS; the run time avoids them.")
    print(f"wrote {args.out / 'combinations.png'}, {args.out / 'combinations-flags.png'} and "
          f"{args.out / 'combinations.json'}")


if __name__ == "__main__":
    main()
