"""glTF in (motion/gltf_read.py): files mlmg writes read back to the BVH's world positions, and
documents made in code for what mlmg does not write: several animations, STEP and CUBICSPLINE,
nodes above the skeleton with a rotation and a scale, matrices, no skin. `mlmg init` and the
project loader take glTF clips; a folder of FBX is sent to `mlmg convert`."""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest
from conftest import SAMPLES
from gltf_docs import animate, chain, gltf_bytes, nodes_world, swing
from scipy.spatial.transform import Rotation
from test_gltf import SCALE, classic_clip, figure_height  # noqa: F401 - fixture
from typer.testing import CliRunner

from mlmg.apps.cli import app
from mlmg.errors import ConfigError, GLTFError
from mlmg.motion.bvh import load_bvh
from mlmg.motion.clip import Clip
from mlmg.motion.gltf import save_gltf
from mlmg.motion.gltf_read import load_gltf, parse_gltf
from mlmg.project.init import write_default_config
from mlmg.project.load import load_project


def _read_back_error(clip: Clip, path: Path) -> float:
    """Save ``clip`` to ``path`` (with the stick figure for .glb), read it, return the largest joint
    error over the figure's height."""
    save_gltf(clip, path, scale=SCALE, figure=path.suffix == ".glb")
    (back,) = load_gltf(path)
    assert back.name == clip.name and back.n_frames == clip.n_frames and back.fps == pytest.approx(clip.fps, rel=1e-4)
    assert back.skeleton.names == clip.skeleton.names and back.skeleton.up == "y"
    return float(np.abs(back.positions() - clip.positions() * SCALE).max()) / figure_height(clip, SCALE)


@pytest.mark.parametrize("suffix", [".glb", ".gltf"])
def test_a_hand_made_bvh_through_mlmgs_gltf_reads_back_to_its_world_positions(suffix, request, tmp_path):
    assert _read_back_error(request.getfixturevalue("classic_clip"), tmp_path / f"classic{suffix}") <= 1e-4


def test_every_sample_clip_through_mlmgs_glb_reads_back_to_its_world_positions(tmp_path):
    worst = max(_read_back_error(load_bvh(bvh), tmp_path / f"{bvh.stem}.glb") for bvh in sorted(SAMPLES.glob("*.bvh")))
    assert worst <= 1e-4, worst  # 1.7e-5 here: float32 positions metres from the origin


def test_each_animation_is_a_clip_named_after_it_at_the_rate_of_its_keys():
    doc, buf = chain()
    times, knee = swing(31)
    animate(doc, buf, "kick", [(1, "rotation", times, knee, "LINEAR")])
    animate(doc, buf, None, [(1, "rotation", np.arange(13) / 60, knee[:13], "LINEAR")])
    animate(doc, buf, "kick", [(1, "rotation", times, knee, "LINEAR")])
    kick, second, third = parse_gltf(gltf_bytes(doc, buf), "legs.gltf")
    assert third.name == "kick_2"  # clip names are unique
    assert (kick.name, kick.fps, kick.n_frames) == ("kick", 30.0, 31)
    assert (second.name, second.fps, second.n_frames) == ("legs_2", 60.0, 13)  # unnamed: the file's, numbered
    assert kick.skeleton is second.skeleton  # one file, one skeleton
    assert np.allclose(kick.rotations[:, 1], knee, atol=1e-6)


def test_step_holds_a_key_where_linear_goes_half_way():
    doc, buf = chain()
    times, knee = swing(7)
    lift = np.array([[0.0, 1.0, 0.0], [0.0, 1.2, 0.0]])
    for how in ("LINEAR", "STEP"):  # the hip's keys 0.2 s apart, the knee's set the rate
        animate(doc, buf, how, [(1, "rotation", times, knee, "LINEAR"), (0, "translation", [0.0, 0.2], lift, how)])
    linear, step = parse_gltf(gltf_bytes(doc, buf), "lift.gltf")
    assert linear.translations[3, 0, 1] == pytest.approx(1.1, abs=1e-6)
    assert step.translations[3, 0, 1] == pytest.approx(1.0, abs=1e-6)
    assert step.translations[6, 0, 1] == pytest.approx(1.2, abs=1e-6)


def test_cubicspline_takes_the_key_values():
    doc, buf = chain()
    times, knee = swing(10)
    tangents = np.full_like(knee, 7.0)  # nonsense tangents: only the values count
    animate(doc, buf, "spline", [(1, "rotation", times, np.stack([tangents, knee, tangents], 1).reshape(-1, 4),
                                  "CUBICSPLINE")])
    (clip,) = parse_gltf(gltf_bytes(doc, buf), "spline.gltf")
    assert np.allclose(clip.rotations[:, 1], knee, atol=1e-6)


def test_nodes_above_the_skeleton_with_a_turn_and_a_scale_are_folded_into_its_root():
    armature = {"translation": [2.0, 0.0, 1.0], "rotation": Rotation.from_euler("x", -90, degrees=True).as_quat()
                .tolist(), "scale": [0.01, 0.01, 0.01]}  # fmt: skip
    doc, buf = chain(above=armature)
    times, knee = swing(5)
    animate(doc, buf, "kick", [(1, "rotation", times, knee, "LINEAR")])
    (clip,) = parse_gltf(gltf_bytes(doc, buf), "armature.gltf")
    assert clip.skeleton.names == ("hip", "knee", "foot")
    for f in (0, 4):
        world = nodes_world(doc, {1: {"rotation": knee[f]}})
        assert np.allclose(clip.positions()[f], [world[0], world[1], world[2]], atol=1e-9)


def test_a_node_matrix_is_its_rotation_and_translation():
    doc, buf = chain()
    m = np.eye(4)
    m[:3, :3] = Rotation.from_euler("z", 30, degrees=True).as_matrix()
    m[:3, 3] = [0.1, -0.5, 0.0]
    doc["nodes"][1] = {"name": "knee", "matrix": m.T.reshape(-1).tolist(), "children": [2]}
    times, hip = swing(4)
    animate(doc, buf, "sway", [(0, "rotation", times, hip, "LINEAR")])
    (clip,) = parse_gltf(gltf_bytes(doc, buf), "matrix.gltf")
    world = nodes_world(doc)
    assert np.allclose(clip.positions()[0], [world[0], world[1], world[2]], atol=1e-9)


def test_without_a_skin_the_animated_tree_is_the_skeleton_less_its_meshes():
    doc, buf = chain(skin=False, mesh_leaf=True)
    times, knee = swing(4)
    animate(doc, buf, "kick", [(1, "rotation", times, knee, "LINEAR")])
    (clip,) = parse_gltf(gltf_bytes(doc, buf), "noskin.gltf")
    assert clip.skeleton.names == ("hip", "knee", "foot")


def test_a_scale_that_is_not_uniform_is_refused_naming_the_node():
    doc, buf = chain()
    doc["nodes"][1]["scale"] = [1.0, 2.0, 1.0]
    animate(doc, buf, "kick", [(1, "rotation", *swing(4), "LINEAR")])
    with pytest.raises(GLTFError, match=r"squash\.gltf: node 1 \('knee'\) has the non-uniform scale \[1\.0, 2\.0, "):
        parse_gltf(gltf_bytes(doc, buf), "squash.gltf")


@pytest.fixture
def legs_folder(tmp_path):
    """A folder with one glTF file of two 1 s animations of the chain."""
    doc, buf = chain()
    times, knee = swing(31)
    animate(doc, buf, "kick_left", [(1, "rotation", times, knee, "LINEAR")])
    animate(doc, buf, "kick_right", [(1, "rotation", times, knee[::-1], "LINEAR")])
    (tmp_path / "clips").mkdir()
    (tmp_path / "clips" / "legs.gltf").write_bytes(gltf_bytes(doc, buf))
    return tmp_path


def test_init_writes_one_clip_per_animation_and_the_project_loads_them(legs_folder):
    ((path, config, _),) = write_default_config(legs_folder / "clips", legs_folder / "project.toml")
    written = tomllib.loads(path.read_text())
    assert written["up"] == "y"
    assert [(c["file"], c["animation"], c["name"]) for c in written["clips"]] == [
        ("legs.gltf", "kick_left", "left"), ("legs.gltf", "kick_right", "right")]
    project = load_project(path)
    assert [c.name for c in project.clips] == ["left", "right"]
    assert np.allclose(project.clips[1].rotations[0, 1], swing(31)[1][-1], atol=1e-6)


def test_a_file_of_several_animations_needs_the_config_to_name_one(legs_folder):
    ((path, _, _),) = write_default_config(legs_folder / "clips", legs_folder / "project.toml")
    text = path.read_text()
    path.write_text(text.replace('animation = "kick_left"\n', "", 1))
    with pytest.raises(ConfigError, match=r"clips\[0\]: legs\.gltf holds 2 animations \('kick_left', 'kick_right'\); "
                       "say which with animation = NAME"):
        load_project(path)
    path.write_text(text.replace('animation = "kick_left"', 'animation = "kick_lft"', 1))
    with pytest.raises(ConfigError, match=r"legs\.gltf has no animation named 'kick_lft'.*kick_left"):
        load_project(path)


def test_init_on_a_folder_of_fbx_says_to_run_convert(tmp_path):
    (tmp_path / "walk.fbx").write_bytes(b"Kaydara FBX Binary")
    result = CliRunner().invoke(app, ["init", str(tmp_path), "-o", str(tmp_path / "p.toml")])
    assert result.exit_code == 2
    assert f"mlmg convert {tmp_path}/*.fbx -o FOLDER" in " ".join(result.output.split())


def test_info_lists_a_gltf_files_animations(legs_folder):
    result = CliRunner().invoke(app, ["info", str(legs_folder / "clips" / "legs.gltf")])
    assert result.exit_code == 0, result.output
    assert "2 animations (each a clip): kick_left (31 frames at 30 fps), kick_right (31 frames at 30 fps)" in " ".join(
        result.output.split())


def test_init_names_the_fbx_files_it_leaves_out_beside_clips_it_reads(legs_folder):
    (legs_folder / "clips" / "walk.fbx").write_bytes(b"Kaydara FBX Binary")
    result = CliRunner().invoke(app, ["init", str(legs_folder / "clips"), "-o", str(legs_folder / "p.toml")])
    assert result.exit_code == 0, result.output
    assert "left out what mlmg does not read (walk.fbx): `mlmg convert` turns it into BVH" in " ".join(
        result.output.split())
