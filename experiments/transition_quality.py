"""Transition quality: the multi-layered graph against a plain full-body motion graph (Kovar 2002)
built from the same clips with the same threshold.

The tasks are the run-time benchmark's layered requests (2 and 3 layers, 8 start clips each, from
random start frames), e.g. `WALK with Upper-Body TALK`. The layered graph plays them as written.
A plain graph has one graph for the whole body, so the closest it can come is to play, whole,
the clip that the layered run put on the most specific part (for `WALK with Upper-Body TALK`,
the TALK clip: the body stops walking); a clip pruned from the full-body graph it cannot play at
all. Both then hold for 3 s. Measured on each pose stream:
seconds to the target, transitions taken and their RMS point error, foot skating, the velocity
jump at blend boundaries, and how many of the command's terms the result shows.

    python experiments/transition_quality.py [--graph bandai.mlmg] [--trials 5] [--out experiments/out]

``--graph`` must be built from the sample config (examples/bandai.toml), whose root layer the
plain graph is built from.
"""

from __future__ import annotations

import json
import tempfile
import tomllib
from pathlib import Path

import numpy as np
import tomli_w
from common import arguments, save_figure, save_json
from runtime import COMMANDS, until

from mlmg.construct.layers import build_multilayer
from mlmg.graph.multilayer import MultiLayerGraph
from mlmg.project import load_project
from mlmg.project.sample import sample_config
from mlmg.runtime.controller import Controller
from mlmg.runtime.metrics import evaluate, source_foot_skating
from mlmg.script.resolver import Resolution
from mlmg.script.runner import ScriptRunner

HOLD_S = 3.0
LIMIT_S = 20.0


def plain_graph(config: Path, root: str) -> MultiLayerGraph:
    """The same project with only its root layer: a classic full-body motion graph."""
    cfg = tomllib.loads(config.read_text(encoding="utf-8"))
    cfg["clip_dir"] = str((config.parent / cfg.get("clip_dir", ".")).resolve())
    cfg["layers"] = [layer for layer in cfg["layers"] if layer["name"] == root]
    for clip in cfg["clips"]:
        clip.pop("layer_tags", None)
        clip.pop("exclude_layers", None)
    rules = [r for r in cfg.get("transitions", []) if root in r.get("layers", [root])]
    cfg["transitions"] = [{**r, "layers": [root]} if "layers" in r else r for r in rules]
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "plain.toml"
        path.write_text(tomli_w.dumps(cfg), encoding="utf-8")
        return build_multilayer(load_project(path))


def play(graph: MultiLayerGraph, start: str, frame: int, command: str) -> tuple[ScriptRunner, Resolution, float | None]:
    """Play ``command`` from ``start`` at ``frame``; seconds to arrive (None: not within the limit)."""
    runner = ScriptRunner(Controller(graph, start=start, frame=frame, seed=0))
    resolution = runner.submit(command)
    named = [a.layer for a in resolution.assignments]
    arrived = until(runner, lambda c=runner.controller: all(c.arrived(li) for li in named), LIMIT_S)
    for _ in range(int(HOLD_S * graph.fps)):
        runner.step()
    return runner, resolution, arrived


def quality(graph: MultiLayerGraph, runner: ScriptRunner, arrived: float | None) -> dict:
    c = runner.controller
    m = evaluate(graph.skeleton, np.stack(runner.rotations), np.stack(runner.translations), graph.fps,
                 c.transition_rms(), c.blend_boundaries())  # fmt: skip
    root_rms = [float(graph.layers[li].graph.transitions.rms[e]) for _, li, e in c.taken if li == graph.root_layer]
    part_rms = [float(graph.layers[li].graph.transitions.rms[e]) for _, li, e in c.taken if li != graph.root_layer]
    return {
        "arrived_s": arrived,
        "transitions": m.transitions,
        "root_rms": root_rms,
        "part_rms": part_rms,
        "foot_skating": m.foot_skating_ratio,
        "velocity_jump_boundary": m.velocity_jump_boundary,
        "velocity_jump_elsewhere": m.velocity_jump_elsewhere,
    }


def trial(layered: MultiLayerGraph, plain: MultiLayerGraph, start: str, frame: int, command: str) -> dict:
    runner, resolution, arrived = play(layered, start, frame, command)
    wanted = [(a.layer, set(a.clips)) for a in resolution.assignments]
    deepest = max(resolution.assignments, key=lambda a: int(layered.tree.depth[a.layer]))
    target = layered.clip_names[runner.controller.effective(deepest.layer)[0]]
    shown_layered = sum(runner.controller.effective(li)[0] in clips for li, clips in wanted)
    result = {
        "start": start, "frame": frame, "command": command, "plain_command": f"Full-Body {target}",
        "terms": len(wanted),
        "layered": {**quality(layered, runner, arrived), "terms_shown": shown_layered},
    }
    if layered.clip_index(target) not in plain.layers[plain.root_layer].graph.clips_present():
        # pruned from the full-body graph: a plain graph cannot show that motion at all
        result["plain"] = {"playable": False, "arrived_s": None, "terms_shown": 0}
        return result
    plain_runner, _, plain_arrived = play(plain, start, frame, f"Full-Body {target}")
    plain_clip = plain_runner.controller.effective(plain.root_layer)[0]
    shown_plain = sum(plain_clip in clips for _, clips in wanted)
    result["plain"] = {**quality(plain, plain_runner, plain_arrived), "terms_shown": shown_plain}
    return result


def summary(trials: list[dict], which: str) -> dict:
    everything = [t[which] for t in trials]
    runs = [r for r in everything if r.get("playable", True)]
    arrived = [r["arrived_s"] for r in everything if r["arrived_s"] is not None]
    root = [x for r in runs for x in r["root_rms"]]
    part = [x for r in runs for x in r["part_rms"]]
    return {
        "trials": len(everything),
        "playable": len(runs),
        "arrived": len(arrived),
        "arrive_median_s": float(np.median(arrived)) if arrived else None,
        "transitions_mean": float(np.mean([r["transitions"] for r in runs])),
        "root_transitions": len(root),
        "root_rms_mean": float(np.mean(root)) if root else None,
        "part_transitions": len(part),
        "part_rms_mean": float(np.mean(part)) if part else None,
        "foot_skating_mean": float(np.mean([r["foot_skating"] for r in runs])),
        "velocity_jump_boundary_mean": float(np.nanmean([r["velocity_jump_boundary"] for r in runs])),
        "velocity_jump_elsewhere_mean": float(np.mean([r["velocity_jump_elsewhere"] for r in runs])),
        "terms_shown": sum(r["terms_shown"] for r in everything),
        "terms": sum(t["terms"] for t in trials),
    }


def plot(result: dict, path: Path) -> None:
    """Side-by-side bars of the comparable figures, layered against plain."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    panels = [
        ("terms of the\ncommand shown", lambda s: 100 * s["terms_shown"] / s["terms"], "%"),
        ("seconds to the\ntarget (median)", lambda s: s["arrive_median_s"], "s"),
        ("whole-body transition\nRMS error (mean)", lambda s: s["root_rms_mean"] or 0.0, "cm"),
        ("velocity jump at\nblends / elsewhere", lambda s: s["velocity_jump_boundary_mean"]
         / s["velocity_jump_elsewhere_mean"], "ratio (1 = seamless)"),
        ("foot skating (share\nof planted frames)", lambda s: 100 * s["foot_skating_mean"], "%"),
    ]
    fig = Figure(figsize=(11, 3.8), dpi=120)
    FigureCanvasAgg(fig)
    colors = {"layered": "#4c8bd6", "plain": "#9a9a9a"}
    for i, (title, value, unit) in enumerate(panels):
        ax = fig.add_subplot(1, len(panels), i + 1)
        values = [value(result[w]) for w in ("layered", "plain")]
        ax.bar([0, 1], values, color=[colors["layered"], colors["plain"]])
        for x, v in enumerate(values):
            ax.text(x, v, f"{v:.1f}", ha="center", va="bottom", fontsize=8)
        ax.set_xticks([0, 1], ["layered", "plain\nfull body"])
        ax.set_title(title, fontsize=9)
        ax.set_ylabel(unit, fontsize=8)
        ax.margins(y=0.15)
        if unit == "%" and "skating" in title:
            ax.axhline(100 * result["source_foot_skating"], color="black", ls="--", lw=1, label="source clips")
            ax.legend(frameon=False, fontsize=7, loc="upper right")
    fig.suptitle(f"{result['layered']['trials']} layered requests (2 and 3 layers) on both graphs", fontsize=10)
    fig.tight_layout()
    save_figure(fig, path)


def main() -> None:
    args, layered = arguments(__doc__, trials=5)
    plain = plain_graph(sample_config(), layered.layers[layered.root_layer].name)
    rng = np.random.default_rng(0)
    root = layered.layers[layered.root_layer].graph
    trials = []
    for layers in (2, 3):
        for start, command in COMMANDS[layers]:
            frames = root.node_frame[root.node_clip == layered.clip_index(start)]
            for _ in range(args.trials):
                frame = int(rng.integers(frames[0], frames[-1] + 1))
                trials.append(trial(layered, plain, start, frame, command))
    result = {
        "layered": summary(trials, "layered"),
        "plain": summary(trials, "plain"),
        "source_foot_skating": source_foot_skating(layered.skeleton, layered.clips),
        "trials": trials,
    }
    save_json(result, args.out / "transition_quality.json")
    plot(result, args.out / "transition_quality.png")
    print(json.dumps({k: v for k, v in result.items() if k != "trials"}, indent=1))
    print(f"wrote {args.out / 'transition_quality.png'} and {args.out / 'transition_quality.json'}")


if __name__ == "__main__":
    main()
