"""Motion Script goals on the sample graph: the files' length unit (guessed, set, unknown), where
`to`, `along`, `TURN` and `FACE` send the root, path files good and bad, and what explain says."""

from __future__ import annotations

import json
import math
import os
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from fuzzing import budget
from hypothesis import given
from hypothesis import strategies as st
from typer.testing import CliRunner

from mlmg.apps.cli import app
from mlmg.errors import RequestError, ScriptError
from mlmg.motion.units import METRES, guess_unit
from mlmg.runtime.controller import Controller, Settings
from mlmg.runtime.steering.goal import HeadingGoal, PathGoal, PointGoal
from mlmg.script import parse_command, parse_script, pathfile
from mlmg.script.goals import Face, Lengths, Turn, figure_height, goal_at_start, resolve_goal
from mlmg.script.resolver import Resolution, Resolver
from mlmg.script.runner import ScriptRunner


@pytest.fixture(scope="module")
def resolver(sample_graph) -> Resolver:
    return Resolver(sample_graph)


def goal_of(resolver: Resolver, text: str, folder: Path | None = None):
    return resolver.resolve(parse_command(text), folder=folder).goal


def error(resolver: Resolver, text: str, folder: Path | None = None) -> str:
    with pytest.raises(ScriptError) as info:
        resolver.resolve(parse_command(text), folder=folder)
    return str(info.value)


# --- the files' unit ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("height", "unit"),
    [(1.7, "m"), (1.0, "m"), (2.5, "m"), (135.0, "cm"), (180.0, "cm"), (67.0, "in"), (39.5, "in"),
     (1700.0, "mm"), (0.5, None), (3.2, None), (20.0, None), (300.0, None), (900.0, None), (5000.0, None)],
)
def test_the_unit_is_the_one_a_person_is_tall_in(height, unit):
    assert guess_unit(height) == unit


def test_the_ranges_do_not_overlap():
    """Every height from 1 mm to 10 km is a person's height in at most one unit."""
    heights = np.geomspace(1e-3, 1e4, 20_000)
    counts = [sum(1.0 <= h * METRES[u] <= 2.5 for u in ("m", "in", "cm", "mm")) for h in heights]
    assert max(counts) == 1
    assert {guess_unit(h) for h in heights} == {"m", "in", "cm", "mm", None}


def test_the_sample_is_in_centimetres(sample_graph, resolver):
    assert 120 < figure_height(sample_graph) < 170
    assert (resolver.lengths.unit, resolver.lengths.guessed) == ("cm", True)
    assert resolver.lengths.radius == pytest.approx(25.0)
    # a graph without the build's height is measured on its clips, to the same unit
    stored = sample_graph.layers[0].connectivity
    sample_graph.layers[0].connectivity = None
    try:
        assert guess_unit(figure_height(sample_graph)) == "cm"
    finally:
        sample_graph.layers[0].connectivity = stored


def test_metres_become_the_files_units(resolver):
    goal = goal_of(resolver, "WALK to (6 m, -2 m)")
    assert isinstance(goal, PointGoal)
    assert goal.target == pytest.approx((600.0, -200.0)) and goal.radius == pytest.approx(25.0)
    assert goal_of(resolver, "WALK to (600, 20 cm)").target == pytest.approx((600.0, 20.0))  # bare: the files'
    assert goal_of(resolver, "WALK to (1 ft, 10 in)").target == pytest.approx((30.48, 25.4))
    assert goal_of(resolver, "WALK to (1500 mm, .5 m)").target == pytest.approx((150.0, 50.0))


def test_the_user_names_the_unit(sample_graph):
    metres = Resolver(sample_graph, units="m")
    goal = goal_of(metres, "WALK to (6 m, 200 cm)")
    assert goal.target == pytest.approx((6.0, 2.0)) and goal.radius == pytest.approx(0.25)
    assert (metres.lengths.unit, metres.lengths.guessed) == ("m", False)
    # as a run-time setting (mlmg run/repl/serve --set units=...), which the runner reads
    runner = ScriptRunner(Controller(sample_graph, start="walk_normal", settings=Settings(units="in")))
    assert runner.resolver.lengths.unit == "in"
    assert Settings().with_pairs(["units=mm"]).units == "mm"
    with pytest.raises(RequestError, match="units must be one of m, cm, mm, in, ft"):
        Settings().with_pairs(["units=km"])


def test_an_unknown_unit_takes_bare_numbers_and_refuses_metres(sample_graph):
    resolver = Resolver(sample_graph)
    resolver.lengths = Lengths(None, True, 12.0)  # a figure 12 units tall: no unit fits
    goal = goal_of(resolver, "WALK to (6, 2)")
    assert goal.target == (6.0, 2.0) and goal.radius == pytest.approx(0.15 * 12.0)
    message = error(resolver, "WALK to (6, 2 m)")
    assert "column 13: 'm' cannot be converted: the files' length unit is not known (the figure is 12 units" in message
    assert "--set units=cm" in message and "\n  WALK to (6, 2 m)\n              ^" in message


# --- what each goal is --------------------------------------------------------------------------


def test_to_stops_without_for_and_plays_on_with_it(resolver):
    assert goal_of(resolver, "WALK to (1, 2)").stop is True
    assert goal_of(resolver, "WALK to (1, 2) for 20 sec").stop is False
    path = goal_of(resolver, "RUN along (0, 0) (4 m, 1 m) (6 m, 5 m) for 20 sec")
    assert isinstance(path, PathGoal) and path.stop is False
    np.testing.assert_allclose(path.points, [[0, 0], [400, 100], [600, 500]])


def test_turn_and_face_are_made_absolute_where_the_command_starts(resolver):
    turn = goal_of(resolver, "TURN left 90")
    assert isinstance(turn, Turn) and turn.radians == pytest.approx(math.pi / 2)
    assert turn.tolerance == pytest.approx(math.radians(10))
    heading = goal_at_start(turn, (0.0, 0.0), 3.0)
    assert isinstance(heading, HeadingGoal)
    assert heading.heading == pytest.approx(3.0 + math.pi / 2 - 2 * math.pi)  # wrapped to (-pi, pi]
    assert goal_at_start(goal_of(resolver, "TURN right 45"), (5.0, 5.0), 0.0).heading == pytest.approx(-math.pi / 4)
    face = goal_of(resolver, "FACE (1 m, 0)")
    assert isinstance(face, Face) and face.target == pytest.approx((100.0, 0.0))
    # heading 0 faces +Z, +90 degrees (left) faces +X
    assert goal_at_start(face, (100.0, -50.0), 1.0).heading == pytest.approx(0.0)
    assert goal_at_start(face, (0.0, 0.0), 1.0).heading == pytest.approx(math.pi / 2)
    assert goal_at_start(face, (100.0, 0.0), 1.0).heading == pytest.approx(1.0)  # there already: as it faces
    point = goal_of(resolver, "WALK to (1, 2)")
    assert goal_at_start(point, (9.0, 9.0), 2.0) is point


def test_turn_and_face_put_their_parts_below_the_root(sample_graph, resolver):
    resolution = resolver.resolve(parse_command("TURN left 90 with Upper-Body WAVE"))
    assert [sample_graph.layers[a.layer].name for a in resolution.assignments] == ["Upper-Body"]
    assert [sample_graph.layers[li].name for li in resolution.releases] == ["Left-Arm", "Right-Arm"]
    bare = resolver.resolve(parse_command("FACE (0, 0)"))
    assert bare.assignments == () and bare.releases == ()
    assert "'WALK' is not a motion of Upper-Body, Left-Arm, Right-Arm (it is one of Full-Body)" in error(
        resolver, "TURN left 90 with WALK"
    )
    # a goal command's terms resolve as they do without the goal
    plain = resolver.resolve(parse_command("WALK with Upper-Body WAVE"))
    goal = resolver.resolve(parse_command("WALK to (1, 2) with Upper-Body WAVE"))
    assert [(a.layer, a.clips) for a in goal.assignments] == [(a.layer, a.clips) for a in plain.assignments]
    assert goal.releases == plain.releases
    assert plain.goal is None


# --- path files ---------------------------------------------------------------------------------

_JSON_VALUES = st.recursive(
    st.none() | st.booleans() | st.integers(-5, 5) | st.floats(allow_nan=True) | st.sampled_from(["m", "km", ""]),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.sampled_from(["points", "units", "x"]), inner,
                                                                max_size=3),
    max_leaves=12,
)
JSONISH = st.one_of(
    st.tuples(_JSON_VALUES, st.sampled_from([None, 1])).map(lambda vi: json.dumps(vi[0], indent=vi[1])),
    st.sampled_from(['{"points": 1, "points": [[0, 0], ["a"]]}', '{"units": "m", "points": [[0, 0], [1, "x"]]}',
                     '{"x": [1, {"points": 2}], "points": [[0, 0], 7]}', "[[0, 0], [1e999, 1]]"]),
)


GOOD_FILES = {
    "list.json": "[[0, 0], [400, 100.5], [-600, 500]]",
    "points.json": '{"points": [[0, 0], [400, 100.5], [-600, 500]]}',
    "metres.json": '{"units": "m", "points": [[0, 0], [4, 1.005], [-6, 5]]}',
    "plain.csv": "0,0\n400,100.5\n-600,500\n",
    "header.csv": "\ufeffx, z\r\n0, 0\r\n\r\n400, 100.5  # the corner\r\n-600, 500\r\n",
    "blanks.csv": "# a path\n0 0\n400\t100.5\n-600;500\n",
}


@pytest.mark.parametrize("name", sorted(GOOD_FILES))
def test_a_path_file_is_read_from_the_folder(resolver, tmp_path, name):
    (tmp_path / name).write_text(GOOD_FILES[name], encoding="utf-8")
    goal = goal_of(resolver, f"WALK along {name}", folder=tmp_path)
    assert isinstance(goal, PathGoal) and goal.stop
    np.testing.assert_allclose(goal.points, [[0, 0], [400, 100.5], [-600, 500]])
    (tmp_path / "sub dir").mkdir()
    (tmp_path / "sub dir" / name).write_text(GOOD_FILES[name], encoding="utf-8")
    quoted = goal_of(resolver, f'WALK along "sub dir/{name}"', folder=tmp_path)
    np.testing.assert_allclose(quoted.points, goal.points)


BAD_FILES = [
    ("one.csv", "1, 2\n", "one.csv: a path needs at least two points, found 1"),
    ("empty.json", "[]", "empty.json: a path needs at least two points, found 0"),
    ("word.csv", "x,z\n1,2\n3,four\n", "word.csv:3: expected a number, found 'four'"),
    ("late-header.csv", "1,2\nx,z\n", "late-header.csv:2: expected a number, found 'x'"),
    ("three.csv", "1,2\n3,4,5\n", "three.csv:2: expected two columns (x, z), found 3"),
    ("nan.csv", "1,2\nnan,4\n", "nan.csv:2: expected a number, found 'nan'"),
    ("syntax.json", '[[0, 0],\n [1, 2]\n [3, 4]]', "syntax.json:3: not JSON: Expecting ',' delimiter"),
    ("element.json", '{"points": [\n  [0, 0],\n  [1, "2"]\n]}', "element.json:3: point 2: expected [x, z], two numbers,"
     " found '[1, \"2\"]'"),
    ("short.json", "[[0, 0],\n[1]]", "short.json:2: point 2: expected [x, z], two numbers, found '[1]'"),
    ("bool.json", "[[0, 0], [true, 1]]", "bool.json:1: point 2: expected [x, z], two numbers, found '[true, 1]'"),
    ("object.json", '{"path": []}', 'object.json: expected [[x, z], ...] or {"points": [[x, z], ...]}: unknown key'),
    ("string.json", '"0,0 1,1"', "string.json: expected [[x, z], ...] or {\"points\": [[x, z], ...]}, found a string"),
    ("units.json", '{"units": "km", "points": [[0, 0], [1, 1]]}', "units.json: 'units' is one of m, cm, mm, in, ft,"
     " not '\"km\"'"),
    ("deep.json", "[" * 100_000 + "]" * 100_000, "deep.json: JSON nested too deep"),
    ("twice.json", '{"points": 1,\n "points": [[0, 0],\n ["a"]]}', "twice.json:3: point 2: expected [x, z]"),
]


@pytest.mark.parametrize(("name", "text", "message"), BAD_FILES, ids=[b[0] for b in BAD_FILES])
def test_a_bad_path_file_names_file_and_line(resolver, tmp_path, name, text, message):
    (tmp_path / name).write_text(text, encoding="utf-8")
    got = error(resolver, f"WALK along {name}", folder=tmp_path)
    assert got.startswith(f"line 1: column 12: path file {message}"), got
    assert got.endswith(f"\n  WALK along {name}\n             ^")


def test_path_files_that_are_not_files_or_too_big_are_refused_at_once(resolver, tmp_path):
    os.mkfifo(tmp_path / "fifo.json")  # nobody writes it: reading would wait forever
    assert "path file fifo.json: not a regular file" in error(resolver, "WALK along fifo.json", folder=tmp_path)
    (tmp_path / "dir.csv").mkdir()
    assert "path file dir.csv: not a regular file" in error(resolver, "WALK along dir.csv", folder=tmp_path)
    assert "path file nope.csv: cannot read it: No such file or directory" in error(
        resolver, "WALK along nope.csv", folder=tmp_path
    )
    with open(tmp_path / "huge.csv", "wb") as fh:
        fh.truncate(pathfile.MAX_BYTES + 1)
    assert "path file huge.csv: over the 1 MiB limit" in error(
        resolver, "WALK along huge.csv", folder=tmp_path
    )
    many = pathfile.MAX_POINTS + 1
    (tmp_path / "many.csv").write_text("1,2\n" * many)
    assert f"path file many.csv: {many:,} points: at most {pathfile.MAX_POINTS:,}" in error(
        resolver, "WALK along many.csv", folder=tmp_path
    )
    (tmp_path / "latin.csv").write_bytes(b"0,0\n1,2\n# caf\xe9\n")
    assert "path file latin.csv:3: not UTF-8 text" in error(resolver, "WALK along latin.csv", folder=tmp_path)


def test_path_files_are_not_read_without_a_folder(resolver, tmp_path):
    """A browser's commands (the server's resolver has no folder) never read the server's files."""
    (tmp_path / "p.csv").write_text("0,0\n1,1\n")
    message = error(resolver, f'WALK along "{tmp_path / "p.csv"}"')
    assert "path files are not read here: give the points, e.g. along (0, 0) (4, 1)" in message


def test_a_scripts_path_files_are_read_from_its_folder(sample_graph, tmp_path, monkeypatch):
    (tmp_path / "scripts").mkdir()
    (tmp_path / "scripts" / "p.csv").write_text("0,0\n100,0\n")
    script = parse_script("WALK along p.csv\n", source=str(tmp_path / "scripts" / "go.ms"))
    runner = ScriptRunner(Controller(sample_graph, start="walk_normal"))
    (resolution,) = runner.resolve_script(script)
    np.testing.assert_allclose(resolution.goal.points, [[0, 0], [100, 0]])
    monkeypatch.chdir(tmp_path)  # a script without a file (run -c): the current folder's
    with pytest.raises(ScriptError, match="line 1: column 12: path file p.csv: cannot read it"):
        runner.resolve_script(parse_script("WALK along p.csv\n"))


# --- explain ------------------------------------------------------------------------------------


def test_explain_says_where_the_root_goes_and_what_happens_on_arrival(sample_graph, resolver):
    text = resolver.resolve(parse_command("WALK to (6 m, 2 m) with Upper-Body WAVE")).explain(sample_graph)
    assert text.splitlines()[:4] == [
        "WALK to (6 m, 2 m) with Upper-Body WAVE",
        "  goal: the root goes to (600, 200) cm, (6, 2) m",
        "      on arrival, within 25 cm (0.25 m), it stops in a standing clip: the command is done then",
        "  units: cm, guessed from the figure's height (135 cm); --set units=... names another",
    ]
    assert "  Upper-Body WAVE -> Upper-Body: bye_happy, bye_normal, byebye_normal" in text
    timed = resolver.resolve(parse_command("WALK to (600, 200) for 10 sec")).explain(sample_graph)
    assert "it plays on what was asked till the command's time is up" in timed
    path = resolver.resolve(parse_command("RUN along (0,0) (4 m,1 m) (6 m, 5 m)")).explain(sample_graph)
    said = "  goal: the root follows a path, 3 points, (0, 0) to (600, 500) cm, (0, 0) to (6, 5) m, 860 cm (8.6 m) long"
    assert said in path
    turn = resolver.resolve(parse_command("TURN right 45 with Upper-Body WAVE")).explain(sample_graph)
    assert turn.splitlines()[1:3] == [
        "  goal: the root turns 45 degrees right from its heading when the command starts",
        "      done when it faces that way (within 10 degrees)",
    ]


def test_on_a_z_up_library_points_are_on_the_files_ground_x_y(tmp_path):
    """A Z-up user's (5 m, 2 m) is x 500, y 200 in their files: mlmg's ground (x, z) = (500, -200)."""
    lengths = Lengths("cm", False, 170.0, "z")

    def goal(text: str, folder: Path | None = None):
        command = parse_command(text)
        return resolve_goal(command.goal, command, lengths, folder)

    point, said = goal("WALK to (5 m, 2 m)")
    assert point.target == pytest.approx((500.0, -200.0))
    assert said[0] == "the root goes to (500, 200) cm, (5, 2) m"
    face, _ = goal("FACE (0, 3 m)")
    assert face.target == pytest.approx((0.0, -300.0))
    path, _ = goal("RUN along (0, 0) (1 m, 2 m)")
    np.testing.assert_allclose(path.points, [[0.0, 0.0], [100.0, -200.0]])
    (tmp_path / "p.json").write_text('{"units": "m", "points": [[0, 0], [3, 4]]}')
    from_file, _ = goal("WALK along p.json", tmp_path)
    np.testing.assert_allclose(from_file.points, [[0.0, 0.0], [300.0, -400.0]])


def test_explain_cli_takes_the_unit_and_reads_path_files_here(sample_graph_path, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "p.json").write_text('{"units": "m", "points": [[0, 0], [3, 4]]}')
    env = {"COLUMNS": "300"}
    result = CliRunner().invoke(app, ["explain", str(sample_graph_path), "WALK along p.json"], env=env)
    assert result.exit_code == 0, result.output
    said = "goal: the root follows the path in p.json, 2 points, (0, 0) to (300, 400) cm, (0, 0) to (3, 4) m"
    assert said in result.output
    graph = str(sample_graph_path)
    result = CliRunner().invoke(app, ["explain", graph, "WALK to (6, 2)", "--set", "units=m"], env=env)
    assert result.exit_code == 0 and "goal: the root goes to (6, 2) m\n" in result.output
    assert "units: m, as set" in result.output
    result = CliRunner().invoke(app, ["explain", graph, "WALK to (6, 2)", "--set", "units=yd"], env=env)
    assert result.exit_code == 2
    assert "error: setting 'units=yd': units must be one of m, cm, mm, in, ft" in result.output


def test_a_resolution_without_a_goal_explains_as_before(sample_graph, resolver):
    resolution = resolver.resolve(parse_command("WALK with Upper-Body TALK"))
    assert isinstance(resolution, Resolution) and resolution.goal_said == ()
    assert "goal" not in resolution.explain(sample_graph)
    assert replace(resolution, goal_said=("x",)).explain(sample_graph).splitlines()[1] == "  goal: x"


@pytest.mark.fuzz
@budget(10)
@given(data=st.one_of(st.binary(max_size=200), st.text(max_size=200).map(str.encode), JSONISH.map(str.encode)),
       suffix=st.sampled_from([".csv", ".json"]))
def test_fuzz_path_files_load_or_say_why(tmp_path_factory, data, suffix):
    path = tmp_path_factory.mktemp("fuzz") / f"p{suffix}"
    path.write_bytes(data)
    try:
        found = pathfile.read_path_file(path, path.name)
    except pathfile.PathFileError as exc:
        assert str(exc).startswith(path.name)
    else:
        assert found.points.ndim == 2 and found.points.shape[1] == 2 and len(found.points) >= 2
        assert np.isfinite(found.points).all()
