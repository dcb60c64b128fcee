"""A library nobody prepared: 24 clips of ../shared's Bandai set (walks, runs and standing
gestures) copied into a folder, then `mlmg init` and `mlmg build` with no edits. Every layer keeps
at least 95 % of its clips, `WALK with Upper-Body BYE` really waves while walking, and the same
clips at 120 fps keep the same clips with transitions at the same times."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from conftest import SHARED
from typer.testing import CliRunner

from mlmg.apps.cli import app
from mlmg.apps.synthesis import run_script
from mlmg.graph.compare import blend_times, share_matched
from mlmg.graph.store import load_graph
from mlmg.motion.bvh import load_bvhs, save_bvh
from mlmg.motion.resample import resample
from mlmg.script import parse_script

pytestmark = [
    pytest.mark.slow,
    pytest.mark.long,
    pytest.mark.skipif(not SHARED.is_dir(), reason="../shared/data/bandai-namco-1 is not here"),
]
runner = CliRunner()
STYLES = {
    "walk": ["normal", "happy", "tired", "proud", "old", "not-confident"],
    "run": ["normal", "happy", "tired", "angry"],
    "bye": ["normal", "happy", "sad", "old"],
    "byebye": ["normal", "childish", "feminine"],
    "guide": ["normal", "active", "angry"],
    "respond": ["normal"],
    "bow": ["normal"],
}
FILES = [f"dataset-1_{kind}_{style}_001.bvh" for kind, styles in STYLES.items() for style in styles]
FILES += ["dataset-1_call_normal_001.bvh", "dataset-1_call_normal_002.bvh"]


def init_and_build(folder, tmp) -> object:  # noqa: ANN001 - paths; returns the MultiLayerGraph
    config, graph = tmp / f"{folder.name}.toml", tmp / f"{folder.name}.mlmg"
    result = runner.invoke(app, ["init", str(folder), "-o", str(config)])
    assert result.exit_code == 0, result.output
    result = runner.invoke(app, ["build", str(config), "-o", str(graph)], env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    return load_graph(graph), result.output


@pytest.fixture(scope="module")
def library(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("library")
    folder = tmp / "clips"
    folder.mkdir()
    for name in FILES:
        shutil.copy(SHARED / name, folder)
    return folder, tmp, *init_and_build(folder, tmp)


def test_every_layer_keeps_95_percent_of_its_clips(library):
    _, _, graph, output = library
    assert len(graph.clips) == len(FILES) == 24
    for lg in graph.layers:
        kept = np.count_nonzero(lg.graph.after.coverage[lg.members] > 0)
        assert kept >= 0.95 * lg.members.size, lg.name
        assert f"{lg.name}: keeps {kept} of {lg.members.size} clips" in " ".join(output.split())
        assert lg.graph.transitions.rms.max() <= lg.connectivity.ceiling


def arm_points(graph, clip) -> np.ndarray:  # noqa: ANN001 - the graph and a Clip
    """The arm joints (the Left-Arm and Right-Arm layers) in the pelvis' frame, per frame."""
    joints = [j for lg in graph.layers if lg.name.endswith("-Arm") for j in lg.layer.joints]
    rot, pos = clip.global_transforms()
    pelvis = graph.skeleton.pelvis()
    rel = pos[:, joints] - pos[:, pelvis, None]
    return np.einsum("fba,fjb->fja", rot[:, pelvis], rel)


def nearest_frame_distance(points: np.ndarray, clips: list[np.ndarray]) -> float:
    """Mean over ``points``' frames of the RMS joint distance to the nearest frame of ``clips``."""
    library = np.concatenate(clips)
    d = np.sqrt(((points[:, None] - library[None]) ** 2).sum(-1).mean(-1))
    return float(d.min(axis=1).mean())


def test_walk_with_upper_body_bye_waves_while_walking(library):
    _, _, graph, _ = library
    result = run_script(graph, parse_script("WALK for 2 sec\nWALK with Upper-Body BYE for 8 sec"), seed=0)
    assert not result.problems
    upper = [e for e in result.events if e["layer"] == "Upper-Body" and e["event"] == "arrive"]
    body = [e for e in result.events if e["layer"] == "Full-Body" and e["event"] in ("start", "arrive")]
    assert upper and upper[0]["clip"].startswith("bye_") and all(e["clip"].startswith("walk_") for e in body)
    start = int(round(upper[0]["time"] * graph.fps))
    out = arm_points(graph, result.clip)[start : start + int(8 * graph.fps)]
    names = graph.clip_names
    waves = [arm_points(graph, graph.clips[c]) for c, n in enumerate(names) if n.startswith("bye_")]
    walks = [arm_points(graph, graph.clips[c]) for c, n in enumerate(names) if n.startswith("walk_")]
    to_wave, to_walk = nearest_frame_distance(out, waves), nearest_frame_distance(out, walks)
    assert to_wave < 0.5 * to_walk, (to_wave, to_walk)


def test_the_same_library_at_120_fps(library):
    folder, tmp, low, _ = library
    fast = tmp / "clips-120fps"
    fast.mkdir()
    files = sorted(folder.glob("*.bvh"))
    for f, clip in zip(files, load_bvhs(files), strict=True):
        save_bvh(resample(clip, 120.0), fast / f.name)
    high, _ = init_and_build(fast, tmp)
    assert round(high.fps) == 120 and high.window == 40
    for a, b in zip(low.layers, high.layers, strict=True):
        assert np.array_equal(a.graph.after.coverage > 0, b.graph.after.coverage > 0), a.name
        ta, tb = blend_times(low, a), blend_times(high, b)
        assert share_matched(ta, tb, 1 / 30 + 1e-6) >= 0.8, a.name
        assert share_matched(tb, ta, 1 / 30 + 1e-6) >= 0.8, a.name
