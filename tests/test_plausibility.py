"""The build's plausibility of a part's clip over a parent's clip: a pair made to look wrong is
flagged and the run time avoids it; the table survives the file."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from graph_files import read_parts, write_parts
from rich.console import Console
from scipy.spatial.transform import Rotation

from mlmg.apps.report import print_plausibility
from mlmg.apps.viz import plot_oms
from mlmg.construct.plausibility import (
    Capsules,
    ClipSamples,
    LayerMeasure,
    LayerPoses,
    measure_plausibility,
    segment_distance,
)
from mlmg.errors import GraphFileError
from mlmg.graph.store import load_graph, save_graph
from mlmg.motion.alignment import rotate_y
from mlmg.motion.clip import Clip
from mlmg.motion.skeleton import forward_kinematics
from mlmg.runtime.controller import Controller, Settings
from mlmg.runtime.splice import ClipRhythm, posture_rotation

BODY = "walk_normal"


def _turn_onto(rot: np.ndarray, bone: np.ndarray, want: np.ndarray) -> np.ndarray:
    """World rotations (F, 3, 3) turned the least way that takes their ``bone`` (F, 3, local)
    onto the world direction ``want`` (F, 3)."""
    have = np.einsum("fab,fb->fa", rot, bone)
    have /= np.linalg.norm(have, axis=1, keepdims=True)
    want = want / np.linalg.norm(want, axis=1, keepdims=True)
    axis = np.cross(have, want)
    angle = np.arctan2(np.linalg.norm(axis, axis=1), np.einsum("fa,fa->f", have, want))
    axis /= np.maximum(np.linalg.norm(axis, axis=1, keepdims=True), 1e-12)
    return Rotation.from_rotvec(axis * angle[:, None]).as_matrix() @ rot


def hand_into_chest(clip: Clip) -> Clip:
    """``clip`` with its left arm bent so that the wrist sits on the chest's axis, halfway up from
    the chest joint to the neck, every frame (the elbow below the line from shoulder to there)."""
    sk = clip.skeleton
    sh, el, wr, chest, neck = (sk.index(n) for n in ("UpperArm_L", "LowerArm_L", "Hand_L", "Chest", "Neck"))
    rot, pos = forward_kinematics(sk, clip.rotations, clip.translations)
    target = 0.5 * (pos[:, chest] + pos[:, neck])
    upper, fore = (np.linalg.norm(clip.translations[0, j]) for j in (el, wr))
    d = target - pos[:, sh]
    dist = np.linalg.norm(d, axis=1, keepdims=True)
    along = (upper**2 - fore**2 + dist**2) / (2 * dist)
    down = np.array([0.0, -1.0, 0.0]) - (d @ np.array([0.0, -1.0, 0.0]))[:, None] * d / dist**2
    down /= np.linalg.norm(down, axis=1, keepdims=True)
    elbow = pos[:, sh] + along * d / dist + np.sqrt(np.maximum(upper**2 - along**2, 0.0)) * down
    upper_rot = _turn_onto(rot[:, sh], clip.translations[:, el], elbow - pos[:, sh])
    fore_rot = _turn_onto(upper_rot @ Rotation.from_quat(clip.rotations[:, el]).as_matrix(),
                          clip.translations[:, wr], target - elbow)
    local = clip.rotations.copy()
    local[:, sh] = Rotation.from_matrix(np.swapaxes(rot[:, int(sk.parents[sh])], 1, 2) @ upper_rot).as_quat()
    local[:, el] = Rotation.from_matrix(np.swapaxes(upper_rot, 1, 2) @ fore_rot).as_quat()
    return replace(clip, rotations=local, channel_values=None)


def chest_turned_away(clip: Clip) -> Clip:
    """``clip`` with its chest turned half a turn about the vertical, the left arm's clavicle kept
    as it was in the world: the left arm keeps its posture but hangs from the other side, away
    from the clip's own body."""
    sk = clip.skeleton
    spine, chest, root = (sk.index(n) for n in ("Spine", "Chest", "Shoulder_L"))
    rot, _ = forward_kinematics(sk, clip.rotations, clip.translations)
    turned = Rotation.from_rotvec([0.0, np.pi, 0.0]).as_matrix() @ rot[:, chest]
    local = clip.rotations.copy()
    local[:, chest] = Rotation.from_matrix(np.swapaxes(rot[:, spine], 1, 2) @ turned).as_quat()
    local[:, root] = Rotation.from_matrix(np.swapaxes(turned, 1, 2) @ rot[:, root]).as_quat()
    return replace(clip, rotations=local, channel_values=None)


@pytest.fixture(scope="module")
def edited(sample_graph):
    """The sample graph with the Left-Arm candidate that fits walk_normal best by OMS given an arm
    that puts the wrist through the chest of any body but its own (its own chest turned away),
    measured again; returns the graph, that clip and the runner-up."""
    graph = replace(sample_graph, clips=list(sample_graph.clips), layers=[replace(lg) for lg in sample_graph.layers])
    lg = graph.layers[graph.layer_index("Left-Arm")]
    body = graph.clip_index(BODY)
    candidates = [int(c) for c in lg.graph.clips_present() if c != body and lg.plausibility.badness(body, c) <= 1]
    bad, good = sorted(candidates, key=lambda c: lg.oms[body, c])[:2]
    graph.clips[bad] = chest_turned_away(hand_into_chest(graph.clips[bad]))
    measure_plausibility(graph, [c.positions() for c in graph.clips], graph.layers[0].connectivity.height)
    return graph, bad, good


def test_the_edit_puts_the_wrist_on_the_chest(sample_graph):
    clip = hand_into_chest(sample_graph.clips[sample_graph.clip_index("bye_normal")])
    sk = clip.skeleton
    _, pos = forward_kinematics(sk, clip.rotations, clip.translations)
    target = 0.5 * (pos[:, sk.index("Chest")] + pos[:, sk.index("Neck")])
    assert np.abs(pos[:, sk.index("Hand_L")] - target).max() < 0.5


def test_a_clip_is_measured_against_what_it_shows_over_its_own_body(sample_graph, edited):
    """A hand in the chest that the clip itself shows is as captured, not flagged; the same arm
    over its own body turned away is clean there and flagged over another's."""
    graph, bad, _ = edited
    lg = graph.layers[graph.layer_index("Left-Arm")]
    inside = replace(sample_graph, clips=list(graph.clips), layers=[replace(x) for x in graph.layers])
    inside.clips[bad] = hand_into_chest(sample_graph.clips[bad])
    measure_plausibility(inside, [c.positions() for c in inside.clips], graph.layers[0].connectivity.height)
    body = graph.clip_index(BODY)
    assert inside.layers[graph.layer_index("Left-Arm")].plausibility.badness(body, bad) <= 1.0
    measured = {tuple(pair) for pair in lg.plausibility.pairs.T.tolist()}
    assert (bad, bad) in measured
    assert lg.plausibility.badness(bad, bad) <= 1.0
    assert lg.plausibility.badness(body, bad) > 1.0


def test_a_hand_through_the_chest_is_flagged_as_a_hand_in_the_torso(edited):
    graph, bad, good = edited
    table = graph.layers[graph.layer_index("Left-Arm")].plausibility
    body = graph.clip_index(BODY)
    measure, depth = table.worst_measure(body, bad)
    assert table.badness(body, bad) > 1.0
    assert measure == "hand"
    capsules = Capsules.of(graph.skeleton, graph.clips[0].positions(), graph.layers[0].connectivity.height)
    assert depth > 0.9 * capsules.radii[capsules.trunk].max()  # the wrist on the torso's axis
    assert table.badness(body, good) <= 1.0


def test_the_run_time_avoids_the_flagged_clip_the_oms_would_choose(edited):
    graph, bad, good = edited
    chosen = {}
    for avoid in (True, False):
        controller = Controller(graph, start=BODY, settings=Settings(avoid_implausible=avoid))
        controller.request("Left-Arm", [bad, good])
        chosen[avoid] = controller.tracks[graph.layer_index("Left-Arm")].pending.targets.tolist()
    assert chosen == {True: [good], False: [bad]}


def test_with_only_flagged_clips_the_least_bad_plays_and_an_event_says_so(edited):
    graph, bad, _ = edited
    controller = Controller(graph, start=BODY)
    controller.request("Left-Arm", [bad])
    events = [e for e in controller.state.events if e.event == "implausible"]
    assert controller.tracks[graph.layer_index("Left-Arm")].pending.targets.tolist() == [bad]
    assert len(events) == 1
    assert f"{graph.clip_names[bad]} the least (a hand into the torso or head" in events[0].detail


def test_the_table_round_trips_through_the_file(sample_graph_path, tmp_path):
    graph = load_graph(sample_graph_path)
    save_graph(graph, tmp_path / "again.mlmg")
    again = load_graph(tmp_path / "again.mlmg")
    for a, b in zip(graph.layers, again.layers, strict=True):
        assert (a.plausibility is None) == (b.plausibility is None) == (a.parent < 0)
        if a.parent >= 0:
            np.testing.assert_array_equal(a.plausibility.pairs, b.plausibility.pairs)
            np.testing.assert_array_equal(a.plausibility.depths, b.plausibility.depths)
            np.testing.assert_array_equal(a.plausibility.bounds, b.plausibility.bounds)


def test_segment_distance_matches_a_dense_search():
    rng = np.random.default_rng(3)
    p1, q1, p2, q2 = rng.normal(size=(4, 200, 3))
    got = segment_distance(*(tuple(x.T) for x in (p1, q1, p2, q2)))
    t = np.linspace(0.0, 1.0, 401)
    a = p1[:, None] + (q1 - p1)[:, None] * t[None, :, None]
    b = p2[:, None] + (q2 - p2)[:, None] * t[None, :, None]
    dense = np.linalg.norm(a[:, :, None] - b[:, None], axis=-1).min(axis=(1, 2))
    assert np.all(got <= dense + 1e-9)
    assert np.all(dense - got < 0.02)


def test_a_composed_pose_is_the_run_times_splice(sample_graph):
    """The build composes a pair as the run time's posture splice does: the part's joints from
    the part clip, its root turned by the two clips' headings under the parent's attachment."""
    graph = sample_graph
    sk = graph.skeleton
    li = graph.layer_index("Left-Arm")
    height = graph.layers[0].connectivity.height
    positions = [c.positions() for c in graph.clips]
    capsules = Capsules.of(sk, positions[0], height)
    samples = ClipSamples.of(graph, positions, capsules, height)
    poses = LayerPoses(graph, li, samples, capsules)
    parent, part = graph.clip_index(BODY), graph.clip_index("bye_normal")
    f, g = 3, 5
    mine = poses.compose(np.array([parent]), np.array([part]))[0, f, g, : sk.n_joints]

    pf, pg = int(samples.frames[parent][f]), int(samples.frames[part][g])
    joints = list(graph.layers[li].layer.joints)
    root = joints[0]
    body, arm = graph.clips[parent], graph.clips[part]
    rot, trans = body.rotations[pf].copy(), body.translations[pf].copy()
    rot[joints], trans[joints] = arm.rotations[pg][joints], arm.translations[pg][joints]
    world_rot, _ = forward_kinematics(sk, rot[None], trans[None])
    attach = Rotation.from_matrix(world_rot[0, int(sk.parents[root])]).as_quat()
    rhythm_body, rhythm_arm = ClipRhythm(body, [root]), ClipRhythm(arm, [root])
    rot[root] = posture_rotation(rhythm_arm, pg, root, attach, float(rhythm_body.heading[pf]))
    _, runtime = forward_kinematics(sk, rot[None], trans[None])
    at = runtime[0, root] * np.array([1.0, 0.0, 1.0])
    theirs = rotate_y(runtime[0] - at, -float(rhythm_body.heading[pf]))
    np.testing.assert_allclose(mine, theirs, atol=1e-6 * height)


def test_a_schema_3_file_without_the_table_loads_and_flags_nothing(sample_graph_path, tmp_path):
    meta, arrays = read_parts(sample_graph_path)
    for lm in meta["layers"]:
        lm.pop("plausibility", None)
    arrays = {k: v for k, v in arrays.items() if "plausibility" not in k}
    graph = load_graph(write_parts(tmp_path / "old.mlmg", meta, arrays, manifest={"schema": 3}))
    assert [lg.plausibility for lg in graph.layers] == [None] * len(graph.layers)
    body, li = graph.clip_index(BODY), graph.layer_index("Left-Arm")
    clips = [int(c) for c in graph.layers[li].graph.clips_present() if c != body]
    controller = Controller(graph, start=BODY)
    controller.request("Left-Arm", clips)
    assert not [e for e in controller.state.events if e.event == "implausible"]
    assert controller.tracks[li].pending.targets.tolist() == [min(clips, key=lambda c: graph.layers[li].oms[body, c])]


def test_a_half_written_table_is_a_clear_error(sample_graph_path, tmp_path):
    meta, arrays = read_parts(sample_graph_path)
    del arrays["layers/2/plausibility_depths"]
    with pytest.raises(GraphFileError, match="array layers/2/plausibility_depths is missing"):
        load_graph(write_parts(tmp_path / "half.mlmg", meta, arrays))


def test_a_subtree_the_layer_leaves_out_takes_no_part(sample_graph):
    """An Upper-Body that excludes the left arm: at run time that arm hangs from the part's chest
    with the parent clip's rotations, which the build's world positions cannot compose."""
    graph = sample_graph
    sk = graph.skeleton
    li = graph.layer_index("Upper-Body")
    arm = set(sk.subtree(sk.index("Shoulder_L")))
    layers = list(graph.layers)
    layers[li] = replace(layers[li], layer=replace(layers[li].layer, joints=tuple(
        j for j in layers[li].layer.joints if j not in arm)))
    cut = replace(graph, layers=layers)
    height = graph.layers[0].connectivity.height
    positions = [c.positions() for c in graph.clips]
    capsules = Capsules.of(sk, positions[0], height)
    samples = ClipSamples.of(graph, positions, capsules, height)
    whole, without = (LayerMeasure(LayerPoses(g, li, samples, capsules), capsules, 0.0) for g in (graph, cut))
    def rows(m: LayerMeasure) -> set[int]:
        return set(np.concatenate([m.part_ends.ravel(), m.rest_ends.ravel()]).tolist())

    assert arm & rows(whole)
    assert not arm & rows(without)


def test_plot_oms_crosses_the_flagged_cells(sample_graph, tmp_path, drawn):
    lg = sample_graph.layers[sample_graph.layer_index("Left-Arm")]
    plot_oms(sample_graph, "Left-Arm", tmp_path / "oms.png")
    (crosses,) = [line for line in drawn[-1].axes[0].lines if line.get_marker() == "x"]
    members = np.asarray(lg.members)
    flagged = lg.plausibility.badness(members[:, None], members[None, :]) > 1.0
    assert flagged.any()
    got = {(int(r), int(c)) for c, r in zip(crosses.get_xdata(), crosses.get_ydata(), strict=True)}
    assert got == {(int(r), int(c)) for r, c in np.argwhere(flagged)}


def test_info_counts_each_layers_flagged_pairs_and_names_the_worst(sample_graph):
    console = Console(record=True, width=400)
    print_plausibility(sample_graph, console)
    text = console.export_text()
    for lg in sample_graph.layers[1:]:
        table = lg.plausibility
        worst = int(np.argmax(table.ratios.max(axis=1)))
        parent, part = (sample_graph.clip_names[int(x)] for x in table.pairs[:, worst])
        assert f"{lg.name} plausibility: {int(table.flagged.sum())} of {table.flagged.size} " in text
        assert f"worst {parent} + {part} (" in text
