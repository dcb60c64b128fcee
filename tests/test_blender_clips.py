"""Clips from Blender: the sample's clips exported by Blender's glTF exporter read back to the
BVH's world positions, and a folder of them (or of mlmg's own GLB files, which needs no Blender)
builds and plays like its BVH twin; `mlmg convert` turns an FBX that Blender writes back into the
same poses. Blender runs in the background (apt's blender, its glTF and FBX add-ons); without it
those tests skip, saying so. The convert errors need no Blender."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from conftest import SAMPLES
from test_gltf import BLENDER, SCALE, figure_height
from test_wheel import clean_env
from typer.testing import CliRunner

from mlmg.apps.cli import app
from mlmg.apps.synthesis import run_script
from mlmg.construct.layers import build_multilayer
from mlmg.motion.axes import detect_up, to_y_up
from mlmg.motion.bvh import load_bvh
from mlmg.motion.clip import Clip
from mlmg.motion.gltf import save_gltf
from mlmg.motion.gltf_read import load_gltf
from mlmg.project.init import write_default_config
from mlmg.project.load import load_project
from mlmg.script import parse_script

needs_blender = pytest.mark.skipif(BLENDER is None, reason="needs Blender with its glTF and FBX add-ons "
                                   "(apt-get install blender)")  # fmt: skip
pytestmark = pytest.mark.long  # two builds and Blender's runs (2 min here): runs first under pytest-xdist
SCRIPT = "WALK for 2 sec\nRUN for 2 sec\nWALK with Upper-Body BYE for 2 sec\n"  # tags mlmg init gives the sample

# Import each glTF mlmg wrote (30 fps, its frames as Blender's), export it as GLB or FBX (for
# "takes": FBX of two takes, the clip as "walk" and a copy as "walk_again")
EXPORT = r"""
import sys
sys.path.append("/usr/lib/python3/dist-packages")  # Debian's numpy, which the glTF add-on needs
import bpy

kind, out, *files = sys.argv[sys.argv.index("--") + 1:]
for path in files:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = 30, 1.0
    bpy.ops.import_scene.gltf(filepath=path, import_shading="FLAT")
    arm = next(o for o in scene.objects if o.type == "ARMATURE")
    if kind == "takes":
        arm.animation_data.action.name = "walk"
        arm.animation_data.action.copy().name = "walk_again"
    # glTF's float32 times land a hair off Blender's frames (137/30 s is frame 136.9999), and its
    # exporter truncates the last: put every key on its frame
    for action in bpy.data.actions:
        action.use_fake_user = True  # a copy no object plays is kept for the export
        for curve in action.fcurves:
            for key in curve.keyframe_points:
                key.co.x = round(key.co.x)
    scene.frame_start, scene.frame_end = (int(round(f)) for f in arm.animation_data.action.frame_range)
    name = path.rsplit("/", 1)[-1].rsplit(".", 1)[0]
    if kind == "glb":
        bpy.ops.export_scene.gltf(filepath=f"{out}/{name}.glb", export_format="GLB")
    else:  # every frame's key as it is: no curve simplification
        bpy.ops.export_scene.fbx(filepath=f"{out}/{name}.fbx", add_leaf_bones=False, bake_anim=True,
                                 bake_anim_use_all_actions=kind == "takes", bake_anim_use_nla_strips=False,
                                 bake_anim_simplify_factor=0.0)
"""


def blender_export(kind: str, sources: list[Path], out: Path) -> list[Path]:
    """The files Blender's exporter writes from ``sources`` (mlmg's glTF files), one process for all."""
    script = out / "export.py"
    script.write_text(EXPORT)
    proc = subprocess.run(
        [BLENDER, "-b", "--factory-startup", "--python-exit-code", "1", "--python", str(script), "--", kind,
         str(out), *map(str, sources)], capture_output=True, text=True, env=clean_env(), timeout=600,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return [out / f"{s.stem}.{'glb' if kind == 'glb' else 'fbx'}" for s in sources]


@pytest.fixture(scope="module")
def sample_bvhs() -> list[Path]:
    return sorted(SAMPLES.glob("*.bvh"))


@pytest.fixture(scope="module")
def mlmg_glbs(tmp_path_factory, sample_bvhs) -> list[Path]:
    """Every sample clip as the GLB mlmg writes."""
    ours = tmp_path_factory.mktemp("mlmg-glb")
    for bvh in sample_bvhs:
        save_gltf(load_bvh(bvh), ours / f"{bvh.stem}.glb", scale=SCALE)
    return sorted(ours.glob("*.glb"))


@pytest.fixture(scope="module")
def blender_glbs(tmp_path_factory, mlmg_glbs) -> list[Path]:
    """Every sample clip through mlmg's GLB, Blender's importer and Blender's GLB exporter."""
    return blender_export("glb", mlmg_glbs, tmp_path_factory.mktemp("blender-glb"))


@needs_blender
def test_blenders_glb_reads_back_to_the_bvh_world_positions(blender_glbs, sample_bvhs):
    worst = 0.0
    for bvh, glb in zip(sample_bvhs, blender_glbs, strict=True):
        clip = load_bvh(bvh)
        (back,) = load_gltf(glb)
        assert back.n_frames == clip.n_frames and back.fps == 30.0, (glb.name, back.n_frames, back.fps)
        index = [back.skeleton.index(name) for name in clip.skeleton.names]
        err = np.abs(back.positions()[:, index] - clip.positions() * SCALE).max()
        worst = max(worst, err / figure_height(clip, SCALE))
    assert worst <= 1e-4, worst


def _built(folder: Path, tmp: Path):
    ((config, _, _),) = write_default_config(folder, tmp / f"{folder.name}.toml")
    return build_multilayer(load_project(config))


@pytest.fixture(scope="module")
def bvh_twin(tmp_path_factory, sample_bvhs):
    """The graph `mlmg init` and the build make of the sample's BVH files."""
    twin = tmp_path_factory.mktemp("bvh")
    for bvh in sample_bvhs:
        shutil.copy(bvh, twin)
    return _built(twin, tmp_path_factory.mktemp("bvh-config"))


@pytest.mark.parametrize("writer", ["mlmg", pytest.param("blender", marks=needs_blender)])
def test_a_folder_of_glbs_builds_and_plays_like_its_bvh_twin(writer, bvh_twin, request, tmp_path):
    glbs = request.getfixturevalue(f"{writer}_glbs")
    bvh_graph, glb_graph = bvh_twin, _built(glbs[0].parent, tmp_path)
    assert [c.name for c in glb_graph.clips] == [c.name for c in bvh_graph.clips]
    assert [c.n_frames for c in glb_graph.clips] == [c.n_frames for c in bvh_graph.clips]
    assert [(la.layer.name, la.layer.root) for la in glb_graph.layers] == [
        (la.layer.name, la.layer.root) for la in bvh_graph.layers]
    for ours, twins in zip(glb_graph.layers, bvh_graph.layers, strict=True):
        a, b = ours.graph.after, twins.graph.after
        assert abs(a.transition_edges - b.transition_edges) <= 0.02 * b.transition_edges, (ours.name, a, b)
        assert abs(a.nodes - b.nodes) <= 0.02 * b.nodes, (ours.name, a, b)
    script = parse_script(SCRIPT)
    glb_run, bvh_run = run_script(glb_graph, script, seed=0), run_script(bvh_graph, script, seed=0)
    played = [[(e["layer"], e["clip"]) for e in run.events if e["event"] == "arrive"] for run in (glb_run, bvh_run)]
    assert played[0] == played[1] and played[0]  # the same clips arrive in the same order
    assert abs(glb_run.clip.n_frames - bvh_run.clip.n_frames) <= 0.02 * bvh_run.clip.n_frames  # Blender's: 274, 276


def _pose_error(clip: Clip, bvh: Path) -> float:
    """The largest joint error of a BVH Blender wrote against ``clip``, over the figure's height."""
    back = load_bvh(bvh)
    back = to_y_up(back, detect_up([back]))  # Blender's BVH is its world's, +Z up
    assert back.n_frames == clip.n_frames
    index = [back.skeleton.index(name) for name in clip.skeleton.names]
    return float(np.abs(back.positions()[:, index] - clip.positions() * SCALE).max()) / figure_height(clip, SCALE)


@needs_blender
@pytest.mark.parametrize("takes", [False, True])
def test_convert_turns_an_fbx_blender_writes_back_into_the_clips_poses(takes, tmp_path, sample_bvhs):
    clip = load_bvh(sample_bvhs[-1])
    save_gltf(clip, tmp_path / f"{clip.name}.glb", scale=SCALE)
    (fbx,) = blender_export("takes" if takes else "fbx", [tmp_path / f"{clip.name}.glb"], tmp_path)
    result = CliRunner().invoke(app, ["convert", str(fbx), "-o", str(tmp_path / "out")])
    assert result.exit_code == 0, result.output
    names = [f"{clip.name}_walk.bvh", f"{clip.name}_walk_again.bvh"] if takes else [f"{clip.name}.bvh"]
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == names  # one BVH per take
    for name in names:
        assert _pose_error(clip, tmp_path / "out" / name) <= 1e-4


def test_convert_without_blender_says_how_to_install_it(tmp_path, monkeypatch):
    (tmp_path / "walk.fbx").write_bytes(b"Kaydara FBX Binary")
    monkeypatch.setenv("PATH", str(tmp_path))  # no blender on it
    monkeypatch.delenv("MLMG_BLENDER", raising=False)
    result = CliRunner().invoke(app, ["convert", str(tmp_path / "walk.fbx"), "-o", str(tmp_path / "out")])
    assert result.exit_code == 2
    assert "Blender is not installed (no blender on the PATH); mlmg convert runs Blender to read these files: " \
           "apt-get install blender" in " ".join(result.output.split())
    assert not (tmp_path / "out").exists()


def test_convert_refuses_a_file_blender_does_not_import(tmp_path):
    (tmp_path / "walk.txt").write_text("walk")
    result = CliRunner().invoke(app, ["convert", str(tmp_path / "walk.txt"), "-o", str(tmp_path / "out")])
    assert result.exit_code == 2
    assert "walk.txt: mlmg convert reads .fbx, .glb, .gltf, .dae" in " ".join(result.output.split())



@needs_blender
def test_convert_names_a_file_blenders_importer_refuses_and_writes_nothing(tmp_path):
    (tmp_path / "walk.fbx").write_text("; FBX 7.4.0 project file\n")  # ASCII FBX: Blender reads binary only
    result = CliRunner().invoke(app, ["convert", str(tmp_path / "walk.fbx"), "-o", str(tmp_path / "out")])
    assert result.exit_code == 2
    assert f"{tmp_path}/walk.fbx: Blender could not convert it: Blender's importer failed: Error: ASCII FBX files " \
           "are not supported" in " ".join(result.output.split())
    assert not (tmp_path / "out").exists()
