"""A transition's cross-fade lasts as long as its gap and the pace of the motions it joins ask
(blend_length): longer in still motion, one window in vigorous motion, never mixing a planted
foot with a swinging one for longer, and ending where the window ends, so arrivals hold."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numpy as np
import pytest

from mlmg.apps.synthesis import run_script
from mlmg.runtime.controller import Controller, Settings
from mlmg.runtime.controller.features import GraphFeatures
from mlmg.script import parse_script
from mlmg.script.runner import ScriptRunner

WINDOW_ONLY = Settings(adaptive_blends=False)


def steps_until(runner: ScriptRunner, done: Callable[[], bool], seconds: float = 10.0) -> None:
    """Step until ``done()``, failing the test if that takes longer than ``seconds`` of motion."""
    for _ in range(int(seconds * runner.controller.fps)):
        if done():
            return
        runner.step()
    pytest.fail(f"not done within {seconds:g} s")


def kind(name: str) -> str:
    return name.split("_")[0]


def test_still_motion_blends_longer_than_locomotion(sample_graph):
    """On the whole-body graph, nearly every transition between the sample's standing clips starts
    its blend early; most between its walks and runs keep the window."""
    g = sample_graph
    leads = GraphFeatures.of(g).blend_lengths
    table = g.layers[g.root_layer].graph.transitions
    names = g.clip_names
    moving, standing = [], []
    for e in range(table.src_clip.size):
        pair = {kind(names[table.src_clip[e]]), kind(names[table.dst_clip[e]])}
        if pair <= {"walk", "run"}:
            moving.append(leads.lead(g.root_layer, e))
        elif pair <= {"bow", "guide", "respond", "call"}:
            standing.append(leads.lead(g.root_layer, e))
    assert len(moving) > 500 and len(standing) > 50
    assert np.median(moving) == 0 and np.mean(np.array(moving) > 0) < 0.5
    assert np.mean(np.array(standing) > 0) > 0.9 and np.median(standing) >= g.window


def test_a_whole_body_lead_never_mixes_a_planted_foot_with_a_swinging_one(sample_graph):
    g = sample_graph
    leads = GraphFeatures.of(g).blend_lengths
    table = g.layers[g.root_layer].graph.transitions
    feet = g.feet
    checked = 0
    for e in range(table.src_clip.size):
        lead = leads.lead(g.root_layer, e)
        if lead == 0:
            continue
        i, j = int(table.src_frame[e]), int(table.dst_frame[e])
        before = np.arange(1, lead + 1)
        src = feet.contacts[feet.starts[table.src_clip[e]] + i - before]
        dst = feet.contacts[feet.starts[table.dst_clip[e]] + np.maximum(j - before, 0)]
        np.testing.assert_array_equal(src, dst)
        assert lead <= i
        checked += 1
    assert checked > 100


def test_a_longer_blend_starts_earlier_and_arrives_when_the_window_would(sample_graph):
    """The upper body's walk -> guide transition (still arms against swinging ones) starts its
    blend early; the part arrives on the same frame as with one-window blends."""

    def played(settings: Settings) -> tuple[dict[str, float], Controller]:
        c = Controller(sample_graph, start="walk_normal", seed=0, settings=settings)
        assert c.request("Upper-Body", "guide_normal").accepted
        for _ in range(45):
            c.step()
        return {e.event: e.time for e in c.events if e.layer == "Upper-Body"}, c

    window, plain = played(WINDOW_ONLY)
    adaptive, c = played(Settings())
    assert adaptive["arrive"] == window["arrive"]
    lead = c.taken_frames[0] - c.window
    assert lead > 0 and plain.taken_frames == [c.window]
    assert adaptive["transition"] == pytest.approx(window["transition"] - lead / sample_graph.fps, abs=1e-3)


def test_longer_blends_pop_less_in_still_motion(sample_graph):
    """Standing with the upper body talking, the same transitions blended longer: inside the
    blends, the velocity jump against the motion beside them falls (one-window blends there show
    as pops, 2.4x the motion beside). The upper body waits for the whole body here (early_children
    off), so both runs take the same transitions and land on the same frames."""
    script = parse_script("IDLE with Upper-Body TALK for 12 sec")
    arms = {"window": replace(WINDOW_ONLY, early_children=False), "adaptive": Settings(early_children=False)}
    runs = {name: run_script(sample_graph, script, start="bow_normal", seed=0, settings=s) for name, s in arms.items()}

    def transitions(run, layer: str) -> list[str]:  # noqa: ANN001 - where each lands, and its RMS
        return [e["detail"].split(", blended over")[0] for e in run.events
                if e["event"] == "transition" and e["layer"] == layer]  # fmt: skip

    for layer in ("Full-Body", "Upper-Body"):  # a blend that starts earlier may fit in before the run ends
        window, adaptive = transitions(runs["window"], layer), transitions(runs["adaptive"], layer)
        assert len(window) >= 3 and adaptive[: len(window)] == window and len(adaptive) - len(window) <= 1
    assert any("blended over" in e["detail"] for e in runs["adaptive"].events if e["event"] == "transition")
    ratio = {n: r.metrics.velocity_jump_in_blends / r.metrics.velocity_jump_around_blends for n, r in runs.items()}
    assert ratio["window"] > 2.0
    assert ratio["adaptive"] < 0.7 * ratio["window"]


def test_a_returning_part_blends_over_one_window(sample_graph):
    """Rule 2's way back takes no lead: until its transition's window a returning part may still
    blend into its parent at once (sync_blend). walk_happy's upper body waves, then goes back to
    the walk through transitions that, played forward, would blend longer."""
    g = sample_graph
    upper = g.layer_index("Upper-Body")
    c = Controller(g, start="walk_happy", seed=0)
    runner = ScriptRunner(c)
    runner.submit("WALK with Upper-Body WAVE")
    runner.step()  # the request goes out
    steps_until(runner, lambda: c.arrived(upper))
    asked = c.n_steps
    runner.submit("WALK")
    runner.step()
    steps_until(runner, lambda: not c.active(upper))
    back = [(e, n) for (s, li, e), n in zip(c.taken, c.taken_frames, strict=True) if li == upper and s >= asked]
    leads = GraphFeatures.of(g).blend_lengths
    assert len(back) >= 2
    assert all(n == g.window for _, n in back)
    assert any(leads.lead(upper, e) > 0 for e, _ in back)
