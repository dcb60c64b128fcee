"""The flat kernel path of the controller against the reference (the Python code and the numpy
composition every frame): the same poses frame for frame, the same events and transitions, on
scripted scenarios with one to three active layers, blends, returns and fades."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from mlmg.graph.store import load_graph
from mlmg.motion.helpers import aligned_joints
from mlmg.motion.skeleton import Skeleton
from mlmg.runtime.blend import align_root
from mlmg.runtime.controller import Controller, Settings, playback
from mlmg.runtime.controller.basin import REACH, SLACK
from mlmg.runtime.controller.features import GraphFeatures
from mlmg.runtime.controller.reference import ReferenceController
from mlmg.runtime.pose_jit import align_root_frames
from mlmg.runtime.search import LayerSearch
from mlmg.runtime.splice import ClipRhythm
from mlmg.script.runner import ScriptRunner
from mlmg.testing.game_rig import game_rig

# start clip, start frame, (frame, command)s: each scenario plays 1-3 layers, changes the parent
# under active children (rule 2: returns, synchronization, sync-blends) and ends with the
# children handed back; with quick answers, "early start" starts a part's last transition early
SCENARIOS = {
    "one layer": ("walk_normal", None, [(0, "WALK"), (90, "IDLE"), (200, "RUN"), (330, "WALK")]),
    "two layers": (
        "walk_happy",
        None,
        [(0, "WALK with Upper-Body TALK"), (150, "IDLE with Upper-Body WAVE"), (330, "WALK")],
    ),
    "three layers": (
        "walk_normal",
        None,
        [
            (0, "WALK with Upper-Body TALK with Left-Arm WAVE"),
            (160, "IDLE with Upper-Body WAVE with Right-Arm CALL"),
            (340, "WALK with Upper-Body TALK"),
            (450, "IDLE"),
        ],
    ),
    "early start": ("walk_normal", 40, [(0, "IDLE with Upper-Body TALK with Left-Arm WAVE"), (150, "IDLE")]),
}
FRAMES = 600


def play(controller, commands):
    runner = ScriptRunner(controller, record=False)
    script = dict(commands)
    poses = []
    for frame in range(FRAMES):
        if frame in script:
            runner.submit(script[frame])
        poses.append(runner.step())
    return np.stack([p[0] for p in poses]), np.stack([p[1] for p in poses])


QUICK = Settings(early_children=True, early_start=True)
BLEND_IN = Settings(fade_in_seconds=0.4)  # every part's request blends in (its paths take longer)


@pytest.mark.parametrize(
    "settings",
    [Settings(), Settings(blending="inertialize", keep_compatible=False, sync_blend=False), QUICK, BLEND_IN],
    ids=["default", "inertialize-thesis-rules", "quick-answers", "blend-in"],
)
@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_fast_path_plays_the_reference_frame_for_frame(sample_graph, monkeypatch, name, settings):
    start, frame, commands = SCENARIOS[name]
    reference = ReferenceController(sample_graph, start=start, frame=frame, seed=3, settings=settings)
    ref_rot, ref_trans = play(reference, commands)
    python_steps = []
    original = playback.step
    monkeypatch.setattr(playback, "step", lambda state: (python_steps.append(1), original(state)))
    fast = Controller(sample_graph, start=start, frame=frame, seed=3, settings=settings)
    rot, trans = play(fast, commands)
    np.testing.assert_allclose(rot, ref_rot, rtol=0, atol=1e-9)
    np.testing.assert_allclose(trans, ref_trans, rtol=0, atol=1e-7)
    assert [e.as_dict() for e in fast.events] == [e.as_dict() for e in reference.events]
    assert fast.taken == reference.taken
    assert fast.taken_frames == reference.taken_frames
    # cross-fades in these scenes include blends longer than a window (blend_length); inertialization's never are
    assert (max(fast.taken_frames) > fast.window) == (settings.blending == "crossfade")
    # the scenario blends and returns, and a good share of its frames were the kernel's
    happened = {e.event for e in fast.events}
    assert "transition" in happened
    if name not in ("one layer", "early start"):
        assert {"return", "release"} <= happened
    assert len(python_steps) < 2 * FRAMES / 3  # returns and synchronization are Python steps
    if settings is BLEND_IN and name != "one layer":
        assert "fade-in" in happened
    if settings is QUICK and name == "early start":
        assert "Left-Arm" in {e.layer for e in fast.events if "frames early" in e.detail}  # a part starts early


def test_reading_and_changing_the_state_between_steps_keeps_both_paths_equal(sample_graph):
    """Tracks read or changed from outside (status, tracks, state) between kernel steps."""
    reference = ReferenceController(sample_graph, start="walk_normal", seed=1)
    fast = Controller(sample_graph, start="walk_normal", seed=1)
    upper = sample_graph.layer_index("Upper-Body")
    for frame in range(300):
        if frame == 40:
            for c in (reference, fast):
                assert c.request("Upper-Body", "call_normal").accepted
        if frame == 200:
            for c in (reference, fast):
                c.tracks[upper].rate = 1.1  # a change made directly on a track is played by both
        a, b = fast.step(), reference.step()
        np.testing.assert_allclose(a[0], b[0], atol=1e-9)
        assert fast.status() == reference.status()
        assert fast.tracks[0].frame == pytest.approx(reference.tracks[0].frame)


def test_the_fused_root_alignment_equals_the_numpy_one(sample_graph):
    """pose_jit.align_root_frames against blend.align_root, with a root joint above the pelvis
    (Bandai's), with the pelvis as the root, and with a game rig's IK helpers beside the pelvis."""
    sk = sample_graph.skeleton
    clip = sample_graph.clips[0]
    rot, trans = clip.rotations[:20], clip.translations[:20]
    hips_root = Skeleton(sk.names[1:], sk.parents[1:] - 1, sk.offsets[1:], sk.channels[1:], sk.end_sites[1:])
    rig = game_rig(replace(clip, rotations=rot, translations=trans, channel_values=None))
    helpers = aligned_joints(rig.skeleton, [rig.rotations], [rig.translations])
    names = rig.skeleton.names
    assert len(sk.pelvis_chain) == 2 and hips_root.pelvis_chain == (0,)
    assert sorted(names[j] for j, _ in helpers) == ["ik_foot_l", "ik_foot_r", "ik_hand_gun", "pelvis"]
    cases = ((sk, rot, trans, None), (hips_root, rot[:, 1:], trans[:, 1:], None),
             (rig.skeleton, rig.rotations, rig.translations, helpers))  # fmt: skip
    for skeleton, r, t, moved in cases:
        for alignment in ((0.7, 12.0, -30.0), (-2.9, -150.0, 4.0), (0.0, 0.0, 0.0)):
            want = align_root(skeleton, r, t, *alignment, moved)
            got = align_root_frames(skeleton, r, t, *alignment, moved)
            np.testing.assert_allclose(got[0], want[0], atol=1e-12)
            np.testing.assert_allclose(got[1], want[1], atol=1e-9)
            assert not np.array_equal(got[1], t) or alignment == (0.0, 0.0, 0.0)


def test_a_remembered_search_equals_a_fresh_one(sample_graph):
    """Shortest paths kept per start node answer later plans (with or without a landing
    penalty) exactly as a fresh search does."""
    g = sample_graph
    lg = g.layers[g.root_layer]
    walk, bow = g.clip_index("walk_normal"), g.clip_index("bow_normal")

    def late(landings):
        return 0.01 * landings.frame

    asks = [
        (walk, 30.2, [bow], False, False, None),
        (walk, 30.6, [bow], False, False, late),
        (walk, 30.6, [walk], True, True, None),
    ]
    remembering = LayerSearch(lg.graph, g.fps)
    for clip, frame, targets, leave, smooth, penalty in asks * 2:
        fresh = LayerSearch(lg.graph, g.fps)
        kwargs = {"leave": leave, "smooth": smooth, "landing_penalty": penalty}
        want = fresh.plan(clip, frame, np.array(targets), **kwargs)
        got = remembering.plan(clip, frame, np.array(targets), **kwargs)
        assert got == want and want is not None and want.transitions
    assert len(remembering._trees) == 2  # frames 30.2 and 30.6 start at the same node, plain and smooth


def test_a_transition_starts_early_only_within_its_basin(sample_graph):
    g = sample_graph
    basins = GraphFeatures.of(g).basins
    slid = 0
    for li, lg in enumerate(g.layers):
        t = lg.graph.transitions
        for e in range(0, t.size, 97):
            profile = basins.profile(li, e)
            assert profile[0] == pytest.approx(t.rms[e], abs=1e-4)  # not slid: the stored transition
            d = basins.earliest(li, e)
            bound = min(lg.threshold, SLACK * t.rms[e])
            assert np.all(profile[1 : 1 - d] <= bound)  # every earlier start it may take is within the bound
            assert d == -REACH or profile[1 - d] > bound  # and one frame more would not be
            slid += d < 0
    assert slid > 0


def test_a_loaded_graphs_frames_are_read_in_place(sample_graph, built_graph):
    """The kernels read a graph file's clips where the file maps them (no copy of a large
    library's frames); clips that are separate arrays (a graph just built) are stacked."""
    from mlmg.runtime.controller.tables import end_to_end

    mapped = end_to_end([c.rotations for c in sample_graph.clips])
    assert mapped.ctypes.data == sample_graph.clips[0].rotations.ctypes.data and not mapped.flags.writeable
    stacked = end_to_end([c.rotations for c in built_graph.clips])
    assert stacked.ctypes.data != built_graph.clips[0].rotations.ctypes.data
    np.testing.assert_array_equal(mapped, stacked)


def test_start_up_computes_only_what_the_first_frames_show(sample_graph_path):
    """A controller starts with its start clip's rhythm only (every clip's took seconds on a
    large library) and no layer's search; each clip a track plays or blends is written into the
    kernels' tables before they read it, with the values a full computation gives."""
    graph = load_graph(sample_graph_path)  # a graph of its own: nothing computed for it yet
    features = GraphFeatures.of(graph)
    start_clip, _, commands = SCENARIOS["two layers"]
    controller = Controller(graph, start=start_clip, seed=3)
    tables = features.tables(graph)
    start, _ = controller.effective(graph.root_layer)
    assert tables.filled_clips().tolist() == [start]
    assert features.rhythms.made() == [start] and features.searches.made() == []
    play(controller, commands)
    taken = {int(c) for _, li, e in controller.taken
             for c in (graph.layers[li].graph.transitions.src_clip[e], graph.layers[li].graph.transitions.dst_clip[e])}
    filled = set(tables.filled_clips().tolist())
    assert len(taken) > 2 and taken <= filled
    assert features.searches.made() == sorted(graph.layer_index(n) for n in ("Full-Body", "Upper-Body"))
    roots = tables.root_joint.tolist()
    for clip in filled:
        rows = slice(tables.clip_start[clip], tables.clip_start[clip + 1])
        fresh = ClipRhythm(graph.clips[clip], roots)
        np.testing.assert_array_equal(tables.heading[rows], fresh.heading)
        np.testing.assert_array_equal(tables.root_world[rows], np.stack([fresh.world_quats(j) for j in roots], axis=1))
        np.testing.assert_array_equal(tables.period[clip], np.nan if fresh.period is None else fresh.period)


def test_a_built_graph_and_its_file_give_the_kernels_the_same_types(built_graph, sample_graph):
    """The kernels get arrays of the same numba types from a graph built in memory (the demo) and
    from the same graph loaded from its memory-mapped file (serve, run): otherwise each compiles its
    own copy of every kernel, and a first `mlmg serve` after the demo compiled for seconds."""
    from numba import typeof

    from mlmg.runtime.controller.batch import Batch

    built, loaded = (Batch(g, Settings()) for g in (built_graph, sample_graph))
    assert [typeof(a) for a in built.tables.kernel] == [typeof(a) for a in loaded.tables.kernel]
    assert [typeof(a) for a in built.tables.foot] == [typeof(a) for a in loaded.tables.foot]


def test_a_track_is_a_view_of_its_characters_row(sample_graph):
    """One copy of a character's state: what the kernel steps is what a track reads, with nothing
    pulled in between, and what a track is given is what the kernel reads."""
    from mlmg.runtime.controller import kernels

    c = Controller(sample_graph, start="walk_normal", seed=1)
    rows = c._batch.rows
    body = c.tracks[0]
    assert np.shares_memory(body.fields, rows.tracks)
    for _ in range(5):
        c.step()
        assert body.frame == rows.tracks[0, 0, kernels.FRAME]
        assert c.n_steps == rows.steps[0]
    body.rate = 1.25
    assert rows.tracks[0, 0, kernels.RATE] == 1.25
    before = body.frame
    c.step()
    assert body.frame == before + 1.25


def test_the_jitted_quaternions_equal_the_numpy_ones():
    """quat_jit (one quaternion at a time, in the kernels) against quat (arrays, in the numpy
    reference): products, rotations, turns about +Y and slerp, the short way round and between
    nearly equal quaternions as well."""
    from mlmg.motion import quat, quat_jit

    rng = np.random.default_rng(7)
    a = rng.normal(size=(64, 4))
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    b = rng.normal(size=(64, 4))
    b[:16] = -b[:16]  # some across the hemisphere
    b[16:32] = a[16:32] + 1e-4 * b[16:32]  # some nearly equal (slerp's linear case)
    b /= np.linalg.norm(b, axis=1, keepdims=True)
    t, v, theta = rng.random(64), rng.normal(size=(64, 3)), rng.uniform(-4, 4, size=64)
    matrices = quat.to_matrix(a)
    for i in range(64):
        np.testing.assert_allclose(quat_jit.qmul(*a[i], *b[i]), quat.multiply(a[i], b[i]), atol=1e-12)
        np.testing.assert_allclose(quat_jit.slerp(*a[i], *b[i], t[i]), quat.slerp(a[i], b[i], t[i]), atol=1e-12)
        np.testing.assert_allclose(quat_jit.qrot(*a[i], *v[i]), matrices[i] @ v[i], atol=1e-12)
        np.testing.assert_allclose(quat_jit.matrix_rotate(*a[i], *v[i], False), matrices[i] @ v[i], atol=1e-12)
        np.testing.assert_allclose(quat_jit.matrix_rotate(*a[i], *v[i], True), matrices[i].T @ v[i], atol=1e-12)
        np.testing.assert_allclose(quat_jit.about_y(theta[i]), quat.about_y(theta[i]), atol=1e-12)
