"""The layered controller on the sample graph: rules 1 and 2, synchronization, composition,
continuity, BVH output and reproducibility."""

from __future__ import annotations

import re
import warnings

import numpy as np
import pytest

import mlmg
import mlmg.errors
from mlmg.errors import RequestError
from mlmg.motion.skeleton import forward_kinematics
from mlmg.runtime.blend import align_root, blend_poses
from mlmg.runtime.controller import Answer, Controller, Event, EventLog, Mode, Settings, modes
from mlmg.runtime.controller.compose import splice_posture
from mlmg.runtime.controller.features import GraphFeatures
from mlmg.script.runner import ScriptRunner


def names(graph, layer):
    return {graph.clip_names[c] for c in graph.layers[graph.layer_index(layer)].graph.clips_present()}


def run(controller, steps):
    frames = [controller.step() for _ in range(steps)]
    return np.stack([f[0] for f in frames]), np.stack([f[1] for f in frames])


def test_rule_one_refuses_and_playback_goes_on(sample_graph):
    g = sample_graph
    root_clips = names(g, "Full-Body")
    pair = next((clip, lg.name) for lg in g.layers[1:] for clip in sorted(root_clips) if clip not in names(g, lg.name))
    clip, layer = pair
    c = Controller(g, start=clip, seed=0)
    run(c, 5)
    target = sorted(names(g, layer))[0]
    result = c.request(layer, target)
    assert not result.accepted
    assert "rule 1" in result.reason and clip in result.reason and layer in result.reason
    before = c.time
    run(c, 10)
    assert c.time > before and not c.active(g.layer_index(layer))
    assert any(e.event == "refused" and e.layer == layer for e in c.events)


def take_over(c, layer, clip, limit=600):
    assert c.request(layer, clip).accepted
    li = c.graph.layer_index(layer)
    for _ in range(limit):
        c.step()
        if c.arrived(li):
            return
    pytest.fail(f"{layer} never reached {clip}")


def test_rule_two_unwinds_deepest_first_and_synchronizes(sample_graph):
    """The thesis' rule 2 (no sync-blend, no keeping): both children return, the deepest first,
    and each synchronizes to its parent (same clip, within a frame and a half of the parent's
    frame just before) before the parent plans its change."""
    g = sample_graph
    # a walk with the upper body guiding and the left arm walking: both have room to meet their
    # parents' frames before the parent leaves its clip (started from guide_normal, whose graph
    # part ends 8 frames after the upper body lands, a one-frame difference decides it; a longer
    # blend of the parent's loop leaves earlier, so the thesis' one-window blends)
    thesis = Settings(keep_compatible=False, sync_blend=False, adaptive_blends=False)
    c = Controller(g, start="walk_normal", seed=0, settings=thesis)
    take_over(c, "Upper-Body", "guide_normal")
    take_over(c, "Left-Arm", "walk_normal")
    start = len(c.events)
    assert c.request("Full-Body", "walk_happy").accepted
    upper, left = g.layer_index("Upper-Body"), g.layer_index("Left-Arm")
    synced_state, before = {}, {}  # each child's place against its parent's, the step before its release
    for _ in range(900):
        for li in (upper, left):
            t = c.tracks[li]
            parent_clip, parent_frame = c.effective(g.layers[li].parent)
            before[li] = (t.mode, t.clip == parent_clip, abs(t.frame - parent_frame))
        c.step()
        for li in (upper, left):
            if li not in synced_state and c.tracks[li].mode is Mode.FOLLOW and before[li][0] is not Mode.FOLLOW:
                synced_state[li] = before[li][1:]
        if c.arrived(0) and g.clip_names[c.tracks[0].clip] == "walk_happy":
            break
    else:
        pytest.fail("the root never reached walk_happy")
    log = [(e.layer, e.event) for e in c.events[start:]]
    first_return = {layer: log.index((layer, "return")) for layer in ("Left-Arm", "Upper-Body")}
    releases = {layer: log.index((layer, "release")) for layer in ("Left-Arm", "Upper-Body")}
    assert first_return["Left-Arm"] < first_return["Upper-Body"]
    assert releases["Left-Arm"] < releases["Upper-Body"] < log.index(("Full-Body", "plan"))
    assert c.tracks[upper].mode is Mode.FOLLOW and c.tracks[left].mode is Mode.FOLLOW
    how = {e.layer: e.detail for e in c.events[start:] if e.event == "release"}
    assert how == {"Left-Arm": "synchronized", "Upper-Body": "synchronized"}
    assert synced_state == {upper: (True, pytest.approx(0.0, abs=1.5)), left: (True, pytest.approx(0.0, abs=1.5))}


def test_composition_takes_each_joint_from_its_deepest_layer(sample_graph):
    g = sample_graph
    plain = Settings(splice_posture=False, splice_timing=False, foot_lock=False)  # composition alone
    c = Controller(g, start="walk_normal", seed=1, settings=plain)
    take_over(c, "Upper-Body", "bye_happy")
    upper = g.layer_index("Upper-Body")
    for _ in range(40):
        rot, trans = c.step()
        up, root = c.tracks[upper], c.tracks[0]
        if up.blend is None and root.blend is None and up.rate == 1.0:
            break
    else:
        pytest.fail("no frame without a blend in 40")
    joints = np.array(g.layers[upper].layer.joints)
    legs = np.array([j for j in range(g.skeleton.n_joints) if j not in joints and j != 0])
    clip_up, clip_root = g.clips[up.clip], g.clips[root.clip]
    np.testing.assert_allclose(rot[joints], clip_up.rotations[int(up.frame)][joints], atol=1e-12)
    np.testing.assert_allclose(rot[legs][1:], clip_root.rotations[int(root.frame)][legs][1:], atol=1e-12)
    assert g.clip_names[up.clip] != g.clip_names[root.clip]


@pytest.mark.parametrize("blending", ["crossfade", "inertialize"])
def test_root_path_is_continuous_and_output_reloads(sample_graph, tmp_path, blending):
    g = sample_graph
    c = Controller(g, start="walk_proud", seed=2, settings=Settings(blending=blending))
    c.request("Full-Body", "bye_happy")
    rot, trans = run(c, 300)
    c.request("Full-Body", ["walk_normal", "walk_happy"])
    rot2, trans2 = run(c, 300)
    rot, trans = np.concatenate([rot, rot2]), np.concatenate([trans, trans2])
    _, pos = forward_kinematics(g.skeleton, rot, trans)
    pelvis = g.skeleton.pelvis()
    step = np.linalg.norm(np.diff(pos[:, pelvis], axis=0), axis=1)
    source_step = max(np.linalg.norm(np.diff(clip.positions()[:, pelvis], axis=0), axis=1).max() for clip in g.clips)
    assert step.max() <= 1.5 * source_step
    assert len(c.taken) >= 2

    clip = mlmg.Clip(g.skeleton, rot, trans, fps=g.fps, name="out")
    path = tmp_path / "out.bvh"
    mlmg.save_bvh(clip, path)
    back = mlmg.load_bvh(path)
    assert back.skeleton.difference(g.skeleton) is None and back.n_frames == rot.shape[0]
    _, pos_back = forward_kinematics(g.skeleton, back.rotations, back.translations)
    np.testing.assert_allclose(pos_back, pos, atol=1e-4)


def test_logged_clips_are_what_played(sample_graph):
    g = sample_graph
    c = Controller(g, start="walk_normal", seed=4)
    c.request("Full-Body", "guide_normal")
    rot, _ = run(c, 200)
    blending = np.zeros(200, dtype=bool)
    for start, _, _ in c.taken:
        blending[start : start + g.window] = True
    arrive = next(e for e in c.events if e.event == "arrive" and e.layer == "Full-Body")
    f = int(round(arrive.time * g.fps))
    clip = g.clips[g.clip_index(arrive.clip)]
    assert not blending[f]
    spine = g.skeleton.index("Spine")
    assert_same_rotation(rot[f, spine], clip.rotations[arrive.frame, spine], atol=1e-9)


def assert_same_rotation(a: np.ndarray, b: np.ndarray, atol: float) -> None:
    """q and -q are one rotation: compare ``a`` with ``b`` turned to ``a``'s side."""
    np.testing.assert_allclose(a, np.copysign(1.0, np.dot(a, b)) * b, atol=atol)


def test_same_seed_same_motion(sample_graph):
    """Two controllers with one seed play the same frames and log the same events; one with
    another seed does not (the seed, not something shared between controllers, decides)."""
    a, b, other = (Controller(sample_graph, seed=seed) for seed in (11, 11, 12))
    for c in (a, b, other):
        c.request("Upper-Body", "bye_happy")
    ra, ta = run(a, 200)
    rb, tb = run(b, 200)
    ro, to = run(other, 200)
    np.testing.assert_array_equal(ra, rb)
    np.testing.assert_array_equal(ta, tb)
    assert [e.as_dict() for e in a.events] == [e.as_dict() for e in b.events]
    assert not np.array_equal(ra, ro) and not np.array_equal(ta, to)
    assert [e.as_dict() for e in a.events] != [e.as_dict() for e in other.events]


def test_blend_is_continuous_on_real_clips(sample_graph):
    """No joint of a blended transition moves more in a frame than the largest frame-to-frame
    motion of its two source clips, plus the share of the gap between them that the smooth
    weight closes in one frame (at most 1.5 / (k + 1) of it): a blend, never a jump."""
    g = sample_graph
    t = g.layers[0].graph.transitions
    order = np.argsort(t.rms)
    k = g.window
    for e in order[:: max(1, order.size // 25)]:
        a, b = g.clips[t.src_clip[e]], g.clips[t.dst_clip[e]]
        i, j = int(t.src_frame[e]), int(t.dst_frame[e])
        src = a.rotations[i - 1 : i + k], a.translations[i - 1 : i + k]
        dst_r, dst_t = align_root(
            g.skeleton, b.rotations[j : j + k + 1], b.translations[j : j + k + 1], t.theta[e], t.x0[e], t.z0[e]
        )
        rot, trans = blend_poses(g.skeleton, src[0][1:], src[1][1:], dst_r[:k], dst_t[:k])
        seq_r = np.concatenate([src[0][:1], rot, dst_r[k:]])
        seq_t = np.concatenate([src[1][:1], trans, dst_t[k:]])
        _, pos = forward_kinematics(g.skeleton, seq_r, seq_t)
        _, pos_a = forward_kinematics(g.skeleton, src[0][1:], src[1][1:])
        _, pos_b = forward_kinematics(g.skeleton, dst_r[:k], dst_t[:k])
        gap = np.linalg.norm(pos_a - pos_b, axis=-1).max()
        jump = np.linalg.norm(np.diff(pos, axis=0), axis=-1).max()
        largest = max(np.linalg.norm(np.diff(clip.positions(), axis=0), axis=-1).max() for clip in (a, b))
        assert jump <= largest + 1.5 * gap / (k + 1) + 1e-6, (e, jump, largest, gap)


def test_keep_compatible_keeps_a_child_that_fits_the_new_parent(sample_graph):
    """Beyond the thesis: a parent change does not unwind a child whose motion fits the new
    parent clip (OMS no worse than 1.25 x its fit to the current one); the thesis' rule does."""
    g = sample_graph
    upper = g.layer_index("Upper-Body")
    oms = g.layers[upper].oms
    walks = [g.clip_index(n) for n in ("walk_normal", "walk_happy", "walk_proud", "walk_tired")]
    present = set(g.layers[upper].graph.clips_present().tolist())
    child = g.clip_index("guide_normal")
    fits = [w for w in walks if w in present and w in names_idx(g, 0)]
    a, b = max(((x, y) for x in fits for y in fits if x != y), key=lambda p: oms[child, p[0]] - oms[child, p[1]])
    assert oms[child, b] <= 1.25 * oms[child, a]
    for keep, expect_return in ((True, False), (False, True)):
        c = Controller(g, start=g.clip_names[a], seed=5, settings=Settings(keep_compatible=keep))
        take_over(c, "Upper-Body", "guide_normal")
        n = len(c.events)
        assert c.request("Full-Body", g.clip_names[b]).accepted
        for _ in range(600):
            c.step()
            if c.arrived(0) and c.tracks[0].clip == b:
                break
        else:
            pytest.fail(f"the root never reached {g.clip_names[b]}")
        returned = any(e.event == "return" and e.layer == "Upper-Body" for e in c.events[n:])
        assert returned == expect_return
        if keep:
            assert c.tracks[upper].mode is Mode.PLAY


def names_idx(graph, layer):
    return set(graph.layers[layer].graph.clips_present().tolist())


def test_posture_splice_changes_nothing_when_the_part_plays_its_own_body(sample_graph):
    """Over its own clip at the same frame, a part's posture relative to the heading is what it
    already has: the correction must be the identity there."""
    g = sample_graph
    c = Controller(g, start="walk_normal", seed=0, settings=Settings(splice_posture=True, splice_timing=False))
    upper = g.layer_index("Upper-Body")
    run(c, 3)
    rot, _ = c.pose()
    track = c.tracks[upper]
    modes.take_over(c.state, track, c.tracks[0].clip, c.tracks[0].frame)
    corrected = splice_posture(c.state, track, rot, rot)
    spine = g.skeleton.index("Spine")
    assert_same_rotation(corrected[spine], rot[spine], atol=1e-6)


def test_bad_settings_are_refused():
    with pytest.raises(mlmg.errors.MlmgError, match="blending"):
        Settings(blending="morph")
    with pytest.raises(mlmg.errors.MlmgError, match="min_rate is 1.2, outside the allowed range"):
        Settings(min_rate=1.2)
    with pytest.raises(mlmg.errors.MlmgError, match="child_choice"):
        Settings(child_choice="random")


def test_child_choice_by_oms_or_by_path(sample_graph):
    """By OMS a child takes the candidate that fits the parent's clip best; by path (the thesis'
    local-search baseline) it keeps every candidate and takes the nearest."""
    g = sample_graph
    upper = g.layer_index("Upper-Body")
    talk = [c for c in g.layers[upper].graph.clips_present() if "TALK" in g.layers[upper].tags[c]]
    walk = g.clip_index("walk_normal")
    best = min(talk, key=lambda c: g.layers[upper].oms[walk, c])
    by_oms = Controller(g, start="walk_normal", seed=0)
    by_oms.request("Upper-Body", [int(c) for c in talk])
    assert by_oms.tracks[upper].pending.targets.tolist() == [best]
    by_path = Controller(g, start="walk_normal", seed=0, settings=Settings(child_choice="path"))
    by_path.request("Upper-Body", [int(c) for c in talk])
    assert sorted(by_path.tracks[upper].pending.targets.tolist()) == sorted(int(c) for c in talk)


def test_starting_on_a_clips_last_node_loops_on(sample_graph):
    """A track standing on its clip's last graph node must plan its way on before it steps past
    it (found by benchmarks/runtime.py: a start on guide_normal's last node hit a dead end)."""
    g = sample_graph
    root = g.layers[0].graph
    for name in ("guide_normal", "walk_normal", "bye_happy"):
        clip = g.clip_index(name)
        last = int(root.node_frame[root.node_clip == clip][-1])
        c = Controller(g, start=name, frame=last, seed=0)
        c.request("Full-Body", name)
        run(c, 120)
        step, layer, e = c.taken[0]  # the first transition leaves the clip at that last node
        table = root.transitions
        assert (layer, int(table.src_clip[e]), int(table.src_frame[e])) == (0, clip, last), name
        assert step <= 1, name


def test_sync_blend_only_when_a_transition_would_be_good(sample_graph):
    """A returning part blends into its parent early only when the two windows are as close as
    the layer's threshold demands of any transition; afterwards it follows the parent."""
    g = sample_graph
    upper = g.layer_index("Upper-Body")
    seen = 0
    for seed, start in enumerate(("walk_normal", "walk_happy", "guide_normal", "bye_happy")):
        c = Controller(g, start=start, seed=seed)
        take_over(c, "Upper-Body", "guide_normal" if start.startswith("walk") else "bye_normal")
        c.release("Upper-Body")
        for _ in range(200):
            track = c.tracks[upper]
            before = (track.clip, track.frame) if track.mode in (Mode.RETURN, Mode.SYNC) else None
            n = len(c.events)
            c.step()
            if any(e.event == "sync-blend" for e in c.events[n:]):
                seen += 1
                # the part decides where it stood against where its parent is: the parent moves
                # first in a frame (and plays on, not blending, when a part blends into it)
                (clip, frame), (parent_clip, parent_frame) = before, c.effective(0)
                a, b = c.state.features.cloud(upper, clip), c.state.features.cloud(upper, parent_clip)
                k, w = g.window, c.state.features.layers[upper].cloud_weights
                f, p = int(frame), int(parent_frame)
                rms = np.sqrt(np.einsum("fj,j->", ((a[f : f + k] - b[p : p + k]) ** 2).sum(-1), w) / (k * w.sum()))
                assert rms <= g.layers[upper].threshold
            if c.tracks[upper].mode is Mode.FOLLOW:
                break
        assert c.tracks[upper].mode is Mode.FOLLOW
    assert seen >= 1


@pytest.mark.parametrize("limit", [1, 2, 10])
def test_event_log_keeps_exactly_its_newest_events_without_moving_cursors(limit):
    log = EventLog(limit=limit)
    for i in range(25):
        log.append(Event(i / 30, "Full-Body", "walk", i, "step"))
        assert [e.frame for e in log] == list(range(max(0, i + 1 - limit), i + 1))  # after every append
    newest = list(range(25 - limit, 25))
    assert log.end == 25 and len(log) == limit
    assert [e.frame for e in log] == newest == [e.frame for e in log.since(0)]  # the rest in order
    assert [e.frame for e in log.since(22)] == newest[-3:]
    assert log.since(25) == [] and log[-1].frame == 24


def test_an_event_log_keeps_at_least_one_event():
    with pytest.raises(ValueError, match="at least one"):
        EventLog(limit=0)


def test_a_long_session_keeps_a_bounded_log(sample_graph):
    c = Controller(sample_graph, start="walk_normal", seed=0, event_limit=50)
    for clip in ["bye_happy", "walk_proud", "guide_normal", "walk_happy"] * 6:
        c.request("Full-Body", clip)
        run(c, 60)
    assert len(c.events) == 50 < c.events.end


@pytest.mark.parametrize("bound", ["min_rate", "max_rate"])
def test_time_warp_off_in_one_direction_still_returns(sample_graph, bound):
    """``min_rate=1`` (or ``max_rate=1``) turns time-warp off in that direction: a returning
    part never plays slower (faster) than its clip, and still gets back within the return
    time plus a blend (by a hop or a forced blend), with no division by zero anywhere."""
    g = sample_graph
    settings = Settings(sync_blend=False, **{bound: 1.0})
    upper = g.layer_index("Upper-Body")
    c = Controller(g, start="walk_normal", seed=0, settings=settings)
    take_over(c, "Upper-Body", "bye_happy")
    start = len(c.events)
    rates = []
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # numpy's divide-by-zero warnings too
        assert c.release("Upper-Body").accepted
        for _ in range(int(settings.return_seconds * g.fps) + 2 * g.window):
            c.step()
            if c.tracks[upper].mode in (Mode.RETURN, Mode.SYNC):
                rates.append(c.tracks[upper].rate)
            if c.tracks[upper].mode is Mode.FOLLOW:
                break
    assert c.tracks[upper].mode is Mode.FOLLOW
    assert ("Upper-Body", "sync-start") in [(e.layer, e.event) for e in c.events[start:]]
    assert settings.min_rate <= min(rates) and max(rates) <= settings.max_rate


def test_clip_and_layer_indices_may_be_numpy_integers(sample_graph):
    """What ``clips_present()`` returns (numpy integers) works wherever an index does; an
    index out of range, or something that is neither a name nor an index, is a RequestError."""
    g = sample_graph
    present = g.layers[0].graph.clips_present()
    walk = present[present == g.clip_index("walk_normal")][0]
    assert isinstance(walk, np.integer)
    c = Controller(g, start=walk, frame=np.int64(40), seed=0)
    assert c.effective(0) == (g.clip_index("walk_normal"), 40.0)
    upper = np.int64(g.layer_index("Upper-Body"))
    candidates = g.layers[int(upper)].graph.clips_present()[:3]
    assert c.request(upper, candidates).answer is Answer.QUEUED
    assert c.request("Full-Body", present[1]).answer is Answer.QUEUED
    assert c.status()["Full-Body"].pending == (g.clip_names[present[1]],)
    for bad in (len(g.clips), -1, np.int64(10_000)):
        with pytest.raises(RequestError, match="clip index .* out of range"):
            c.request("Full-Body", bad)
        with pytest.raises(RequestError, match="clip index .* out of range"):
            Controller(g, start=bad)
    with pytest.raises(RequestError, match="layer index .* out of range"):
        c.request(len(g.layers), "walk_normal")
    with pytest.raises(RequestError, match="a clip is a name or an index"):
        c.request("Full-Body", 1.5)


@pytest.mark.parametrize("start", ["walk_normal", "walk_proud"])
def test_a_looping_walk_never_freezes_a_frame(sample_graph, start):
    """Every loop is planned from the frame on screen: a transition that left from that frame
    would show it twice (the body still for one frame, then a jump: what the velocity jump at
    blend starts measured). 40 s of walking, many loops: no frame-to-frame step of the body is
    under a third of the walk's median step."""
    controller = Controller(sample_graph, start=start, seed=0, settings=Settings(foot_lock=False))
    poses = [controller.step() for _ in range(int(40 * sample_graph.fps))]
    _, positions = forward_kinematics(
        sample_graph.skeleton, np.stack([r for r, _ in poses]), np.stack([t for _, t in poses])
    )
    steps = np.linalg.norm(np.diff(positions, axis=0), axis=-1).mean(axis=1)
    loops = [e for e in controller.events if e.event == "transition"]
    assert len(loops) >= 5
    assert steps.min() > steps.mean() / 3, (int(steps.argmin()), float(steps.min()), float(np.median(steps)))


def test_a_clip_whose_only_loop_lands_where_it_starts_plays_on(tmp_path):
    """One walk take alone, at a threshold that keeps one transition: its graph is a single loop
    whose landing is where playback starts. The loop's landing is in the run the clip plays on
    from, which the search used to leave out (it counted only landings behind the current frame
    or in other clips): a dead end at once."""
    import tomli_w
    from conftest import SAMPLES

    from mlmg.construct.layers import build_multilayer
    from mlmg.project import load_project
    from mlmg.project.init import write_default_config

    folder = tmp_path / "one"
    folder.mkdir()
    (folder / "walk.bvh").write_bytes((SAMPLES / "dataset-1_walk_normal_001.bvh").read_bytes())
    [(path, config, _)] = write_default_config(folder, tmp_path / "one.toml")
    config["build"]["threshold"] = 1.05  # the walk's cleanest loop is 1.03, its next 1.19
    path.write_bytes(tomli_w.dumps(config).encode())
    graph = build_multilayer(load_project(path))
    body = graph.layers[graph.root_layer].graph
    assert body.transitions.rms.size == 1 and body.trans_dst[0] == 0  # the premise: one loop, onto node 0
    c = Controller(graph, seed=0)
    assert c.tracks[graph.root_layer].frame == body.node_frame[0]  # playback starts on that node
    run(c, 600)
    assert sum(li == graph.root_layer for _, li, _ in c.taken) >= 15  # 20 s of a loop of about 1 s


def test_a_return_that_cannot_meet_its_parent_blends_in_at_once(sample_graph):
    """Walking with the upper body talking, then WALK: the upper body comes back into the walk 54
    frames ahead of the body, too far for time-warp or a hop to meet it before the body loops. It
    blends in at once, rather than after return_seconds of trying, which the thesis' plain
    behaviour (no sync-blend) still does."""
    g = sample_graph
    upper = g.layer_index("Upper-Body")
    back, reasons = {}, {}
    for sync_blend in (True, False):
        c = Controller(g, start="walk_normal", frame=30, seed=0, settings=Settings(sync_blend=sync_blend))
        runner = ScriptRunner(c)
        runner.submit("WALK with Upper-Body TALK")
        while not (c.active(upper) and c.arrived(upper)):
            runner.step()
        start, begun = len(c.events), c.time
        runner.submit("WALK")
        while c.active(upper):
            n = len(c.events)
            runner.step()
            for e in c.events[n:]:
                if e.event == "forced-blend":
                    reasons[sync_blend] = e.detail
                    assert e.clip == g.clip_names[c.effective(g.root_layer)[0]]  # in the parent's clip
        back[sync_blend] = c.time - begun
        assert [e.detail for e in c.events[start:] if e.event == "release"] == ["blended into the parent"]
    assert reasons == {True: "cannot meet the parent before it leaves its clip", False: "not back within 3 s"}
    assert back[True] < 2.0 <= Settings().return_seconds < back[False]


def test_a_part_without_a_quick_way_to_its_target_blends_in_at_once(sample_graph):
    """Walking, Upper-Body guide_tired: the upper body's graph needs two transitions and 2.45 s to
    get there. With fade_in_seconds below that, the part plays guide_tired at once, blended in
    from the walk's upper body: its first frame is the walk's, within a millimetre or so, and it
    arrives when the blend is done. Off (inf), it takes the graph's way."""
    g = sample_graph
    upper = g.layer_index("Upper-Body")
    joints = list(GraphFeatures.of(g).layers[upper].joints)

    def run(settings: Settings) -> tuple[Controller, list[np.ndarray]]:
        c = Controller(g, start="walk_normal", frame=40, seed=0, settings=settings)
        c.request("Upper-Body", "guide_tired")
        poses = []
        for _ in range(int(4 * g.fps)):
            rot, trans = c.step()
            poses.append(forward_kinematics(g.skeleton, rot[None], trans[None])[1][0])
        return c, poses

    walking, walk_poses = run(Settings(fade_in_seconds=float("inf")))
    graph_way = [e for e in walking.events if e.layer == "Upper-Body" and e.event == "transition"]
    assert len(graph_way) >= 2 and not any(e.event == "fade-in" for e in walking.events)
    blended, poses = run(Settings(fade_in_seconds=2.0))
    faded = [e for e in blended.events if e.layer == "Upper-Body" and e.event in ("fade-in", "arrive", "transition")]
    assert [e.event for e in faded[:2]] == ["fade-in", "arrive"]
    start = round(faded[0].time * g.fps)
    length = int(faded[0].detail.split(" over ")[1].split(" frames")[0])
    assert g.window <= length <= 3 * g.window  # longer the larger the gap, as gentle as a transition at the threshold
    assert round(faded[1].time * g.fps) - start == length  # arrived once the blend is done
    assert blended.status()["Upper-Body"].clip == "guide_tired"
    # the body is the same in both runs until the fade: its first frame shows the walk's upper body
    first = np.abs(poses[start][joints] - walk_poses[start][joints]).max()
    assert first < 0.2  # cm: the part's own share of that frame is 1 - w(1 / 11), about 0.1 %


def test_a_part_released_while_blending_in_blends_back_out_from_where_it_got_to(sample_graph):
    """Released 4 frames into its blend-in, the part blends out from that same mix (no jump): its
    joints move no more from frame to frame across the release than during the blend-in, and it
    follows its parent again within a window."""
    g = sample_graph
    upper = g.layer_index("Upper-Body")
    joints = list(GraphFeatures.of(g).layers[upper].joints)
    c = Controller(g, start="walk_normal", frame=40, seed=0, settings=Settings(fade_in_seconds=0.1))
    c.request("Upper-Body", "guide_tired")
    poses = []
    for step in range(3 * g.window):
        if step == 4:
            assert c.status()["Upper-Body"].mode is Mode.FADE_IN
            assert c.release("Upper-Body").accepted
        rot, trans = c.step()
        poses.append(forward_kinematics(g.skeleton, rot[None], trans[None])[1][0][joints])
    moves = np.abs(np.diff(np.stack(poses), axis=0)).max(axis=(1, 2))  # moves[i]: frame i to i + 1
    assert moves[3] <= 1.5 * moves[:3].max()  # frame 3 (blending in) to 4 (the first blending out)
    assert [e.event for e in c.events if e.layer == "Upper-Body"][-2:] == ["fade-out", "release"]
    assert not c.active(upper)


def test_a_layer_that_arrived_stays_arrived_through_its_loops(sample_graph):
    """arrived() answers "is the request answered": a loop's blend back within the clip asked for
    does not take the answer back."""
    c = Controller(sample_graph, start="walk_normal", seed=0)
    upper = sample_graph.layer_index("Upper-Body")
    assert c.request(upper, "guide_normal").accepted
    for _ in range(int(5 * c.fps)):
        c.step()
        if c.arrived(upper):
            break
    else:
        pytest.fail("the upper body did not arrive within 5 s")
    arrived, loops = [], 0
    for _ in range(int(10 * c.fps)):
        c.step()
        arrived.append(c.arrived(upper))
        loops += c.status()["Upper-Body"].blending
    assert loops > 0 and all(arrived)


@pytest.mark.parametrize(
    "pair",
    ["return_seconds=nan", "return_seconds=-1", "request_timeout=-5", "keep_oms_bound=-inf", "loop_margin=nan",
     "min_loop_seconds=-1", "min_rate=1e-300", "max_rate=inf", "inertia_halflife=0", "fade_in_seconds=-inf"],
)
def test_every_number_setting_is_range_checked_like_the_config(pair: str):
    key = pair.split("=")[0]
    with pytest.raises(mlmg.errors.MlmgError, match=rf"setting '{re.escape(pair)}': {key} is .*, outside the allowed "
                                                    rf"range .*{key} <="):  # fmt: skip
        Settings().with_pairs([pair])
    edges = Settings().with_pairs(["fade_in_seconds=inf", "min_loop_seconds=0", "loop_margin=0", "min_rate=1"])
    assert (edges.fade_in_seconds, edges.min_loop_seconds, edges.min_rate) == (float("inf"), 0.0, 1.0)
