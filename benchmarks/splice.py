"""Splice corrections (Heck, Kovar & Gleicher 2006) against plain composition, measured.

For upper-body motions played over walking and running, with each correction off and on:
hand and head jitter (mean acceleration, cm/s^2), velocity jump at blend boundaries (metrics),
and how far the chest's facing strays from the body's heading (degrees; the source clips' own
value is printed for scale). Prints JSON and a table.

    python benchmarks/splice.py [--graph bandai.mlmg] [--seconds 8]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from sample import sample_graph

from mlmg.motion import quat
from mlmg.motion.skeleton import forward_kinematics
from mlmg.runtime.controller import Controller, Settings
from mlmg.runtime.metrics import evaluate
from mlmg.runtime.splice import ClipRhythm
from mlmg.script.runner import ScriptRunner

COMPOSITIONS = [
    ("walk_normal", "WALK with Upper-Body walk_happy"),
    ("walk_normal", "WALK with Upper-Body walk_proud"),
    ("walk_tired", "WALK with Upper-Body TALK"),
    ("walk_normal", "WALK with Upper-Body WAVE"),
    ("run_proud", "RUN with Upper-Body run_happy"),
    ("walk_happy", "WALK with Upper-Body bye_happy"),
]
VARIANTS = {
    "plain": Settings(splice_posture=False, splice_timing=False),
    "posture": Settings(splice_posture=True, splice_timing=False),
    "timing": Settings(splice_posture=False, splice_timing=True),
    "both": Settings(splice_posture=True, splice_timing=True),
}


def chest_heading_error(graph, rotations, translations) -> float:
    """How far the chest's yaw strays from the body's smoothed heading: mean absolute deviation
    of their difference from its median, in degrees (skeletons differ in which local axis points
    forward, so the constant part is not counted)."""
    from scipy.ndimage import uniform_filter1d
    from scipy.spatial.transform import Rotation

    world_rot, _ = forward_kinematics(graph.skeleton, rotations, translations)
    sk = graph.skeleton
    chest = sk.index("Chest")
    q = Rotation.from_matrix(world_rot[:, [sk.pelvis(), chest]].reshape(-1, 3, 3)).as_quat().reshape(-1, 2, 4)
    pelvis_yaw = uniform_filter1d(np.unwrap(quat.yaw(q[:, 0])), size=int(graph.fps), mode="nearest")
    chest_yaw = np.unwrap(quat.yaw(q[:, 1]))
    diff = np.angle(np.exp(1j * (chest_yaw - pelvis_yaw)))
    diff = np.angle(np.exp(1j * (diff - np.median(diff))))
    return float(np.degrees(np.abs(diff)).mean())


def jitter(graph, rotations, translations) -> float:
    _, pos = forward_kinematics(graph.skeleton, rotations, translations)
    sk = graph.skeleton
    joints = [sk.index("Hand_L"), sk.index("Hand_R"), sk.index("Head")]
    accel = np.diff(pos[:, joints], n=2, axis=0) * graph.fps**2
    return float(np.linalg.norm(accel, axis=-1).mean())


def measure(graph, settings: Settings, seconds: float) -> dict:
    rows = []
    for start, command in COMPOSITIONS:
        controller = Controller(graph, start=start, seed=0, settings=settings)
        runner = ScriptRunner(controller)
        resolution = runner.submit(command)
        for _ in range(int(10 * graph.fps)):
            if all(controller.arrived(a.layer) for a in resolution.assignments):
                break
            runner.step()
        first = len(runner.rotations)
        n_taken = len(controller.taken)
        for _ in range(int(seconds * graph.fps)):
            runner.step()
        rot, trans = np.stack(runner.rotations[first:]), np.stack(runner.translations[first:])
        boundaries = [f - first for f in controller.blend_boundaries() if f >= first]
        rms = controller.transition_rms()[n_taken:]
        m = evaluate(graph.skeleton, rot, trans, graph.fps, rms, boundaries)
        rows.append(
            {
                "command": command,
                "jitter": jitter(graph, rot, trans),
                "velocity_jump_boundary": m.velocity_jump_boundary,
                "chest_heading_error_deg": chest_heading_error(graph, rot, trans),
            }
        )
    return {
        "jitter": float(np.mean([r["jitter"] for r in rows])),
        "velocity_jump_boundary": float(np.mean([r["velocity_jump_boundary"] for r in rows])),
        "chest_heading_error_deg": float(np.mean([r["chest_heading_error_deg"] for r in rows])),
        "rows": rows,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--graph", type=Path, default=None)
    parser.add_argument("--seconds", type=float, default=8.0)
    args = parser.parse_args()
    graph = sample_graph(args.graph)
    source = float(
        np.mean([chest_heading_error(graph, c.rotations, c.translations) for c in graph.clips if ClipRhythm(c).period])
    )
    result = {name: measure(graph, settings, args.seconds) for name, settings in VARIANTS.items()}
    result["source_clips_chest_heading_error_deg"] = source
    print(json.dumps(result, indent=1))
    print()
    print(f"{'variant':>8} {'jitter cm/s2':>13} {'vel jump':>9} {'chest-heading deg':>18}")
    for name in VARIANTS:
        r = result[name]
        jump, chest = r["velocity_jump_boundary"], r["chest_heading_error_deg"]
        print(f"{name:>8} {r['jitter']:>13.1f} {jump:>9.1f} {chest:>18.2f}")
    print(f"source locomotion clips: chest-heading {source:.2f} deg")


if __name__ == "__main__":
    main()
