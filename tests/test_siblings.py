"""Siblings in one command (``WALK with Left-Arm WAVE, Right-Arm CALL``) on the sample graph, whose
Left-Arm and Right-Arm both hang from Upper-Body: where the terms go, what is refused, that both
parts are asked in one frame from every way in (CLI, script file, REPL, the server's player), and
that their clips are chosen together (runtime/controller/siblings.py)."""

from __future__ import annotations

import dataclasses
import io
import itertools
import json

import numpy as np
import pytest
from typer.testing import CliRunner

from mlmg.apps.cli import app
from mlmg.apps.repl import Completer, Session
from mlmg.apps.server.session import GraphPlayer
from mlmg.errors import RequestError, ScriptError
from mlmg.graph.multilayer import MultiLayerGraph
from mlmg.runtime.controller import Controller
from mlmg.script import Hybrid, Link, Term, parse_command
from mlmg.script.resolver import Resolver
from mlmg.script.runner import ScriptRunner

ARMS = "WALK with Left-Arm WAVE, Right-Arm CALL"


@pytest.fixture(scope="module")
def resolver(sample_graph) -> Resolver:
    return Resolver(sample_graph)


def names(graph: MultiLayerGraph, layers) -> list[str]:
    return [graph.layers[li].name for li in layers]


def requests_at(events, layers: tuple[str, ...]) -> dict[str, list[tuple[float, str]]]:
    """(time, clips asked) of each 'request' event of ``layers``, from events as dicts."""
    out: dict[str, list[tuple[float, str]]] = {layer: [] for layer in layers}
    for e in events:
        if e["event"] == "request" and e["layer"] in layers:
            out[e["layer"]].append((e["time"], e["detail"]))
    return out


def tagged(graph: MultiLayerGraph, layer: str, tag: str) -> set[str]:
    lg = graph.layers[graph.layer_index(layer)]
    return {graph.clip_names[c] for c in lg.graph.clips_present() if tag in lg.tags[c]}


# --- meaning ------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "words", "siblings", "released"),
    [
        (ARMS, {"Full-Body": "WALK", "Left-Arm": "WAVE", "Right-Arm": "CALL"}, ["Left-Arm", "Right-Arm"],
         ["Upper-Body"]),
        ("WALK with Upper-Body TALK with Right-Arm CALL, Left-Arm WAVE",
         {"Full-Body": "WALK", "Upper-Body": "TALK", "Left-Arm": "WAVE", "Right-Arm": "CALL"},
         ["Right-Arm", "Left-Arm"], []),
        ("Left-Arm POINT, Right-Arm WAVE for 3 sec", {"Left-Arm": "POINT", "Right-Arm": "WAVE"},
         ["Left-Arm", "Right-Arm"], []),
        ("TURN left 90 with Left-Arm WAVE, Right-Arm CALL", {"Left-Arm": "WAVE", "Right-Arm": "CALL"},
         ["Left-Arm", "Right-Arm"], []),
    ],
)  # fmt: skip
def test_siblings_go_side_by_side_below_their_parent(sample_graph, resolver, text, words, siblings, released):
    resolution = resolver.resolve(parse_command(text))
    placed = {sample_graph.layers[a.layer].name: a.terms[0].word for a in resolution.assignments}
    assert placed == words
    assert [names(sample_graph, group) for group in resolution.siblings] == [siblings]
    assert names(sample_graph, resolution.releases) == released
    for a in resolution.assignments:  # every clip carries the term's tag on its layer
        layer = sample_graph.layers[a.layer].name
        assert {sample_graph.clip_names[c] for c in a.clips} <= tagged(sample_graph, layer, a.terms[0].word)


def test_a_syntax_tree_has_no_with_after_a_comma():
    terms = tuple(Term(None, w, False, 1, i + 1, i + 1) for i, w in enumerate("ABC"))
    with pytest.raises(ValueError, match="no 'with' after a ','"):
        Hybrid(terms, (Link(",", 2), Link("with", 4)))
    assert Hybrid(terms, (Link("with", 2), Link(",", 4))).ops == ("with", ",")


def test_without_a_comma_there_are_no_siblings(resolver):
    assert resolver.resolve(parse_command("WALK with Upper-Body TALK with Left-Arm WAVE")).siblings == ()


@pytest.mark.parametrize(
    ("text", "column", "message"),
    [
        ("WALK with Left-Arm WAVE, Left-Arm CALL", 26, "Left-Arm is already given a motion"),
        ("WALK with Upper-Body TALK, Left-Arm WAVE", 28,
         "Left-Arm is inside Upper-Body, its sibling: siblings after ',' are parts side by side, neither inside the"
         " other"),
        ("WALK with Left-Arm WAVE, Upper-Body TALK", 26,
         "Upper-Body holds Left-Arm, its sibling: siblings after ',' are parts side by side, neither inside the"
         " other"),
        ("Left-Arm WAVE, WALK", 16,
         "Full-Body holds Left-Arm, its sibling: siblings after ',' are parts side by side, neither inside the other"),
        ("WALK with WAVE, CALL", 17,
         "Upper-Body is already given a motion (name each sibling's graph: 'Left-Arm WAVE, Right-Arm CALL')"),
        ("WALK with Upper-Body TALK with Left-Arm WAVE, Full-Body RUN", 47,
         "graph Full-Body cannot be used below Upper-Body"),
        ("respond_normal with Left-Arm WAVE, Right-Arm CALL", 21,
         "rule 1: none of the Full-Body motions (respond_normal) is in the Left-Arm graph, so Left-Arm cannot take"
         " over from it"),
    ],
)  # fmt: skip
def test_what_cannot_be_siblings_is_refused_with_the_place(resolver, text, column, message):
    with pytest.raises(ScriptError) as info:
        resolver.resolve(parse_command(text))
    first, excerpt, caret = str(info.value).split("\n")
    assert first == f"line 1: column {column}: {message}"
    assert excerpt == f"  {text}" and caret == " " * (column + 1) + "^"


def test_siblings_that_share_joints_are_refused(sample_graph):
    """Layers that do not nest but share joints (a hand-made file: a build refuses such layers):
    Right-Arm given Left-Arm's shoulder too."""
    layers = list(sample_graph.layers)
    left, right = (sample_graph.layer_index(n) for n in ("Left-Arm", "Right-Arm"))
    shoulder = layers[left].layer.joints[0]
    joints = (*layers[right].layer.joints, shoulder)
    layer = dataclasses.replace(layers[right].layer, joints=joints)
    layers[right] = dataclasses.replace(layers[right], layer=layer, weights=np.append(layers[right].weights, 1.0))
    graph = dataclasses.replace(sample_graph, layers=layers)
    name = sample_graph.skeleton.names[shoulder]
    message = rf"column 26: Right-Arm and Left-Arm, its sibling, share joints \({name}\): siblings after ','"
    with pytest.raises(ScriptError, match=message):
        Resolver(graph).resolve(parse_command(ARMS))
    with pytest.raises(RequestError, match="Left-Arm and Right-Arm share joints"):
        Controller(graph, start="walk_normal").request_together({"Left-Arm": "bye_normal", "Right-Arm": "call_normal"})


def test_explain_says_each_siblings_request(sample_graph_path):
    result = CliRunner().invoke(app, ["explain", str(sample_graph_path), ARMS], env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    lines = result.output.splitlines()
    assert "  Left-Arm WAVE -> Left-Arm: bye_happy, bye_normal, bye_tired, byebye_normal" in lines
    assert "  Right-Arm CALL -> Right-Arm: call_normal" in lines
    assert (
        "  siblings Left-Arm and Right-Arm: asked in the same frame, one clip each, chosen together: the clips that"
        " fit their parent's and each other's best (OMS)"
    ) in lines


# --- the joint choice ---------------------------------------------------------------------------


def cost(graph: MultiLayerGraph, parent: int, left: int, right: int) -> float:
    """siblings.py's cost of a pair: each arm against the body's clip, and against each other."""
    la, ra = (graph.layers[graph.layer_index(n)].oms for n in ("Left-Arm", "Right-Arm"))
    return float(la[parent, left] + ra[parent, right] + 0.5 * (la[left, right] + ra[left, right]))


def test_the_siblings_clips_are_chosen_together(sample_graph):
    """From walk_normal, WAVE on both arms: alone, each arm takes the wave that fits the walk best
    (bye_happy on the left); together they take the pair of least cost, a different one."""
    g = sample_graph
    wave = {li: sorted(g.clip_index(c) for c in tagged(g, g.layers[li].name, "WAVE")) for li in (2, 3)}
    together = Controller(g, start="walk_normal", seed=0)
    parent = together.state.destination(1)
    outcomes = together.request_together({"Left-Arm": wave[2], "Right-Arm": wave[3]})
    assert set(outcomes) == {2, 3} and not any(o.refused for o in outcomes.values())
    chosen = tuple(int(together.tracks[li].pending.targets[0]) for li in (2, 3))
    best = min(itertools.product(wave[2], wave[3]), key=lambda pair: cost(g, parent, *pair))
    assert chosen == best
    alone = Controller(g, start="walk_normal", seed=0)
    for li in (2, 3):
        alone.request(li, wave[li])
    apart = tuple(int(alone.tracks[li].pending.targets[0]) for li in (2, 3))
    assert apart != chosen  # the case tells the joint choice from two separate ones
    assert cost(g, parent, *chosen) < cost(g, parent, *apart)
    # what docs/motion-script.md says of this case
    assert [g.clip_names[c] for c in chosen] == ["bye_normal", "bye_normal"]
    assert [g.clip_names[c] for c in apart] == ["bye_happy", "bye_normal"]


def test_request_together_refuses_layers_that_nest(sample_graph):
    controller = Controller(sample_graph, start="walk_normal")
    with pytest.raises(RequestError, match="Upper-Body and Left-Arm nest"):
        controller.request_together({"Upper-Body": "call_normal", "Left-Arm": "bye_normal"})
    with pytest.raises(RequestError, match="different layers"):
        controller.request_together({"Left-Arm": "bye_normal", 2: "bye_happy"})


def test_a_refused_sibling_leaves_the_other_asked(sample_graph):
    """respond_normal is not in the Left-Arm graph: that arm is refused, the other still asked."""
    controller = Controller(sample_graph, start="walk_normal")
    outcomes = controller.request_together({"Left-Arm": "respond_normal", "Right-Arm": "call_normal"})
    assert outcomes[2].refused and "not in the Left-Arm graph" in outcomes[2].reason
    assert not outcomes[3].refused and controller.tracks[3].pending is not None


# --- both arms asked in one frame, from every way in --------------------------------------------


def check_same_frame(graph: MultiLayerGraph, events: list[dict]) -> None:
    asked = requests_at(events, ("Left-Arm", "Right-Arm"))
    (left_time, left), (right_time, right) = asked["Left-Arm"][0], asked["Right-Arm"][0]
    assert left_time == right_time
    assert left in tagged(graph, "Left-Arm", "WAVE") and right == "call_normal"


@pytest.mark.parametrize("how", ["commands", "script file"])
def test_the_cli_asks_both_arms_in_one_frame(sample_graph, sample_graph_path, tmp_path, how):
    out = tmp_path / "arms.bvh"
    if how == "commands":
        args = ["-c", "WALK for 1 sec", "-c", f"{ARMS} for 2 sec"]
    else:
        script = tmp_path / "arms.ms"
        script.write_text(f"WALK for 1 sec\n{ARMS} for 2 sec  # both arms\n")
        args = [str(script)]
    result = CliRunner().invoke(app, ["run", str(sample_graph_path), *args, "-o", str(out)])
    assert result.exit_code == 0, result.output
    events = json.loads(out.with_suffix(".events.json").read_text())["events"]
    check_same_frame(sample_graph, events)
    arrived = {e["layer"] for e in events if e["event"] == "arrive"}
    assert {"Left-Arm", "Right-Arm"} <= arrived


class Clock:
    def __init__(self):
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def test_the_repl_asks_both_arms_in_one_frame(sample_graph):
    out = io.StringIO()
    session = Session(sample_graph, start="walk_normal", out=out, clock=Clock())
    session.handle(ARMS)
    session.play(90)
    assert "siblings Left-Arm and Right-Arm" in out.getvalue()
    check_same_frame(sample_graph, [e.as_dict() for e in session.controller.events])


def test_the_servers_player_asks_both_arms_in_one_frame(sample_graph):
    """The viewer's script box goes through GraphPlayer.run_script, the same runner."""
    player = GraphPlayer(Controller(sample_graph, start="walk_normal"))
    assert "siblings Left-Arm and Right-Arm" in player.run_script(ARMS)
    for _ in range(90):
        player.step()
    check_same_frame(sample_graph, [e.as_dict() for e in player.controller.events])


def test_a_sibling_not_ready_holds_back_the_others(sample_graph):
    """With early_children a part may go while its parent is on its way, if its way is no rougher
    (early_fits). Right-Arm's check says no for its first ten asks: Left-Arm, whose check says yes
    from the first, waits for it, and both go in one frame."""
    controller = Controller(sample_graph, start="bye_normal", seed=0)  # standing: the walk takes a way
    said: dict[int, list[tuple[float, bool]]] = {2: [], 3: []}

    def early_fits(layer, clips):
        yes = layer != 3 or len(said[3]) >= 10
        said[layer].append((controller.time, yes))
        return yes

    controller.early_fits = early_fits
    runner = ScriptRunner(controller)
    runner.submit(ARMS)
    for _ in range(150):
        runner.step()
    left_yes = min(t for t, yes in said[2] if yes)
    asked = requests_at([e.as_dict() for e in controller.events], ("Left-Arm", "Right-Arm"))
    (left_time, _), (right_time, _) = asked["Left-Arm"][0], asked["Right-Arm"][0]
    assert left_time == right_time > left_yes
    assert [yes for _, yes in said[3]][:11] == [False] * 10 + [True]


# --- completion ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("before", "offered"),
    [
        ("WALK with Left-Arm WAVE, ", ["Right-Arm"]),
        ("Left-Arm WAVE,", ["Right-Arm"]),
        (":explain WALK with Upper-Body TALK with Right-Arm CALL, ", ["Left-Arm"]),
        ("WALK with Left-Arm WAVE, Right-Arm C", ["CALL", "call_normal"]),
        ("WALK, ", []),  # the whole body leaves no part beside it
        ("WALK with Upper-Body TALK, ", []),
        ("WALK with Left-Arm WAVE, Right-Arm CALL, ", []),  # both arms named
    ],
)
def test_completion_after_a_comma_offers_the_sibling_layers_still_free(sample_graph, before, offered):
    partial = before.rsplit(" ", 1)[-1] if not before.endswith((" ", ",")) else ""
    assert Completer(sample_graph).candidates(before) == (partial, offered)


def test_no_sibling_choice_weighs_a_refused_layer(sample_graph):
    """Only the layers asked and not refused are weighed: one left alone takes its own best fit."""
    g = sample_graph
    controller = Controller(g, start="walk_normal")
    waves = sorted(g.clip_index(c) for c in tagged(g, "Right-Arm", "WAVE"))
    controller.request_together({"Left-Arm": "respond_normal", "Right-Arm": waves})
    alone = Controller(g, start="walk_normal")
    alone.request("Right-Arm", waves)
    assert np.array_equal(controller.tracks[3].pending.targets, alone.tracks[3].pending.targets)
