"""A game engine's rig (Unreal's mannequin in shape: twist joints, fingers, IK helpers beside the
figure, mlmg.testing.game_rig) made from the sample's clips: mlmg finds the same body in it as in
Bandai's 22 joints, weighs it the same way and writes it back as it moves."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import SAMPLES

import mlmg
from mlmg.construct.layers import build_multilayer
from mlmg.motion.bvh import load_bvh, save_bvh
from mlmg.motion.feet import detect_contacts, find_legs
from mlmg.motion.skeleton import forward_kinematics, guess_layers
from mlmg.project import load_project
from mlmg.project.init import write_default_config
from mlmg.testing.game_rig import (
    FINGERS,
    game_rig,
    hips_root,
    mixamo_names,
    unreal_names,
    with_fingers,
    with_ik_helpers,
    with_root_motion,
)

CLIPS = ("walk_normal", "run_happy", "bye_normal", "guide_normal", "bow_normal", "walk_tired")


def _sample(kind: str) -> mlmg.Clip:
    return mlmg.load_bvh(SAMPLES / f"dataset-1_{kind}_001.bvh")


@pytest.fixture(scope="module")
def walk_rig() -> tuple[mlmg.Clip, mlmg.Clip]:
    clip = _sample("walk_normal")
    return clip, game_rig(clip)


def test_the_rig_keeps_the_original_joints_moving_as_they_did(walk_rig):
    """The premise of every other test here: the rig adds joints and moves none."""
    clip, rig = walk_rig
    _, before = forward_kinematics(clip.skeleton, clip.rotations, clip.translations)
    _, after = forward_kinematics(rig.skeleton, rig.rotations, rig.translations)
    assert rig.skeleton.n_joints == 67
    np.testing.assert_allclose(after[:, : clip.skeleton.n_joints], before, atol=1e-9)


def test_helpers_beside_the_figure_do_not_move_the_pelvis_layers_or_legs(walk_rig):
    """IK chains hanging from the root put end joints outside the figure: the common ancestor of
    all end joints is then the root. The pelvis, the four layers and the legs are those of the
    same clip on Bandai's skeleton."""
    clip, rig = walk_rig
    sk = rig.skeleton
    _, pose = forward_kinematics(sk, rig.rotations[:1], rig.translations[:1])
    assert sk.names[sk.pelvis()] == "pelvis"
    assert [sk.names[j] for j in sk.pelvis_chain] == ["root", "pelvis"]
    assert guess_layers(sk, pose[0]) == [
        ("Full-Body", "root"), ("Upper-Body", "spine_01"), ("Left-Arm", "clavicle_l"), ("Right-Arm", "clavicle_r"),
    ]  # fmt: skip
    legs = {(sk.names[g.hip], sk.names[g.knee], sk.names[g.ankle], sk.names[g.toe]) for g in find_legs(sk)}
    assert legs == {("thigh_l", "calf_l", "foot_l", "ball_l"), ("thigh_r", "calf_r", "foot_r", "ball_r")}
    _, positions = forward_kinematics(sk, rig.rotations, rig.translations)
    _, original = forward_kinematics(clip.skeleton, clip.rotations, clip.translations)
    ours = detect_contacts(positions, sk, find_legs(sk), rig.fps)
    theirs = detect_contacts(original, clip.skeleton, find_legs(clip.skeleton), clip.fps)
    np.testing.assert_array_equal(ours, theirs)


def test_helpers_weigh_nothing_and_a_hands_fingers_weigh_one_joint(walk_rig):
    clip, rig = walk_rig
    sk = rig.skeleton
    weights = dict(zip(sk.names, sk.figure_weights, strict=True))
    assert np.array_equal(clip.skeleton.figure_weights, np.ones(clip.skeleton.n_joints))
    assert all(weights[n] == 0.0 for n in sk.names if n.startswith("ik_"))
    for side in "lr":
        fingers = [weights[f"{finger}_0{k}_{side}"] for finger in FINGERS for k in (1, 2, 3)]
        assert len(fingers) == 15 and sum(fingers) == pytest.approx(1.0)
        assert weights[f"hand_{side}"] == weights[f"lowerarm_twist_01_{side}"] == 1.0


def test_fingers_share_a_weight_whether_or_not_a_root_stands_on_the_floor(walk_rig):
    """Mixamo's rigs have the Hips as root: no static root joint on the floor 94 cm below, which a
    scale read from the root would count (its first cluster rule missed Mixamo's fingers, and the
    whole body kept 28 of 29 clips of the mix)."""
    clip, _ = walk_rig
    mixamo = mixamo_names(with_fingers(unreal_names(hips_root(clip)))).skeleton
    assert mixamo.names[0] == "mixamorig:Hips" and mixamo.pelvis() == 0
    weights = dict(zip(mixamo.names, mixamo.figure_weights, strict=True))
    for side in ("Left", "Right"):
        fingers = [w for n, w in weights.items() if n.startswith(f"mixamorig:{side}Hand") and n[-1].isdigit()]
        assert len(fingers) == 15 and sum(fingers) == pytest.approx(1.0)
    assert sum(weights.values()) == pytest.approx(clip.skeleton.n_joints - 1 + 2)  # Bandai's less its root


def test_a_skeleton_listed_out_of_depth_first_order_is_written_as_it_moves(walk_rig, tmp_path):
    """The rig appends fingers after the legs, so its joints are not in the depth-first order a
    BVH file lists them in; the writer used to put the channel columns in the rig's order under a
    depth-first hierarchy, and the file read back moved its joints up to 2.5 m off."""
    _, rig = walk_rig
    assert rig.skeleton.depth_first() != list(range(rig.skeleton.n_joints))
    save_bvh(rig, tmp_path / "rig.bvh")
    back = load_bvh(tmp_path / "rig.bvh")
    assert back.skeleton.depth_first() == list(range(back.skeleton.n_joints))
    order = [back.skeleton.names.index(n) for n in rig.skeleton.names]
    _, written = forward_kinematics(back.skeleton, back.rotations, back.translations)
    _, made = forward_kinematics(rig.skeleton, rig.rotations, rig.translations)
    np.testing.assert_allclose(written[:, order], made, atol=1e-6)


def _built(steps, folder: Path):  # noqa: ANN001, ANN202
    """The sample's CLIPS turned by ``steps``, made into a graph as a user would (init, build)."""
    folder.mkdir()
    for kind in CLIPS:
        clip = _sample(kind)
        for step in steps:
            clip = step(clip)
        save_bvh(clip, folder / f"{kind}.bvh")
    config = folder.with_suffix(".toml")
    write_default_config(folder, config)
    return build_multilayer(load_project(config))


@pytest.fixture(scope="module")
def graphs(tmp_path_factory) -> dict:
    """The graphs of the same clips on the plain skeleton (Unreal's names) and with each rig part."""
    root = tmp_path_factory.mktemp("rigs")
    made = {"plain": [unreal_names], "helped": [unreal_names, with_ik_helpers], "rig": [game_rig],
            "root-motion": [unreal_names, with_root_motion]}  # fmt: skip
    return {name: _built(steps, root / name) for name, steps in made.items()}


def test_a_folder_of_rig_clips_builds_like_the_plain_skeleton(graphs):
    """`mlmg init` and a build, no edits: IK helpers that repeat the feet and hands change no
    transition of any layer, and the whole rig keeps every clip in every layer."""
    plain, helped = graphs["plain"], graphs["helped"]
    for a, b in zip(plain.layers, helped.layers, strict=True):
        assert (a.name, a.threshold) == (b.name, pytest.approx(b.threshold))
        for field in ("node_clip", "node_frame"):
            np.testing.assert_array_equal(getattr(a.graph, field), getattr(b.graph, field))
    rig = graphs["rig"]
    assert [layer.name for layer in rig.layers] == ["Full-Body", "Upper-Body", "Left-Arm", "Right-Arm"]
    for layer in rig.layers:
        kept = np.unique(layer.graph.node_clip)
        assert len(kept) == len(CLIPS), f"{layer.name} keeps {len(kept)} of {len(CLIPS)} clips"


def _played(graph, seconds: float = 30.0) -> tuple[np.ndarray, np.ndarray]:
    """World positions of whole-body requests through every clip (feet unlocked), and whether
    each frame's alignment moves it."""
    from mlmg.runtime.controller import Controller, Settings

    controller = Controller(graph, start="walk_normal", seed=1, settings=Settings(foot_lock=False))
    poses, aligned = [], []
    for f in range(int(seconds * graph.fps)):
        if f % 150 == 0:
            controller.request("Full-Body", list(CLIPS)[f // 150 % len(CLIPS)])
        poses.append(controller.step())
        aligned.append(any(abs(a) > 1.0 for a in controller.state.tracks[graph.root_layer].align[1:]))
    _, world = forward_kinematics(graph.skeleton, np.stack([r for r, _ in poses]), np.stack([t for _, t in poses]))
    return world, np.array(aligned)


def test_a_root_that_carries_the_motion_goes_with_the_figure(graphs):
    """Engines export root motion on the root joint (the pelvis' ground track) where Bandai's root
    stands still. The build does not care; at run time the root was left on each source clip's
    track, 14 m from the figure; it is now aligned with it, and blends with it."""
    plain, graph = graphs["plain"], graphs["root-motion"]
    assert [layer.threshold for layer in graph.layers] == pytest.approx([layer.threshold for layer in plain.layers])
    world, aligned = _played(graph)
    assert aligned.sum() > 300
    pelvis = graph.skeleton.pelvis()
    ground_gap = np.linalg.norm((world[:, 0] - world[:, pelvis])[:, [0, 2]], axis=1)
    assert ground_gap.max() < 1e-6 and np.abs(world[:, 0, 1]).max() < 1e-6


def test_helpers_stay_on_their_joints_through_transitions_layers_and_locked_feet(graphs):
    """The IK helpers hang from the root, beside the pelvis an alignment moves: they were left where
    each source clip had its feet and hands, 17 m off after a few transitions. They move with the
    figure now (MultiLayerGraph.aligned_joints), and each copy is put on its joint in every pose
    composed (MultiLayerGraph.helper_targets): inside blends, with the feet locked, and with the
    upper body in another motion. The fast path plays the reference frame for frame."""
    from mlmg.runtime.controller import Controller, Mode
    from mlmg.runtime.controller.reference import ReferenceController
    from mlmg.script.runner import ScriptRunner

    graph = graphs["rig"]
    names = graph.skeleton.names
    pairs = [(names.index(h), names.index(j)) for h, j in
             (("ik_foot_l", "foot_l"), ("ik_foot_r", "foot_r"), ("ik_hand_r", "hand_r"), ("ik_hand_l", "hand_l"),
              ("ik_hand_gun", "hand_r"))]  # fmt: skip
    assert sorted(graph.helper_targets) == sorted(pairs)
    script = ["WALK with Upper-Body BYE", "RUN", "BOW with Upper-Body GUIDE", "WALK"]
    played = []
    for kind in (Controller, ReferenceController):
        runner = ScriptRunner(kind(graph, start="walk_normal", seed=1), record=False)
        poses, layered = [], 0
        for f in range(600):
            if f % 150 == 0:
                runner.submit(script[f // 150])
            poses.append(runner.step())
            layered += runner.controller.state.tracks[1].mode is not Mode.FOLLOW
        played.append((np.stack([r for r, _ in poses]), np.stack([t for _, t in poses]), layered))
    (rot, trans, layered), (ref_rot, ref_trans, _) = played
    np.testing.assert_allclose(rot, ref_rot, atol=1e-9)
    np.testing.assert_allclose(trans, ref_trans, atol=1e-9)
    assert layered > 100  # the upper body played its own motion
    _, world = forward_kinematics(graph.skeleton, rot, trans)
    for helper, joint in pairs:
        gap = np.linalg.norm(world[:, helper] - world[:, joint], axis=1)
        assert gap.max() < 1e-6, f"{names[helper]} is {gap.max():.1f} from {names[joint]}"


def test_copies_are_found_in_a_resampled_rig_and_not_in_bandais(walk_rig):
    """A library resampled to the project's rate interpolates a helper and its joint along different
    chains (1.3 cm apart for a hand at 60 fps); the copies are still found. Bandai's rig has none."""
    from mlmg.motion.helpers import helper_targets
    from mlmg.motion.resample import resample

    clip, rig = walk_rig
    names = rig.skeleton.names
    for fps in (30.0, 60.0, 24.0):
        made = resample(rig, fps) if fps != 30.0 else rig
        found = helper_targets(made.skeleton, [made.rotations], [made.translations])
        assert sorted((names[h], names[j]) for h, j in found) == [
            ("ik_foot_l", "foot_l"), ("ik_foot_r", "foot_r"), ("ik_hand_gun", "hand_r"), ("ik_hand_l", "hand_l"),
            ("ik_hand_r", "hand_r"),
        ]  # fmt: skip
    assert helper_targets(clip.skeleton, [clip.rotations], [clip.translations]) == ()


def test_init_says_what_it_read_off_the_rig(tmp_path):
    """`mlmg init` names the legs it found (or says none were, and what that costs), the helpers
    it set aside and the joints that share a weight, so a user sees what was guessed."""
    from typer.testing import CliRunner

    from mlmg.apps.cli import app

    folder = tmp_path / "rig"
    folder.mkdir()
    for kind in CLIPS[:2]:
        save_bvh(game_rig(_sample(kind)), folder / f"{kind}.bvh")
    result = CliRunner().invoke(app, ["init", str(folder), "-o", str(tmp_path / "rig.toml")], env={"COLUMNS": "300"})
    assert result.exit_code == 0, result.output
    said = " ".join(result.output.split())
    assert "legs: thigh_l .. ball_l, thigh_r .. ball_r" in said
    helpers = "ik_foot_root, ik_foot_l, ik_foot_r, ik_hand_root, ik_hand_gun, ik_hand_l, ik_hand_r"
    assert ("7 helper joints beside the figure weigh 0 and are not drawn; they move with it, and one that copies a "
            f"joint stays on it: {helpers}") in said  # fmt: skip
    assert "joints sharing one weight (fingers, toes): 15 under hand_l, 15 under hand_r" in said
    stick = tmp_path / "stick"
    stick.mkdir()
    lines = ["HIERARCHY", "ROOT A", "{", "OFFSET 0 0 0", "CHANNELS 3 Xposition Yposition Zposition", "JOINT B", "{",
             "OFFSET 0 1 0", "CHANNELS 1 Zrotation", "End Site", "{", "OFFSET 0 1 0", "}", "}", "}", "MOTION",
             "Frames: 20", "Frame Time: 0.1", *[f"{f} 0 0 {3 * f}" for f in range(20)]]  # fmt: skip
    (stick / "stick.bvh").write_text("\n".join(lines) + "\n")
    result = CliRunner().invoke(app, ["init", str(stick), "-o", str(tmp_path / "stick.toml")], env={"COLUMNS": "300"})
    assert result.exit_code == 0, result.output
    assert "no legs found: no foot contacts, no foot locking, no skating figures" in " ".join(result.output.split())


def test_a_glb_of_the_rig_draws_the_figure_alone_and_keeps_every_joint(walk_rig):
    """The glTF's skin keeps all 67 joints (an engine retargets onto its own IK helpers), but its
    stick-figure mesh had bones from the origin to each foot and hand along the helpers."""
    from mlmg.motion.gltf import gltf_document, stick_figure

    _, rig = walk_rig
    sk = rig.skeleton
    _, _, joints = stick_figure(sk)
    assert set(joints.tolist()) <= sk.figure and len(set(joints.tolist())) == len(sk.figure)
    doc, _ = gltf_document(rig)
    assert len(doc["skins"][0]["joints"]) == sk.n_joints == 67
