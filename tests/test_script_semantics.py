"""Motion Script meaning on the sample graph (docs/architecture.md): where each term goes, the
errors, scripts played on the controller, the thesis' test tables (figs. 6.13 and 6.15) and a fuzz
test of parser + resolver."""

from __future__ import annotations

import contextlib

import pytest
from fuzzing import budget
from hypothesis import given
from hypothesis import strategies as st
from typer.testing import CliRunner

from mlmg.apps.cli import app
from mlmg.apps.synthesis import run_script
from mlmg.errors import ScriptError
from mlmg.runtime.controller import Controller, LayerStatus, Mode, Settings
from mlmg.script import parse_command, parse_script
from mlmg.script.resolver import Resolution, Resolver
from mlmg.script.runner import ScriptRunner

LAYERS = ("Full-Body", "Upper-Body", "Left-Arm", "Right-Arm")


@pytest.fixture(scope="module")
def resolver(sample_graph) -> Resolver:
    return Resolver(sample_graph)


def resolve(resolver: Resolver, text: str) -> Resolution:
    return resolver.resolve(parse_command(text))


def placed(resolver: Resolver, text: str) -> dict[str, tuple[str, ...]]:
    """Layer name -> the words placed there, for a command."""
    graph = resolver.graph
    return {graph.layers[a.layer].name: tuple(t.word for t in a.terms) for a in resolve(resolver, text).assignments}


def error(resolver: Resolver, text: str) -> str:
    with pytest.raises(ScriptError) as info:
        resolve(resolver, text)
    return str(info.value)


def layer_tags(graph, layer: str, clip: int | str) -> set[str]:
    """The tags ``clip`` carries on ``layer``, plus its name: what a term on that layer matches."""
    c = clip if isinstance(clip, int) else graph.clip_index(clip)
    return {t.upper() for t in graph.layers[graph.layer_index(layer)].tags[c]} | {graph.clip_names[c].upper()}


def carries(resolution: Resolution, graph) -> None:
    """Every clip a term was given carries every word of the term on that layer."""
    for a in resolution.assignments:
        name = graph.layers[a.layer].name
        for c in a.clips:
            assert {t.word.upper() for t in a.terms} <= layer_tags(graph, name, c), (name, graph.clip_names[c])


# --- where a term goes -------------------------------------------------------------------------


def test_root_first_then_sent_down_and_the_root_keeps_its_motion(sample_graph, resolver):
    # BOW is a tag of the root and of every child: the root has it, so it stays there
    assert placed(resolver, "BOW") == {"Full-Body": ("BOW",)}
    # TALK is only an Upper-Body tag: sent down, and the root is not asked for anything
    talk = resolve(resolver, "TALK")
    assert placed(resolver, "TALK") == {"Upper-Body": ("TALK",)}
    assert "sent down to Upper-Body" in talk.assignments[0].why
    assert sample_graph.root_layer not in talk.releases
    carries(talk, sample_graph)
    # SWING_ARM lives two graphs down
    assert placed(resolver, "SWING_ARM") == {"Left-Arm": ("SWING_ARM",)}

    runner = ScriptRunner(Controller(sample_graph, start="walk_normal", seed=0))
    before = len(runner.controller.events)
    runner.submit(talk.command)
    upper = sample_graph.layer_index("Upper-Body")
    for _ in range(300):
        runner.step()
        if runner.controller.arrived(upper):
            break
    else:
        pytest.fail("Upper-Body never arrived")
    status = runner.controller.status()
    assert "TALK" in layer_tags(sample_graph, "Upper-Body", status["Upper-Body"].clip)
    assert status["Full-Body"].clip == "walk_normal"  # the parent kept its motion
    assert not [e for e in runner.controller.events[before:] if e.layer == "Full-Body" and e.event == "request"]


def test_names_and_tags_match_in_any_case(resolver):
    assert placed(resolver, "idle") == {"Full-Body": ("idle",)}
    assert placed(resolver, "walk with upper-body talk") == {"Full-Body": ("walk",), "Upper-Body": ("talk",)}
    assert placed(resolver, "WALK_NORMAL") == {"Full-Body": ("WALK_NORMAL",)}


def test_a_named_graph_never_sends_down(resolver):
    message = error(resolver, "Full-Body TALK")
    assert "'TALK' is not a motion of Full-Body" in message and "Upper-Body" in message
    assert "\n  Full-Body TALK\n            ^" in message  # the caret is under the word
    message = error(resolver, "Upper-Body SWING_ARM")
    assert "not a motion of Upper-Body" in message and "Left-Arm" in message and "Right-Arm" in message


def test_with_chains_down_to_three_layers(sample_graph, resolver):
    text = "WALK with Upper-Body WAVE with Left-Arm WAVE"
    resolution = resolve(resolver, text)
    assert placed(resolver, text) == {"Full-Body": ("WALK",), "Upper-Body": ("WAVE",), "Left-Arm": ("WAVE",)}
    assert [sample_graph.layers[li].name for li in resolution.releases] == ["Right-Arm"]
    carries(resolution, sample_graph)
    # a bare term after `with` is looked for below the previous one, nearest first
    assert placed(resolver, "WALK with TALK") == {"Full-Body": ("WALK",), "Upper-Body": ("TALK",)}
    assert placed(resolver, "WALK with SWING_ARM") == {"Full-Body": ("WALK",), "Left-Arm": ("SWING_ARM",)}
    assert "cannot be used below Upper-Body" in error(resolver, "Upper-Body TALK with Full-Body WALK")
    assert "no graph below Left-Arm" in error(resolver, "WALK with Upper-Body TALK with Left-Arm WAVE with WAVE")

    runner = ScriptRunner(Controller(sample_graph, start="walk_normal", seed=1))
    runner.run([resolution], tail_seconds=0.0, limit_seconds=30.0)
    assert runner.done_with_current() and not runner.problems
    expected = {"Full-Body": "WALK", "Upper-Body": "WAVE", "Left-Arm": "WAVE"}
    check_layers(sample_graph, runner.controller.status(), expected, text)


def test_sub_names_the_next_layer_down(resolver):
    assert placed(resolver, "WALK with Sub SWING_HAND") == {"Full-Body": ("WALK",), "Upper-Body": ("SWING_HAND",)}
    assert placed(resolver, "WALK with Upper-Body WAVE with sub WAVE") == {
        "Full-Body": ("WALK",),
        "Upper-Body": ("WAVE",),
        "Left-Arm": ("WAVE",),
    }
    assert "nothing comes before it" in error(resolver, "Sub TALK")
    assert "no graph below Left-Arm" in error(resolver, "Left-Arm WAVE with Sub WAVE")
    # Sub never sends further down: SWING_ARM is not an Upper-Body motion
    assert "not a motion of Upper-Body" in error(resolver, "WALK with Sub SWING_ARM")


def test_and_finds_one_motion_with_both_tags(sample_graph, resolver):
    resolution = resolve(resolver, "WALK and HAPPY")
    (a,) = resolution.assignments
    assert sample_graph.layers[a.layer].name == "Full-Body"
    assert [sample_graph.clip_names[c] for c in a.clips] == ["walk_happy"]
    assert "one motion of Full-Body has WALK and HAPPY" in a.why
    assert placed(resolver, "IDLE and TIRED and GUIDE") == {"Full-Body": ("IDLE", "TIRED", "GUIDE")}


def test_and_otherwise_splits_over_nested_graphs(sample_graph, resolver):
    resolution = resolve(resolver, "TALK and IDLE")
    assert placed(resolver, "TALK and IDLE") == {"Full-Body": ("IDLE",), "Upper-Body": ("TALK",)}
    assert "split" in resolution.assignments[1].why and "below Full-Body" in resolution.assignments[1].why
    carries(resolution, sample_graph)
    three = resolve(resolver, "TALK and WAVE and BOW")
    assert placed(resolver, "TALK and WAVE and BOW") == {
        "Full-Body": ("BOW",),
        "Upper-Body": ("TALK",),
        "Left-Arm": ("WAVE",),
    }
    assert "below Upper-Body" in three.assignments[2].why
    # siblings are not nested: two arms cannot split an `and`
    assert "cannot be used below Left-Arm" in error(resolver, "Left-Arm WAVE and Right-Arm WAVE")
    # more terms than nested graphs: refused at once, not after trying every order
    message = error(resolver, " and ".join(["TALK", "WAVE", "BOW", "SWING_ARM", "POINT", "CALL", "GESTURE"] * 3))
    assert "21 nested graphs (there are 3 here)" in message


def test_unknown_words_get_close_matches(resolver):
    assert "unknown motion 'WALKK'" in (m := error(resolver, "WALKK")) and "did you mean WALK" in m
    assert "did you mean walk_normal" in error(resolver, "walk_norml")
    message = error(resolver, "walk with Upper-Body TALKK")
    assert "no clip name or tag in Upper-Body; did you mean TALK?" in message
    assert "\n  walk with Upper-Body TALKK\n                       ^" in message  # under the word
    # close matches come from the graphs searched: WALK is no Upper-Body motion, so not offered
    assert "in Upper-Body; did you mean TALK?\n" in error(resolver, "Upper-Body WALKK")
    message = error(resolver, "Uper-Body TALK")
    assert "no graph named 'Uper-Body'; did you mean Upper-Body" in message
    assert "\n  Uper-Body TALK\n  ^" in message
    assert "did you mean" not in error(resolver, "XYZZY")


def test_rule_one_is_reported_before_anything_plays(sample_graph, resolver):
    # respond_normal is the only RESPOND clip, and it is not in the Left-Arm graph
    message = error(resolver, "RESPOND with Left-Arm WAVE")
    assert "rule 1" in message and "respond_normal" in message and "Left-Arm" in message
    # the parent's candidates are narrowed to those the child can take over from, with a note
    narrowed = resolve(resolver, "TALK with Left-Arm POINT")
    upper = narrowed.assignments[0]
    assert "respond_normal" not in {sample_graph.clip_names[c] for c in upper.clips}
    assert any("rule 1" in n and "respond_normal" in n for n in narrowed.notes)
    # across lines: a child-only line takes over from what the line before left playing
    runner = ScriptRunner(Controller(sample_graph, start="walk_normal", seed=0))
    with pytest.raises(ScriptError) as info:
        runner.resolve_script(parse_script("RESPOND for 2 sec\nLeft-Arm WAVE\n"))
    assert "line 2: column 1: rule 1: Left-Arm takes over from Upper-Body" in str(info.value)
    assert "respond_normal (set by line 1)" in str(info.value)
    assert runner.controller.n_steps == 0 and not runner.rotations
    # ... or from what plays now, for the first line
    runner = ScriptRunner(Controller(sample_graph, start="respond_normal", seed=0))
    with pytest.raises(ScriptError, match=r"respond_normal \(playing now\)"):
        runner.resolve_script(parse_script("Left-Arm WAVE"))
    # but a parent that may show a clip the child has is left to the controller
    ok = ScriptRunner(Controller(sample_graph, start="walk_normal", seed=0))
    assert len(ok.resolve_script(parse_script("TALK\nLeft-Arm WAVE\nIDLE\nLeft-Arm WAVE"))) == 4


def test_every_bad_line_is_listed_before_anything_plays(sample_graph):
    script = parse_script(
        "# a script with four bad lines among good ones\n"
        "WALK for 2 sec\n"
        "WALKK for 1 sec\n"
        "Full-Body TALK\n"
        "WALK with Upper-Body TALK\n"
        "RESPOND with Left-Arm WAVE\n"
        "Uper-Body WAVE\n"
        "IDLE\n",
        source="bad.ms",
    )
    with pytest.raises(ScriptError) as info:
        run_script(sample_graph, script, start="walk_normal")
    message = str(info.value)
    assert message.startswith("bad.ms: 4 line(s) cannot be played:")
    for line, what in [(3, "WALKK"), (4, "Full-Body"), (6, "rule 1"), (7, "Uper-Body")]:
        assert f"\nline {line}: column" in message and what in message
    assert "line 2:" not in message and "line 5:" not in message and "line 8:" not in message


def test_for_holds_once_the_target_is_reached(sample_graph):
    script = parse_script("WALK for 2 sec\nWALK with Upper-Body TALK for 3 sec\nIDLE for 1 sec\n")
    controller = Controller(sample_graph, start="bye_normal", seed=0)  # far from WALK: the path takes time
    runner = ScriptRunner(controller)
    runner.run(runner.resolve_script(script), tail_seconds=0.0)
    events = controller.events
    starts = [e.time for e in events if e.layer == "Full-Body" and e.event == "request"]
    assert len(starts) == 3

    def arrival(start: float, end: float, layers: tuple[str, ...]) -> float:
        return max(
            min(e.time for e in events if e.layer == layer and e.event == "arrive" and start <= e.time < end)
            for layer in layers
        )

    first = arrival(starts[0], starts[1], ("Full-Body",))
    assert first > 0.2  # the walk had to be reached first ...
    assert first + 2.0 <= starts[1] + 1e-9 <= first + 3.0  # ... and was then held for 2 s
    second = arrival(starts[1], starts[2], ("Full-Body", "Upper-Body"))
    assert second + 3.0 <= starts[2] + 1e-9 <= second + 4.0
    third = arrival(starts[2], 1e9, ("Full-Body",))
    assert third + 1.0 <= controller.time + 1e-9
    assert not runner.problems


def test_a_request_refused_later_is_reported_and_the_script_moves_on(sample_graph):
    """Upper-Body cannot take over from guide_happy past frame 34 (its graph's last node in that
    clip), so the queued request is refused once no path has come in time. The runner learns it
    from the request's outcome, not from the run log, which here keeps only its newest two events.
    (With fade_in_seconds, the default, the part would blend into bye_happy at once instead.)"""
    settings = Settings(request_timeout=0.3, fade_in_seconds=float("inf"))
    controller = Controller(sample_graph, start="guide_happy", frame=35, seed=0, event_limit=2, settings=settings)
    runner = ScriptRunner(controller)
    resolutions = runner.resolve_script(parse_script("Upper-Body bye_happy\nWALK\n"))
    runner.run(resolutions, tail_seconds=0.0, limit_seconds=20.0)
    assert runner.problems == ["Upper-Body bye_happy: Upper-Body: no path to the target in time"]
    assert runner.current is not None and runner.current.resolution is resolutions[1]
    assert runner.done_with_current() and controller.time < 20.0
    assert "WALK" in layer_tags(sample_graph, "Full-Body", controller.status()["Full-Body"].clip)


def test_explain_cli(sample_graph_path):
    cli = CliRunner()
    result = cli.invoke(app, ["explain", str(sample_graph_path), "WALK and WAVE"])
    assert result.exit_code == 0, result.output
    assert "WALK and WAVE" in result.output and "why:" in result.output
    assert "WALK -> Full-Body" in result.output and "WAVE -> Upper-Body" in result.output
    assert "Left-Arm: handed back" in result.output
    # the issue's own example: no motion walks and waves bye at once, so the two are split
    result = cli.invoke(app, ["explain", str(sample_graph_path), "WALK and BYE"])
    assert result.exit_code == 0, result.output
    assert "WALK -> Full-Body" in result.output and "BYE -> Upper-Body" in result.output
    result = cli.invoke(app, ["explain", str(sample_graph_path), "TALK and IDLE"])
    assert result.exit_code == 0
    assert "IDLE -> Full-Body" in result.output and "TALK -> Upper-Body" in result.output
    assert "split" in result.output
    result = cli.invoke(app, ["explain", str(sample_graph_path), "WALK with Upper-Body TALK for 4 sec"])
    assert "holds for 4 s once every part has arrived" in result.output
    result = cli.invoke(app, ["explain", str(sample_graph_path), "Full-Body TALK"])
    assert result.exit_code == 2
    result = cli.invoke(app, ["run", str(sample_graph_path), "-c", "RESPOND", "-c", "Left-Arm WAVE", "-o", "never.bvh"])
    assert result.exit_code == 2


# --- the thesis' test tables -------------------------------------------------------------------

# fig. 6.13: one command each, from a walk; the layers the command names and the tag each must show
FIG_6_13 = [
    ("IDLE", {"Full-Body": "IDLE"}),
    ("WALK", {"Full-Body": "WALK"}),
    ("Upper-Body TALK", {"Full-Body": "WALK", "Upper-Body": "TALK"}),  # the root keeps walking
    ("WALK with Upper-Body TALK", {"Full-Body": "WALK", "Upper-Body": "TALK"}),
    ("TALK and IDLE", {"Full-Body": "IDLE", "Upper-Body": "TALK"}),
]

# fig. 6.15: continuous scripts; after each line, the tag each layer shows (others follow their parent)
FIG_6_15 = {
    "a": [
        ("WALK for 4 sec", {"Full-Body": "WALK"}),
        ("WALK with Upper-Body TALK for 4 sec", {"Full-Body": "WALK", "Upper-Body": "TALK"}),
        ("IDLE for 3 sec", {"Full-Body": "IDLE"}),
    ],
    "b": [
        ("IDLE for 3 sec", {"Full-Body": "IDLE"}),
        ("TALK and IDLE for 4 sec", {"Full-Body": "IDLE", "Upper-Body": "TALK"}),
        ("WALK with Upper-Body WAVE for 4 sec", {"Full-Body": "WALK", "Upper-Body": "WAVE"}),
        ("WALK for 3 sec", {"Full-Body": "WALK"}),
    ],
}


def check_layers(graph, status: dict[str, LayerStatus], expected: dict[str, str], where: str) -> None:
    """Every named layer shows a clip with the expected tag on that layer (its own, or its
    parent's when that already has it); every other child follows its parent."""
    for layer in LAYERS:
        if layer in expected:
            clip = status[layer].clip
            assert expected[layer] in layer_tags(graph, layer, clip), (where, layer, clip)
        else:
            assert status[layer].mode is Mode.FOLLOW, (where, layer, status[layer])


@pytest.mark.parametrize(("text", "expected"), FIG_6_13, ids=[t for t, _ in FIG_6_13])
def test_fig_6_13(sample_graph, resolver, text, expected):
    resolution = resolve(resolver, text)
    carries(resolution, sample_graph)
    assert set(placed(resolver, text)) == set(expected) - ({"Full-Body"} if text == "Upper-Body TALK" else set())
    runner = ScriptRunner(Controller(sample_graph, start="walk_normal", seed=0))
    runner.run(runner.resolve_script(parse_script(text)), tail_seconds=0.0, limit_seconds=30.0)
    assert runner.done_with_current() and not runner.problems
    check_layers(sample_graph, runner.controller.status(), expected, text)


Statuses = dict[str, LayerStatus]


def play_continuously(graph, lines: list[str]) -> tuple[ScriptRunner, list[Statuses], list[float], list[float]]:
    """Run a script as `mlmg run` does; per line: the status once every part has arrived and
    every layer it does not name is back with its parent, when that was, and when it started."""
    runner = ScriptRunner(Controller(graph, start="walk_normal", seed=0))
    resolutions = runner.resolve_script(parse_script("\n".join(lines)))
    at_arrival: list[Statuses] = []
    arrived: list[float] = []
    started = [0.0]
    runner.enqueue(resolutions)
    for _ in range(int(120 * graph.fps)):
        active = runner.current
        assert active is not None
        line = next(i for i, r in enumerate(resolutions) if r is active.resolution)
        if line == len(started):
            started.append(runner.controller.time)
        settled = all(runner.controller.arrived(a.layer) for a in active.resolution.assignments)
        handed_back = not any(runner.controller.active(li) for li in active.resolution.releases)
        if len(at_arrival) == line and settled and handed_back:
            at_arrival.append(runner.controller.status())
            arrived.append(runner.controller.time)
        if line == len(resolutions) - 1 and runner.done_with_current():
            break
        runner.step()
    assert len(at_arrival) == len(resolutions)
    return runner, at_arrival, arrived, started


@pytest.mark.parametrize("name", sorted(FIG_6_15))
def test_fig_6_15(sample_graph, name):
    table = FIG_6_15[name]
    runner, at_arrival, arrived, started = play_continuously(sample_graph, [text for text, _ in table])
    assert not runner.problems
    events = runner.controller.events
    for i, (text, expected) in enumerate(table):
        check_layers(sample_graph, at_arrival[i], expected, f"line {i + 1}: {text}")
        duration = parse_command(text).duration_s
        if i + 1 < len(table):
            assert started[i + 1] - arrived[i] >= duration - 1e-9  # held once reached
        # a child the line does not name hands back (returns and releases) before the line arrives
        if i and "Upper-Body" in table[i - 1][1] and "Upper-Body" not in expected:
            assert any(
                e.layer == "Upper-Body" and e.event == "release" and started[i] <= e.time <= arrived[i] for e in events
            )


# --- robustness ------------------------------------------------------------------------------


def fuzz_vocabulary(graph) -> list[str]:
    words = [lg.name for lg in graph.layers] + list(graph.clip_names)
    for lg in graph.layers:
        for tags in lg.tags:
            words += tags
    keywords = ["and", "with", "for", "sec", "min", "s", "Sub", "AND", "With", "FOR", "2", "0", "1.5", "-3", "1e9"]
    junk = ["#", "\n", "\t", "(", ")", ",", "..", "-", "_", "é", "\u200b", "日本", "", "x" * 200, "Upper-", "Body"]
    goals = ["to", "along", "TURN", "FACE", "left", "right", "m", "cm", "in", "(1, 2)", "(-3 m, .5 in)", "p.json",
             '"a/b.csv"', "90", "-90", "1e400", "9" * 400]
    return sorted(set(words)) + keywords + junk + goals


@pytest.fixture(scope="module")
def vocabulary(sample_graph) -> list[str]:
    return fuzz_vocabulary(sample_graph)


FUZZ = budget(15)


def resolve_or_script_error(resolver: Resolver, text: str) -> None:
    """Only a ScriptError (or subclass) may come out of parsing and resolving anything."""
    with contextlib.suppress(ScriptError):
        resolver.resolve(parse_command(text))


@pytest.mark.fuzz
@FUZZ
@given(text=st.text(max_size=300))
def test_fuzz_random_text(resolver, text):
    resolve_or_script_error(resolver, text)


@pytest.mark.fuzz
@FUZZ
@given(data=st.data())
def test_fuzz_random_token_sequences(resolver, vocabulary, data):
    tokens = data.draw(st.lists(st.sampled_from(vocabulary), max_size=40))
    seps = data.draw(st.lists(st.sampled_from([" ", "  ", "\t", ""]), min_size=len(tokens), max_size=len(tokens)))
    resolve_or_script_error(resolver, "".join(t + s for t, s in zip(tokens, seps, strict=True)))


@pytest.mark.fuzz
@budget(3)
@given(data=st.data())
def test_fuzz_long_well_formed_commands(resolver, vocabulary, data):
    """Up to ~10,000 characters that mostly parse, so the resolver sees long and/with chains and
    sibling lists (a ',' turns every later 'with' into a ',': siblings end the chain)."""
    reserved = {"and", "with", "for", "s", "sec", "min"}
    words = [w for w in vocabulary if w[:1].isalpha() and w.isascii() and w.lower() not in reserved]
    n = data.draw(st.integers(1, 1400))
    terms = data.draw(st.lists(st.sampled_from(words), min_size=n, max_size=n))
    ops = data.draw(st.lists(st.sampled_from(["and", "with", ","]), min_size=n - 1, max_size=n - 1))
    ops = [("," if op == "with" and "," in ops[:i] else op) for i, op in enumerate(ops)]
    text = terms[0] + "".join(f" {op} {term}" for op, term in zip(ops, terms[1:], strict=True))
    if data.draw(st.booleans()):
        text += " for 2 sec"
    resolve_or_script_error(resolver, text[:10_000])


@pytest.mark.parametrize("early", [False, True])
def test_a_child_request_waits_for_the_parents_arrival_or_only_for_its_path(sample_graph, early):
    """Without ``early_children`` a child's request goes out once its parent has arrived; with it
    (the default) as soon as the parent has its path and shows a clip in the child's graph (rule 1
    holds then) and the way from there is no rougher, which answers the whole command sooner."""
    g = sample_graph
    upper = g.layer_index("Upper-Body")
    c = Controller(g, start="call_normal", frame=40, seed=0, settings=Settings(early_children=early))
    runner = ScriptRunner(c)
    resolution = runner.submit("WALK with Upper-Body WAVE")
    asked_at = None
    for _ in range(600):
        runner.step()
        if asked_at is None and upper in runner.current.outcomes:
            asked_at = c.time
            parent_arrived = c.arrived(g.root_layer)
            parent_clip = c.effective(g.root_layer)[0]
            assert parent_clip in g.layers[upper].graph.clips_present()  # rule 1 held when it went out
        if all(c.arrived(a.layer) for a in resolution.assignments):
            break
    assert asked_at is not None
    assert parent_arrived is not early  # early: it went out while the parent was still on its way
    assert "WAVE" in g.layers[upper].tags[c.effective(upper)[0]]


def test_an_early_part_waits_while_its_way_now_is_rougher(sample_graph):
    """From run_proud, the upper body's way to TALK from the clip the body shows is at first
    rougher (mean transition RMS) than the way from where the whole body will land: the part
    waits, then goes as soon as the way now is as smooth, still before the body arrives."""
    g = sample_graph
    upper = g.layer_index("Upper-Body")
    c = Controller(g, start="run_proud", seed=0)
    assert c.settings.early_children
    runner = ScriptRunner(c)
    resolution = runner.submit("WALK with Upper-Body TALK")
    talk = next(a.clips for a in resolution.assignments if a.layer == upper)
    fits = []  # after each step, what the runner's check saw
    for _ in range(int(5 * c.fps)):
        runner.step()
        fits.append(c.early_fits(upper, list(talk)))
        if upper in runner.current.outcomes:
            break
    else:
        pytest.fail("the upper body's request did not go out within 5 s")
    assert len(fits) >= 3 and not any(fits[1:-1]) and fits[-1]
    assert not c.arrived(g.root_layer)  # it went before the body arrived


def test_a_part_whose_parent_only_passes_through_its_target_still_takes_over(sample_graph):
    """walk_normal frame 30: the upper body's way to TALK passes through bye_normal, the left
    arm's WAVE candidate, and the arm's early request comes while it shows bye_normal. That is not
    "already playing it": the upper body moves on, so the arm takes over and keeps waving."""
    g = sample_graph
    arm = g.layer_index("Left-Arm")
    c = Controller(g, start="walk_normal", frame=30, seed=62)
    runner = ScriptRunner(c)
    resolution = runner.submit("WALK with Upper-Body TALK with Left-Arm WAVE")
    for _ in range(int(10 * c.fps)):
        runner.step()
        if all(c.arrived(a.layer) for a in resolution.assignments) and arm in runner.current.outcomes:
            break
    passed = [e for e in c.events if e.layer == "Upper-Body" and e.event == "transition"]
    assert any("bye_normal" in e.detail for e in passed)  # the upper body's way passes through it
    assert c.active(arm) and "WAVE" in g.layers[arm].tags[c.effective(arm)[0]]
    assert not any(e.layer == "Left-Arm" and e.detail == "already playing it" for e in c.events)


def test_a_line_written_again_is_resolved_once_and_bad_ones_are_counted_past_twenty(sample_graph, monkeypatch):
    """199,000 WALK lines cost a look-up each, not a resolution (each was 0.2 ms); 500 unknown
    words list 20 lines, then how many more."""
    calls = []
    real = Resolver.resolve
    monkeypatch.setattr(Resolver, "resolve",
                        lambda self, command, **kw: calls.append(command.line) or real(self, command, **kw))
    runner = ScriptRunner(Controller(sample_graph, seed=0))
    resolutions = runner.resolve_script(parse_script("WALK\n" * 1000 + "IDLE\n" * 1000))
    assert calls == [1, 1001]
    assert [r.command.line for r in resolutions] == list(range(1, 2001))
    with pytest.raises(ScriptError) as info:
        runner.resolve_script(parse_script("WALKK\n" * 500, source="bad.ms"))
    message = str(info.value)
    assert message.startswith("bad.ms: 500 line(s) cannot be played:")
    assert message.count("\nline ") == 20 and message.endswith("\nand 480 more")


def test_a_run_cut_at_its_time_limit_says_what_it_did_not_play(sample_graph):
    """`-c 'WALK for 99999 min' -c 'IDLE for 5 sec'` stopped at 600 s with no problem reported."""
    runner = ScriptRunner(Controller(sample_graph, start="walk_normal", seed=0))
    resolutions = runner.resolve_script(parse_script("WALK for 99999 min\nIDLE for 5 sec\n"))
    runner.run(resolutions, tail_seconds=0.0, limit_seconds=1.0)
    assert runner.problems == [
        "stopped at the run's 1 s limit: line 1 (WALK for 99999 min) did not finish; "
        "the 1 command after it did not play"
    ]
    finished = ScriptRunner(Controller(sample_graph, start="walk_normal", seed=0))
    finished.run(finished.resolve_script(parse_script("WALK for 1 sec\n")), tail_seconds=0.0, limit_seconds=5.0)
    assert finished.problems == []
