"""OMS validation (thesis section 6.2, fig. 6.4): does the Overall Motion Similarity pick the
part motion that fits the body it is put on?

`Walk with Upper-Body TALK` is run from 20 random start frames of the walk clip, once choosing
the TALK clip by OMS against the walk (the thesis' method) and once by local search alone (the
nearest TALK clip reachable, the thesis' baseline). For each trial: which TALK clip was taken,
and over 3, 10 and 20 s after arrival the point-cloud distance between the upper body that
plays and the walk's own upper body at the same moment (RMS per frame, cm; summed as in the
thesis and averaged). The thesis: OMS picked the better TALK clip 20 of 20 times, local search
fell into a worse one 4 of 20 times.

    python experiments/oms_validation.py [--graph bandai.mlmg] [--trials 20] [--out experiments/out]
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from common import arguments, save_figure, save_json

from mlmg.motion.clip import cloud_mask, layer_points
from mlmg.motion.skeleton import forward_kinematics
from mlmg.runtime.controller import Controller, Settings
from mlmg.script.runner import ScriptRunner

WALK = "walk_normal"
COMMAND = f"{WALK} with Upper-Body TALK"
HORIZONS = (3.0, 10.0, 20.0)


def part_distance(graph, layer: int, rotations: np.ndarray, translations: np.ndarray, originals) -> np.ndarray:
    """Per frame, the RMS distance between the layer's cloud in the played pose and in the
    parent's own clip at the parent's frame (``originals``: (clip, frame) per frame)."""
    lg = graph.layers[layer]
    weights = lg.weights[cloud_mask(graph.skeleton, lg.layer)]
    world_rot, world_pos = forward_kinematics(graph.skeleton, rotations, translations)
    played = layer_points(world_rot, world_pos, graph.skeleton, lg.layer)
    reference = np.stack(
        [
            layer_points(*(x[f : f + 1] for x in graph_transforms(graph, c)), graph.skeleton, lg.layer)[0]
            for c, f in originals
        ]
    )
    sq = np.einsum("fj,j->f", np.square(played - reference).sum(axis=-1), weights)
    return np.sqrt(sq / weights.sum())


_TRANSFORMS: dict[int, tuple[np.ndarray, np.ndarray]] = {}


def graph_transforms(graph, clip: int) -> tuple[np.ndarray, np.ndarray]:
    if clip not in _TRANSFORMS:
        _TRANSFORMS[clip] = graph.clips[clip].global_transforms()
    return _TRANSFORMS[clip]


def trial(graph, frame: int, choice: str, seconds: float) -> dict:
    controller = Controller(graph, start=WALK, frame=frame, seed=frame, settings=Settings(child_choice=choice))
    runner = ScriptRunner(controller)
    resolution = runner.submit(COMMAND)
    upper = graph.layer_index("Upper-Body")
    for _ in range(int(10 * graph.fps)):
        if all(controller.arrived(a.layer) for a in resolution.assignments):
            break
        runner.step()
    chosen = graph.clip_names[controller.tracks[upper].clip]
    rotations, translations, originals = [], [], []
    for _ in range(int(seconds * graph.fps)):
        rot, trans = runner.step()
        root = controller.tracks[graph.root_layer]
        if root.blend is not None:
            continue  # the body is itself between two clips: no single original to compare with
        rotations.append(rot)
        translations.append(trans)
        originals.append((root.clip, min(int(root.frame), graph.clips[root.clip].n_frames - 1)))
    distance = part_distance(graph, upper, np.stack(rotations), np.stack(translations), originals)
    per_horizon = {}
    for h in HORIZONS:
        d = distance[: int(h * graph.fps)]
        per_horizon[f"{h:g}s"] = {"sum": float(d.sum()), "mean": float(d.mean())}
    return {"start_frame": frame, "chosen": chosen, "distance": per_horizon}


def main() -> None:
    args, graph = arguments(__doc__, trials=20)
    upper = graph.layers[graph.layer_index("Upper-Body")]
    walk = graph.clip_index(WALK)
    talk = [c for c in range(len(graph.clips)) if "TALK" in upper.tags[c] and c in upper.graph.clips_present()]
    best = graph.clip_names[min(talk, key=lambda c: upper.oms[walk, c])]
    root = graph.layers[graph.root_layer].graph
    frames = root.node_frame[root.node_clip == walk]
    starts = np.linspace(frames[0], frames[-1], args.trials).astype(int)
    results = {}
    for choice in ("oms", "path"):
        trials = [trial(graph, int(f), choice, max(HORIZONS)) for f in starts]
        results[choice] = {
            "best_fit_picked": sum(t["chosen"] == best for t in trials),
            "trials": len(trials),
            "chosen": {
                name: sum(t["chosen"] == name for t in trials) for name in sorted({t["chosen"] for t in trials})
            },
            "distance": {
                f"{h:g}s": {
                    "sum_mean": float(np.mean([t["distance"][f"{h:g}s"]["sum"] for t in trials])),
                    "per_frame_mean": float(np.mean([t["distance"][f"{h:g}s"]["mean"] for t in trials])),
                }
                for h in HORIZONS
            },
        }
    results["oms_table"] = {graph.clip_names[c]: round(float(upper.oms[walk, c]), 2) for c in talk}
    results["best_fit"] = best
    print(json.dumps(results, indent=1))
    print()
    print(f"{COMMAND}: best-fitting TALK clip by OMS is {best}")
    print(
        f"{'choice':>6} {'best picked':>12} " + " ".join(f"{'sum ' + f'{h:g}s':>10} {'cm/frame':>8}" for h in HORIZONS)
    )
    for choice in ("oms", "path"):
        r = results[choice]
        cells = " ".join(
            f"{r['distance'][f'{h:g}s']['sum_mean']:>10.0f} {r['distance'][f'{h:g}s']['per_frame_mean']:>8.2f}"
            for h in HORIZONS
        )
        print(f"{choice:>6} {r['best_fit_picked']:>6}/{r['trials']:<5} {cells}")
    plot(results, args.out / "oms_validation.png")
    save_json(results, args.out / "oms_validation.json")
    print(f"wrote {args.out / 'oms_validation.png'}")


def plot(results: dict, path: Path) -> None:
    """Grouped bars: mean summed distance per horizon, with OMS and by local search alone."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7, 4), dpi=120)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    x = np.arange(len(HORIZONS))
    for i, (choice, label) in enumerate((("oms", "OMS (thesis 5.2)"), ("path", "local search only"))):
        values = [results[choice]["distance"][f"{h:g}s"]["sum_mean"] for h in HORIZONS]
        ax.bar(
            x + (i - 0.5) * 0.38,
            values,
            width=0.38,
            label=f"{label}: best clip {results[choice]['best_fit_picked']}/{results[choice]['trials']}",
        )
    ax.set_xticks(x, [f"{h:g} s" for h in HORIZONS])
    ax.set_ylabel("summed upper-body distance to the walk's own (cm)")
    ax.set_title(f"{COMMAND}: lower = fits the body better")
    ax.legend(frameon=False)
    fig.tight_layout()
    save_figure(fig, path)


if __name__ == "__main__":
    main()
