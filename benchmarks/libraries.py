"""Libraries a user brings, which the sample is not: one mix of clips in other conventions, each
built the way a user would (`mlmg init`, then `mlmg build`, no edits) and played.

The clips are a few of every motion type of ../shared's Bandai-Namco set (walks sideways and
backwards, dashes, kicks, punches, dances, gestures; the bundled sample's 21 clips without it),
in styles chosen by a seed. Variants of that mix:

- ``as-is``: 30 fps, Y-up, centimetres, Bandai's joint names;
- ``60fps``, ``120fps``: resampled;
- ``mirrored``: left and right swapped in the names and the motion;
- ``cmu-inches``: joints renamed as CMU's files name them (Hips, LeftUpLeg, ...), lengths in inches;
- ``z-up``: the world turned Z-up, as Blender and 3ds Max write it;
- ``rotations-only``: three rotation channels per joint below the pelvis, as most exporters write;
- ``hips-root``: the Hips as the root joint (no static joint above it), as CMU and Mixamo have it;
- ``root-motion``: the root joint carries the pelvis' ground track and heading, as engines export
  root motion (Bandai's root stands still at the origin);
- ``mixamo``: the Hips as root, Mixamo's namespaced names (``mixamorig:LeftHandIndex2``) and
  curling fingers;
- ``game-rig``: Unreal mannequin's names, limb twist joints, curling fingers and IK helper joints
  under the root (mlmg.testing.game_rig): 22 joints become 67, end joints mid-limb and outside the figure;
- ``everything``: 60 fps, mirrored, rotation channels only, the Hips as root, CMU names, inches and
  Z-up at once.

Reported per variant: the build's time; per layer, the threshold as a share of the figure's
height, the transitions and the clips its graph keeps; at run time, for commands between motion
types (one layer; two layers, a type with another on the upper body), the latency from command
to target (median, p90, refused), the transition RMS against the layer threshold, and for a
script through every type the foot-skating ratio against the source clips' and the velocity
jump at blend boundaries against elsewhere and inside blends against the frames beside them.
What should be alike across variants is alike only if mlmg does not depend on the conventions.

    python benchmarks/libraries.py [--data DIR] [--per-type 2] [--workdir DIR] [--only as-is,z-up]
"""

from __future__ import annotations

import argparse
import json
import re
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np
from runtime import latency
from sample import REPO
from scale_library import DEFAULT_DATA, mirrored

from mlmg.apps.synthesis import run_script
from mlmg.construct.layers import build_multilayer
from mlmg.graph.store import load_graph, save_graph
from mlmg.motion.axes import written_up
from mlmg.motion.bvh import load_bvh, pose_to_channels, save_bvh
from mlmg.motion.clip import Clip
from mlmg.motion.resample import resample
from mlmg.motion.skeleton import forward_kinematics
from mlmg.project import load_project
from mlmg.project.init import write_default_config
from mlmg.runtime.controller import Settings
from mlmg.runtime.metrics import figure_height
from mlmg.script import parse_script
from mlmg.testing.game_rig import game_rig, hips_root, mixamo_names, unreal_names, with_fingers, with_root_motion

# Bandai's joint names as CMU's BVH files name the same joints
CMU_NAMES = {
    "joint_Root": "Root", "Hips": "Hips", "Spine": "LowerBack", "Chest": "Spine1", "Neck": "Neck", "Head": "Head",
    "Shoulder_L": "LeftShoulder", "UpperArm_L": "LeftArm", "LowerArm_L": "LeftForeArm", "Hand_L": "LeftHand",
    "Shoulder_R": "RightShoulder", "UpperArm_R": "RightArm", "LowerArm_R": "RightForeArm", "Hand_R": "RightHand",
    "UpperLeg_L": "LeftUpLeg", "LowerLeg_L": "LeftLeg", "Foot_L": "LeftFoot", "Toes_L": "LeftToeBase",
    "UpperLeg_R": "RightUpLeg", "LowerLeg_R": "RightLeg", "Foot_R": "RightFoot", "Toes_R": "RightToeBase",
}  # fmt: skip
INCH_CM = 2.54


def cmu_inches(clip: Clip) -> Clip:
    """The clip with CMU's joint names and its lengths in inches."""
    sk = clip.skeleton
    ends = tuple(tuple(tuple(v / INCH_CM for v in site) for site in sites) for sites in sk.end_sites)
    skeleton = replace(sk, names=tuple(CMU_NAMES.get(n, n) for n in sk.names), offsets=sk.offsets / INCH_CM,
                       end_sites=ends)  # fmt: skip
    return replace(clip, skeleton=skeleton, translations=clip.translations / INCH_CM, channel_values=None)


def rotations_only(clip: Clip) -> Clip:
    """Three rotation channels on every joint below the two that carry the trajectory (Bandai's
    static root and its Hips), as most exporters write: those bones keep their rest length."""
    sk = clip.skeleton
    channels = tuple(ch if j <= 1 else tuple(c for c in ch if c.endswith("rotation"))
                     for j, ch in enumerate(sk.channels))
    translations = clip.translations.copy()
    translations[:, 2:] = sk.offsets[None, 2:]
    return replace(clip, skeleton=replace(sk, channels=channels), translations=translations, channel_values=None)


def z_up(clip: Clip) -> Clip:
    return written_up(clip, "z")


def at(fps: float) -> Callable[[Clip], Clip]:
    return lambda clip: resample(clip, fps)


VARIANTS: dict[str, list[Callable[[Clip], Clip]]] = {
    "as-is": [],
    "60fps": [at(60.0)],
    "120fps": [at(120.0)],
    "mirrored": [mirrored],
    "cmu-inches": [cmu_inches],
    "z-up": [z_up],
    "rotations-only": [rotations_only],
    "hips-root": [hips_root],
    "game-rig": [game_rig],
    "root-motion": [with_root_motion],
    "mixamo": [hips_root, unreal_names, with_fingers, mixamo_names],
    "everything": [at(60.0), mirrored, rotations_only, hips_root, cmu_inches, z_up],
}


def motion_type(stem: str) -> str:
    """``dataset-1_walk-left_angry_001`` -> ``walk-left``: the word after the set's prefix."""
    return re.sub(r"^dataset-\d+_", "", stem).split("_")[0]


def chosen_files(data: Path, per_type: int, seed: int = 0) -> list[Path]:
    """``per_type`` files of every motion type in ``data``, in styles drawn by ``seed``."""
    by_type: dict[str, list[Path]] = {}
    for f in sorted(data.glob("*.bvh")):
        by_type.setdefault(motion_type(f.stem), []).append(f)
    rng = np.random.default_rng(seed)
    out = []
    for files in by_type.values():
        picks = rng.choice(len(files), size=min(per_type, len(files)), replace=False)
        out += [files[i] for i in sorted(picks)]
    return out


def write_variant(files: list[Path], steps: list[Callable[[Clip], Clip]], folder: Path) -> None:
    """The files, each turned by ``steps``, as BVH in ``folder`` (made once per variant)."""
    folder.mkdir(parents=True, exist_ok=True)
    for f in files:
        out = folder / f.name
        if out.is_file():
            continue
        clip = load_bvh(f)
        for step in steps:
            clip = step(clip)
        sk = clip.skeleton
        clip = replace(clip, channel_values=np.round(pose_to_channels(sk, clip.rotations, clip.translations), 5))
        save_bvh(clip, out)


def layer_rows(graph) -> list[dict]:  # noqa: ANN001 - MultiLayerGraph
    clip = graph.clips[0]
    _, positions = forward_kinematics(graph.skeleton, clip.rotations, clip.translations)
    moving = np.ptp(positions, axis=0).max(axis=-1) > 0  # a static root joint on the floor is no part of the figure
    height = figure_height(positions[:, moving])
    rows = []
    for lg in graph.layers:
        rows.append({
            "layer": lg.name,
            "threshold_height_share": lg.threshold / height,
            "transitions": int(lg.graph.transitions.rms.size),
            "clips_kept": int(lg.clips_in_graph().size),
            "clips": len(graph.clips),
        })  # fmt: skip
    return rows


def commands(graph, rng: np.random.Generator) -> dict[int, list[tuple[str, str]]]:  # noqa: ANN001
    """(start clip, command) pairs between motion types: one layer ("DASH" from a walk), and two
    (a type with another type on the second layer, which init names Upper-Body)."""
    root = graph.layers[graph.root_layer].graph
    names = [n for i, n in enumerate(graph.clip_names) if (root.node_clip == i).any()]  # a dropped clip cannot start
    types = sorted({motion_type(n).upper() for n in names})
    start_of = {t: next(n for n in names if motion_type(n).upper() == t) for t in types}
    second = graph.layers[1].name if len(graph.layers) > 1 else None
    one, two = [], []
    for i, t in enumerate(types):
        target = types[(i + 1 + int(rng.integers(len(types) - 1))) % len(types)]
        one.append((start_of[t], target))
        if second is not None:
            other = types[(i + 1 + int(rng.integers(len(types) - 1))) % len(types)]
            two.append((start_of[t], f"{target} with {second} {other}"))
    return {1: one, 2: two} if two else {1: one}


def tour(graph, seconds: float) -> str:  # noqa: ANN001
    """A script through every motion type, then each with the next one on the second layer."""
    types = sorted({motion_type(n).upper() for n in graph.clip_names})
    lines = [f"{t} for {seconds:g} sec" for t in types]
    if len(graph.layers) > 1:
        pairs = zip(types, types[1:] + types[:1], strict=True)
        lines += [f"{a} with {graph.layers[1].name} {b} for {seconds:g} sec" for a, b in pairs]
    return "\n".join(lines)


def measure(name: str, files: list[Path], workdir: Path, trials: int, settings: Settings) -> dict:
    folder = workdir / name
    write_variant(files, VARIANTS[name], folder)
    config = folder / "project.toml"
    if not config.is_file():
        write_default_config(folder, config)
    path = folder / "graph.mlmg"
    t0 = time.perf_counter()
    save_graph(build_multilayer(load_project(config)), path)
    build_s = time.perf_counter() - t0
    graph = load_graph(path)
    rng = np.random.default_rng(0)
    row: dict = {"variant": name, "fps": graph.fps, "frames": int(sum(c.n_frames for c in graph.clips)),
                 "build_s": build_s, "layers": layer_rows(graph), "latency": {}}  # fmt: skip
    threshold = {lg.name: lg.threshold for lg in graph.layers}
    for layers, pairs in commands(graph, rng).items():
        lat = latency(graph, layers, trials, settings, pairs)
        lat["rms_over_threshold"] = lat["rms_mean"] / threshold[graph.layers[0].name]
        row["latency"][layers] = lat
    run = run_script(graph, parse_script(tour(graph, 4.0)), seed=0, settings=settings)
    m = run.metrics
    row["tour"] = {
        "skating_ratio": m.foot_skating_ratio / max(run.source_foot_skating, 1e-9),
        "jump_ratio": m.velocity_jump_boundary / max(m.velocity_jump_elsewhere, 1e-9),
        "blend_jump_ratio": m.velocity_jump_in_blends / max(m.velocity_jump_around_blends, 1e-9),
        "problems": len(run.problems),
        "seconds": m.frames / graph.fps,
    }
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    bundled = REPO / "data" / "bandai-namco-1"
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA if DEFAULT_DATA.is_dir() else bundled)
    parser.add_argument("--per-type", type=int, default=2)
    parser.add_argument("--trials", type=int, default=5, help="random start frames per command")
    parser.add_argument("--workdir", type=Path, default=Path("/tmp/mlmg-libraries"))
    parser.add_argument("--only", default=",".join(VARIANTS))
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a run-time setting")
    args = parser.parse_args()
    settings = Settings().with_pairs(args.set)
    files = chosen_files(args.data, args.per_type)
    rows = [measure(name, files, args.workdir, args.trials, settings) for name in args.only.split(",")]
    print(json.dumps({"clips": [f.name for f in files], "variants": rows}, indent=1))
    print()
    print(f"{len(files)} clips from {args.data}")
    print(f"{'variant':>14} {'fps':>4} {'frames':>7} {'build s':>7} | kept clips per layer | thr/height | "
          f"1L lat med/p90/refused | 2L lat med/p90/refused | rms/thr | skate | jump | in/around")
    for r in rows:
        kept = "/".join(str(x["clips_kept"]) for x in r["layers"]) + f" of {r['layers'][0]['clips']}"
        thr = "/".join(f"{x['threshold_height_share'] * 100:.1f}" for x in r["layers"]) + "%"
        lat = [r["latency"].get(n) for n in (1, 2)]
        cells = [f"{x['to_median_s']:.2f}/{x['to_p90_s']:.2f}/{x['failed'] + x['unresolved']}" if x else "-"
                 for x in lat]
        t = r["tour"]
        print(f"{r['variant']:>14} {r['fps']:>4g} {r['frames']:>7} {r['build_s']:>7.1f} | {kept:>20} | {thr} | "
              f"{cells[0]:>22} | {cells[1]:>22} | {r['latency'][1]['rms_over_threshold']:>7.2f} | "
              f"{t['skating_ratio']:>5.2f} | {t['jump_ratio']:>4.2f} | {t['blend_jump_ratio']:>9.2f}")
    print("(thr/height: each layer's threshold as a share of the figure's height; lat in seconds of motion)")


if __name__ == "__main__":
    main()
