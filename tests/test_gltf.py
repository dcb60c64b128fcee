"""glTF 2.0 export: the container is well formed, `mlmg run -o x.glb` writes it, and Blender's
glTF importer (where Blender is installed) puts every joint where our forward kinematics does.
three.js's GLTFLoader checks the same in test_gltf_browser.py."""

from __future__ import annotations

import base64
import json
import shutil
import struct
import subprocess

import numpy as np
import pytest
from test_bvh import classic_text, classic_values
from test_wheel import clean_env
from typer.testing import CliRunner

from mlmg.apps.cli import app
from mlmg.apps.synthesis import RunResult, run_script
from mlmg.errors import MlmgError
from mlmg.motion.bvh import parse_bvh
from mlmg.motion.clip import Clip
from mlmg.motion.gltf import GLB_BIN, GLB_JSON, GLB_MAGIC, gltf_document, save_gltf
from mlmg.script import parse_script

SCALE = 0.01  # the Bandai clips are in centimetres; glTF means metres
SCRIPT = "WALK for 2 sec\nWALK with Upper-Body TALK for 2 sec\nIDLE for 1 sec\n"
BLENDER = shutil.which("blender")


@pytest.fixture(scope="module")
def synthesized(sample_graph) -> RunResult:
    """A short layered run: root motion, transitions and a part on its own graph."""
    return run_script(sample_graph, parse_script(SCRIPT), seed=0)


@pytest.fixture(scope="module")
def classic_clip() -> Clip:
    """The hand-made BVH of test_bvh: mixed Euler orders, position channels on inner joints, end sites."""
    return parse_bvh(classic_text(classic_values()).encode(), "classic.bvh")


def read_glb(data: bytes) -> tuple[dict, bytes]:
    magic, version, total = struct.unpack_from("<III", data)
    assert (magic, version, total) == (GLB_MAGIC, 2, len(data))
    json_len, json_type = struct.unpack_from("<II", data, 12)
    bin_len, bin_type = struct.unpack_from("<II", data, 20 + json_len)
    assert (json_type, bin_type) == (GLB_JSON, GLB_BIN) and json_len % 4 == 0 and bin_len % 4 == 0
    assert 28 + json_len + bin_len == total
    return json.loads(data[20 : 20 + json_len]), data[28 + json_len :]


def figure_height(clip: Clip, scale: float) -> float:
    """The figure's largest extent in the rest pose (what 1e-4 of the height is measured against)."""
    return float(np.ptp(clip.skeleton.rest_positions(), axis=0).max()) * scale


def test_glb_and_gltf_hold_the_same_document(walk_clip, tmp_path):
    save_gltf(walk_clip, tmp_path / "walk.glb", scale=SCALE)
    save_gltf(walk_clip, tmp_path / "walk.gltf", scale=SCALE)
    doc, data = read_glb((tmp_path / "walk.glb").read_bytes())
    text = json.loads((tmp_path / "walk.gltf").read_text())
    uri = text["buffers"][0].pop("uri")
    assert text == doc
    assert base64.b64decode(uri.split(",", 1)[1]) == data[: doc["buffers"][0]["byteLength"]]
    assert [n["name"] for n in doc["nodes"][: walk_clip.skeleton.n_joints]] == list(walk_clip.skeleton.names)
    (anim,) = doc["animations"]
    times = doc["accessors"][anim["samplers"][0]["input"]]
    assert times["count"] == walk_clip.n_frames
    assert times["max"][0] == pytest.approx((walk_clip.n_frames - 1) / walk_clip.fps, rel=1e-6)
    rotated = {c["target"]["node"] for c in anim["channels"] if c["target"]["path"] == "rotation"}
    assert rotated == set(range(walk_clip.skeleton.n_joints))
    assert doc["skins"][0]["joints"] == list(range(walk_clip.skeleton.n_joints))


def test_without_the_figure_there_is_no_mesh(walk_clip):
    doc, _ = gltf_document(walk_clip, figure=False)
    assert "meshes" not in doc and "skins" not in doc and len(doc["nodes"]) == walk_clip.skeleton.n_joints


def test_quaternions_keep_one_hemisphere_from_frame_to_frame(walk_clip):
    flipped = Clip(walk_clip.skeleton, walk_clip.rotations.copy(), walk_clip.translations, walk_clip.fps)
    flipped.rotations[1::2] *= -1  # the same rotations with every other sign flipped
    doc, data = gltf_document(flipped, figure=False)
    sampler = doc["animations"][0]["samplers"][0]  # joint 0's rotation
    view = doc["bufferViews"][doc["accessors"][sampler["output"]]["bufferView"]]
    q = np.frombuffer(data, "<f4", view["byteLength"] // 4, view["byteOffset"]).reshape(-1, 4)
    assert np.all(np.einsum("fc,fc->f", q[1:], q[:-1]) >= 0)


def test_run_writes_glb_from_the_command_line(sample_graph_path, tmp_path):
    out = tmp_path / "walk.glb"
    result = CliRunner().invoke(app, ["run", str(sample_graph_path), "-c", "WALK for 1 sec", "-o", str(out),
                                      "--scale", "0.01"])
    assert result.exit_code == 0, result.output
    doc, _ = read_glb(out.read_bytes())
    assert doc["animations"][0]["name"] == "synthesized" and out.with_suffix(".events.json").is_file()
    hips = doc["nodes"][1]["translation"]
    assert 0.5 < hips[1] < 1.5  # metres: the hips of a person, not of a giant


def test_a_name_that_is_not_gltf_is_refused(walk_clip, tmp_path):
    with pytest.raises(MlmgError, match=r"walk\.obj: a glTF file ends in \.glb or \.gltf"):
        save_gltf(walk_clip, tmp_path / "walk.obj")


BLENDER_SCRIPT = r"""
import json, sys
sys.path.append("/usr/lib/python3/dist-packages")  # Debian's numpy, which the importer needs
import bpy

glb, fps, frames, out = sys.argv[sys.argv.index("--") + 1:]
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.context.scene.render.fps, bpy.context.scene.render.fps_base = int(fps), 1.0
# Debian's Blender 3.4 guesses smooth faces with np.bool, gone from its numpy 1.24: say FLAT
bpy.ops.import_scene.gltf(filepath=glb, import_shading="FLAT")
arm = next(o for o in bpy.context.scene.objects if o.type == "ARMATURE")
result = {}
for f in json.loads(frames):
    bpy.context.scene.frame_set(f)
    bpy.context.view_layer.update()
    result[f] = {b.name: list(arm.matrix_world @ b.head) for b in arm.pose.bones}
json.dump(result, open(out, "w"))
"""


@pytest.mark.skipif(BLENDER is None, reason="needs Blender with its glTF importer (apt-get install blender)")
@pytest.mark.parametrize("which", ["synthesized", "classic"])
def test_blender_puts_every_joint_where_our_fk_does(which, request, tmp_path):
    clip = request.getfixturevalue("synthesized").clip if which == "synthesized" else request.getfixturevalue(
        "classic_clip")
    path = tmp_path / "clip.glb"
    save_gltf(clip, path, scale=SCALE)
    frames = sorted({0, clip.n_frames // 3, 2 * clip.n_frames // 3, clip.n_frames - 1})
    script = tmp_path / "import.py"
    script.write_text(BLENDER_SCRIPT)
    out = tmp_path / "joints.json"
    proc = subprocess.run(
        [BLENDER, "-b", "--factory-startup", "--python-exit-code", "1", "--python", script, "--",
         path, str(round(clip.fps)), json.dumps(frames), out],
        capture_output=True, text=True, env=clean_env(), timeout=300,
    )
    assert proc.returncode == 0 and out.is_file(), proc.stdout[-3000:] + proc.stderr[-3000:]
    joints = json.loads(out.read_text())
    ours = clip.positions() * SCALE
    names = clip.skeleton.names
    worst = 0.0
    for f in frames:
        blender = np.array([joints[str(f)][name] for name in names])
        gltf_axes = blender[:, [0, 2, 1]] * [1, 1, -1]  # Blender is Z-up: (x, y, z) = (x, z, -y)
        worst = max(worst, float(np.abs(gltf_axes - ours[f]).max()))
    assert worst <= 1e-4 * figure_height(clip, SCALE), worst / figure_height(clip, SCALE)
