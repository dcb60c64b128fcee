"""Foot contacts on real clips, and foot locking: a planted toe does not move while its contact
holds, whatever the body above it does, and the knee stays in the clips' own range."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import mlmg
from mlmg.graph.feet import FootData
from mlmg.motion.feet import detect_contacts, find_legs, knee_angles
from mlmg.motion.skeleton import forward_kinematics
from mlmg.runtime.footlock import FootLock

SAMPLE = Path(__file__).resolve().parents[1] / "data" / "bandai-namco-1"


def _clip(kind: str) -> mlmg.Clip:
    return mlmg.load_bvh(SAMPLE / f"dataset-1_{kind}_001.bvh")


def test_legs_are_found_by_topology():
    clip = _clip("walk_normal")
    names = clip.skeleton.names
    legs = find_legs(clip.skeleton)
    assert sorted((names[leg.hip], names[leg.knee], names[leg.ankle], names[leg.toe]) for leg in legs) == [
        ("UpperLeg_L", "LowerLeg_L", "Foot_L", "Toes_L"),
        ("UpperLeg_R", "LowerLeg_R", "Foot_R", "Toes_R"),
    ]


@pytest.mark.parametrize("kind", ["bow_normal", "bye_normal", "guide_normal"])
def test_a_standing_clip_is_in_contact_almost_always(kind: str):
    clip = _clip(kind)
    contacts = detect_contacts(clip.positions(), clip.skeleton, find_legs(clip.skeleton), clip.fps)
    assert contacts.mean() > 0.95


@pytest.mark.parametrize("kind", ["run_happy", "run_proud", "run_tired"])
def test_a_run_has_flight_phases_and_never_both_feet_down(kind: str):
    clip = _clip(kind)
    contacts = detect_contacts(clip.positions(), clip.skeleton, find_legs(clip.skeleton), clip.fps)
    assert (~contacts.any(axis=1)).mean() > 0.1  # both feet off the ground (a walk: never)
    assert contacts.all(axis=1).mean() < 0.05
    assert (contacts.mean(axis=0) > 0.15).all()  # but each foot does touch down


def test_a_walk_alternates_with_short_double_support():
    clip = _clip("walk_normal")
    contacts = detect_contacts(clip.positions(), clip.skeleton, find_legs(clip.skeleton), clip.fps)
    assert 0.4 < contacts.mean() < 0.75
    assert (~contacts.any(axis=1)).mean() < 0.05
    assert contacts.all(axis=1).mean() < 0.3


def test_contacts_do_not_depend_on_units_or_frame_rate():
    clip = _clip("walk_normal")
    legs = find_legs(clip.skeleton)
    at_30 = detect_contacts(clip.positions(), clip.skeleton, legs, clip.fps)
    metres = mlmg.Skeleton(clip.skeleton.names, clip.skeleton.parents, clip.skeleton.offsets / 100,
                           clip.skeleton.channels, clip.skeleton.end_sites)
    in_metres = detect_contacts(clip.positions() / 100, metres, legs, clip.fps)
    np.testing.assert_array_equal(in_metres, at_30)
    # 120 fps by linear interpolation of the positions: the same contacts within a frame at 30
    p = clip.positions()
    t = np.arange((p.shape[0] - 1) * 4 + 1) / 4
    lo = np.floor(t).astype(int).clip(0, p.shape[0] - 2)
    w = (t - lo)[:, None, None]
    fine = p[lo] * (1 - w) + p[lo + 1] * w
    at_120 = detect_contacts(fine, clip.skeleton, legs, clip.fps * 4)[::4]
    assert (at_120 != at_30).mean() < 0.05


def _at_reach_limit(knee: np.ndarray, knee_range: np.ndarray) -> np.ndarray:
    """(frames - 1,) a step of one leg whose knee is at one of the clips' limits on either of its
    two frames: the IK's reach ends there, and a toe held short of its pin catches up the frame after."""
    limit = np.isclose(knee, knee_range[0], atol=1e-3) | np.isclose(knee, knee_range[1], atol=1e-3)
    return limit[1:] | limit[:-1]


def test_a_locked_toe_stays_put_while_the_body_slides():
    clip = _clip("walk_normal")
    sk = clip.skeleton
    feet = FootData.from_clips(sk, [clip])
    lock = FootLock(sk, feet.knee_range, clip.fps)
    rot, trans = clip.rotations.copy(), clip.translations.copy()
    trans[:, sk.pelvis(), 0] += 3.0 * np.sin(np.arange(clip.n_frames) * 0.3)  # a sideways wobble
    for f in range(clip.n_frames):
        lock.apply(rot[f], trans[f], feet.contact(0, f), True)  # a disturbance, as a blend makes
    _, locked = forward_kinematics(sk, rot, trans)
    _, loose = forward_kinematics(sk, clip.rotations, trans)
    angles = knee_angles(locked, feet.legs)
    for i, leg in enumerate(feet.legs):
        # the toe's ground position (x, z) is held (its height is the motion's own), but where the
        # straight leg cannot reach it
        held = feet.contacts[1:, i] & feet.contacts[:-1, i]
        reach = held & ~_at_reach_limit(angles[:, i], feet.knee_range[i])
        moved = np.linalg.norm(np.diff(locked[:, leg.toe][:, [0, 2]], axis=0), axis=1)
        loose_moved = np.linalg.norm(np.diff(loose[:, leg.toe][:, [0, 2]], axis=0), axis=1)
        # (measured: 78 % of the held steps or more within reach)
        assert reach.sum() > 0.7 * held.sum() and moved[reach].max() < 1e-6 and loose_moved[held].mean() > 0.3
    assert (angles >= feet.knee_range[:, 0] - 1e-9).all() and (angles <= feet.knee_range[:, 1] + 1e-9).all()


def test_a_released_foot_rejoins_the_motion_smoothly():
    """A released pull goes to a spring with its velocity: the toe leaves its pin from rest, not at
    the motion's speed, and is back on the motion when the release is over; a touch-down during a
    release pins the toe where it is shown (what is left is held, then let go at the next lift)."""
    clip = _clip("walk_normal")
    sk = clip.skeleton
    feet = FootData.from_clips(sk, [clip])
    i, leg = 0, feet.legs[0]
    lift = int(np.flatnonzero(feet.contacts[:-1, i] & ~feet.contacts[1:, i])[0] + 1)
    land = lift + int(np.argmax(feet.contacts[lift:, i]))  # the next touch-down
    drift = np.linspace(0, 20, clip.n_frames)  # the body drifts 20 cm over the clip
    for touches_down in (False, True):
        lock = FootLock(sk, feet.knee_range, clip.fps, release_seconds=0.2)
        rot, trans = clip.rotations.copy(), clip.translations.copy()
        trans[:, sk.pelvis(), 0] += drift
        lengths = []
        for f in range(clip.n_frames):
            contact = feet.contact(0, f) if touches_down or f < lift else np.zeros(len(feet.legs), dtype=bool)
            lock.apply(rot[f], trans[f], contact, True)  # a disturbance, as a blend makes
            lengths.append(lock.state[i, 11])
        _, locked = forward_kinematics(sk, rot, trans)
        _, loose = forward_kinematics(sk, clip.rotations, trans)
        shown_step = np.linalg.norm(np.diff(locked[:, leg.toe][:, [0, 2]], axis=0), axis=1)
        raw_step = np.linalg.norm(np.diff(loose[:, leg.toe][:, [0, 2]], axis=0), axis=1)
        gap = np.linalg.norm(locked[:, leg.toe] - loose[:, leg.toe], axis=1)
        length = int(lengths[lift])
        assert gap[lift] > 1.0 and shown_step[lift - 1] < 1e-6  # a pull worth letting go, from a pin
        assert shown_step[lift] < 0.7 * raw_step[lift]  # the toe starts from rest (measured: 0.62)
        if touches_down:
            assert land < lift + length and gap[land] > 0.1  # a release cut short ...
            assert shown_step[land - 1] < raw_step[land - 1] + 1e-9 and shown_step[land] < 1e-6  # ... holds
        else:
            assert gap[lift + length] < 1e-6 and gap[lift + length - 1] > 1e-6  # back on the motion


def play_walks(graph, foot_lock: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A walk to another walk and back, five times (many blends on planted feet): world
    positions, the contacts and whether each frame is blended."""
    from mlmg.runtime.controller import Controller, Settings, compose

    c = Controller(graph, start="walk_normal", seed=3, settings=Settings(foot_lock=foot_lock))
    poses, contacts, blending = [], [], []
    for f in range(600):
        if f % 120 == 0:
            c.request("Full-Body", ["walk_proud", "walk_normal"][f // 120 % 2])
        poses.append(c.step())
        contacts.append(np.stack(compose.foot_contacts(c.state)))
        blending.append(c.state.tracks[graph.root_layer].blend is not None)
    _, world = forward_kinematics(graph.skeleton, np.stack([r for r, _ in poses]), np.stack([t for _, t in poses]))
    return world, np.array(contacts), np.array(blending)


def test_planted_toes_hold_through_the_controllers_transitions(sample_graph):
    g = sample_graph
    world, contacts, blending = play_walks(g, foot_lock=True)
    free, _, _ = play_walks(g, foot_lock=False)  # the same path: locking only post-processes poses
    assert blending.sum() > 5 * g.window
    # a toe is pinned from a blended frame in contact (or a touch-down in a blend) until it lifts
    # on both sides of the blend
    shown, other = contacts[:, 0], contacts[:, 1]
    pinned = np.zeros_like(shown)
    for f in range(shown.shape[0]):
        before = pinned[f - 1] if f else np.zeros_like(shown[f])
        pinned[f] = (shown[f] & (blending[f] | before)) | (before & other[f])
    knees = knee_angles(world, g.feet.legs)
    for i, leg in enumerate(g.feet.legs):
        still = pinned[1:, i] & pinned[:-1, i]
        slide = np.linalg.norm(np.diff(world[:, leg.toe][:, [0, 2]], axis=0), axis=1)  # on the ground
        free_slide = np.linalg.norm(np.diff(free[:, leg.toe][:, [0, 2]], axis=0), axis=1)
        # a pinned toe only moves when the leg is at the end of its reach (the clips' knee limits)
        at_limit = _at_reach_limit(knees[:, i], g.feet.knee_range[i])
        assert still.sum() > 20 and not (still & (slide > 1e-6) & ~at_limit).any()
        # and together they slide far less than the same toes unlocked (measured: 18 % and 0 %)
        assert slide[still].sum() < 0.25 * free_slide[still].sum()


def test_plot_feet_draws_each_leg_and_refuses_a_legless_clip(tmp_path: Path):
    from typer.testing import CliRunner

    from mlmg.apps.cli import app

    out = tmp_path / "feet.png"
    result = CliRunner().invoke(app, ["plot", "feet", str(SAMPLE / "dataset-1_walk_normal_001.bvh"), "-o", str(out)])
    assert result.exit_code == 0, result.output
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 20_000
    legless = tmp_path / "stick.bvh"
    legless.write_text(
        "HIERARCHY\nROOT A\n{\nOFFSET 0 0 0\nCHANNELS 3 Xposition Yposition Zposition\nJOINT B\n{\nOFFSET 0 1 0\n"
        "CHANNELS 1 Zrotation\nEnd Site\n{\nOFFSET 0 1 0\n}\n}\n}\n"
        "MOTION\nFrames: 2\nFrame Time: 0.1\n0 0 0 0\n0 0 0 0\n"
    )
    result = CliRunner().invoke(app, ["plot", "feet", str(legless), "-o", str(out)])
    assert result.exit_code == 2 and "no legs found" in result.output


def test_outside_blends_the_lock_leaves_the_capture_alone():
    """A clip played with no blend keeps its own feet (the pin would gather the capture's small
    slide and release it at lift-off: more skating, not less); a blend begun while a foot is
    planted pins it from that frame on, until the foot lifts."""
    clip = _clip("walk_normal")
    sk = clip.skeleton
    feet = FootData.from_clips(sk, [clip])
    lock = FootLock(sk, feet.knee_range, clip.fps)
    rot, trans = clip.rotations.copy(), clip.translations.copy()
    for f in range(clip.n_frames):
        lock.apply(rot[f], trans[f], feet.contact(0, f), False)
    assert np.array_equal(rot, clip.rotations) and np.array_equal(trans, clip.translations)
    i, leg = 0, feet.legs[0]
    planted = np.flatnonzero(feet.contacts[:, i])
    start = int(planted[np.flatnonzero(np.diff(planted) == 1)[0]])  # a frame planted, and the next too
    end = start + int(np.argmin(feet.contacts[start:, i]))  # its lift-off
    rot, trans = clip.rotations.copy(), clip.translations.copy()
    trans[:, sk.pelvis(), 0] += np.linspace(0, 20, clip.n_frames)
    for f in range(clip.n_frames):
        lock.apply(rot[f], trans[f], feet.contact(0, f), f == start)  # a one-frame "blend" at start
    _, locked = forward_kinematics(sk, rot, trans)
    held = np.linalg.norm(locked[start + 1 : end, leg.toe][:, [0, 2]] - locked[start, leg.toe][[0, 2]], axis=1)
    assert end - start > 2 and held.max() < 1e-6


def _run_then_bow(graph, foot_lock: bool) -> np.ndarray:
    """World positions of RUN for 200 frames from walk_normal, then BOW for 200."""
    from mlmg.runtime.controller import Controller, Settings
    from mlmg.script.runner import ScriptRunner

    runner = ScriptRunner(Controller(graph, start="walk_normal", seed=1, settings=Settings(foot_lock=foot_lock)))
    poses = []
    for f in range(400):
        if f % 200 == 0:
            runner.submit(["RUN", "BOW"][f // 200])
        runner.step()
        poses.append(runner.controller.pose())
    _, world = forward_kinematics(graph.skeleton, np.stack([r for r, _ in poses]), np.stack([t for _, t in poses]))
    return world


def test_a_stance_the_leg_cannot_reach_from_its_pin_stands_on_the_floor(sample_graph):
    """From a run into a bow, the right toe pinned where the run planted it is out of the standing
    leg's reach for the whole bow: the lock used to stretch the leg towards it and hold the foot
    off the floor (the ankle 13 cm, the toe 6 cm) for 6 s. The pin is let go (footlock.REACH_PATIENCE): 3 s into the bow
    both toes are as high as the bow has them (the left one held, within reach, 13 cm from the
    bow's spot: a pin that holds), and the right one stands on the bow's own spot."""
    g = sample_graph
    locked, free = _run_then_bow(g, True), _run_then_bow(g, False)
    planted = detect_contacts(free, g.skeleton, g.feet.legs, g.fps)
    bowing = np.arange(400) >= 200 + 3 * int(g.fps)
    gaps = []
    for i, leg in enumerate(g.feet.legs):
        standing = bowing & planted[:, i]
        assert standing.sum() > 100
        lift = locked[standing, leg.toe, 1] - free[standing, leg.toe, 1]
        assert np.abs(lift).max() < 0.01, f"{g.skeleton.names[leg.toe]} is held {lift.max():.1f} off the floor"
        gaps.append(np.linalg.norm(locked[standing, leg.toe][:, [0, 2]] - free[standing, leg.toe][:, [0, 2]], axis=1))
    assert min(gap.max() for gap in gaps) < 1e-6 < max(gap.min() for gap in gaps)
