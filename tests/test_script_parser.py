"""Motion Script syntax: every grammar rule, the thesis' scripts, exact errors, and fuzzing."""

from __future__ import annotations

import math
import re

import pytest
from fuzzing import budget
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mlmg.errors import ScriptError
from mlmg.script import (
    MAX_LINE_CHARS,
    MAX_SCRIPT_CHARS,
    Command,
    Hybrid,
    Link,
    ScriptSyntaxError,
    Term,
    completion_context,
    parse_command,
    parse_script,
)

RESERVED = {"and", "with", "for", "s", "sec", "secs", "second", "seconds"}
RESERVED |= {"min", "mins", "minute", "minutes"}
# soft keywords: words but where a goal takes them; a graph named `turn` or a motion named `to`
# after a graph name at the end of a line are read as goals (test_soft_keywords_keep_names)
SOFT = {"to", "along", "turn", "face"}
LARK_NAMES = re.compile(
    r"\b(WORD|NUMBER|SEC|MIN|AND|WITH|FOR|RULE|Token|TO|ALONG|TURN|FACE|LEFT|RIGHT|LENGTH|LPAR|RPAR|COMMA|STRING)\b"
    r"|\$END"
)
LINE_BREAK = re.compile(r"\r\n|\r|\n")

parse_command("IDLE")  # build the parser once, outside any hypothesis deadline


def shape(command: Command) -> tuple:
    """A command as plain data: ((graph, word, sub), op, (graph, word, sub), ...), seconds."""
    items: list = []
    for i, term in enumerate(command.hybrid.terms):
        if i:
            items.append(command.hybrid.links[i - 1].op)
        items.append((term.graph, term.word, term.sub))
    return tuple(items), command.duration_s


def syntax_error(text: str) -> ScriptSyntaxError:
    with pytest.raises(ScriptSyntaxError) as info:
        parse_command(text)
    return info.value


# --- every rule ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        # the thesis' scripts
        ("IDLE", (((None, "IDLE", False),), None)),
        ("WALK", (((None, "WALK", False),), None)),
        ("Upper-Body TALK", ((("Upper-Body", "TALK", False),), None)),
        ("TALK and IDLE", (((None, "TALK", False), "and", (None, "IDLE", False)), None)),
        (
            "WALK with Upper-Body TALK",
            (((None, "WALK", False), "with", ("Upper-Body", "TALK", False)), None),
        ),
        (
            "WALK with Upper-Body TALK for 10 sec",
            (((None, "WALK", False), "with", ("Upper-Body", "TALK", False)), 10.0),
        ),
        (
            "WALK with Upper-Body TALK with Left-Hand WAVE",
            (
                (
                    (None, "WALK", False),
                    "with",
                    ("Upper-Body", "TALK", False),
                    "with",
                    ("Left-Hand", "WAVE", False),
                ),
                None,
            ),
        ),
        ("walk and bye for 2 min", (((None, "walk", False), "and", (None, "bye", False)), 120.0)),
        # Sub, any case, only in graph position
        ("Sub TALK", ((("Sub", "TALK", True),), None)),
        ("WALK with SUB TALK", (((None, "WALK", False), "with", ("SUB", "TALK", True)), None)),
        ("WALK with Sub", (((None, "WALK", False), "with", (None, "Sub", False)), None)),
        # chains of three, mixed operators, kept in order
        (
            "A and Upper-Body B with C",
            (((None, "A", False), "and", ("Upper-Body", "B", False), "with", (None, "C", False)), None),
        ),
        (
            "A with B and Left-Arm C for 1.5 min",
            (((None, "A", False), "with", (None, "B", False), "and", ("Left-Arm", "C", False)), 90.0),
        ),
        # siblings: ',' binds looser than 'and', ends the chain, needs no blank
        (
            "WALK with Left-Arm WAVE, Right-Arm CALL for 5 sec",
            (((None, "WALK", False), "with", ("Left-Arm", "WAVE", False), ",", ("Right-Arm", "CALL", False)), 5.0),
        ),
        (
            "Left-Arm WAVE and HAPPY,Right-Arm CALL, Head NOD",
            (
                (
                    ("Left-Arm", "WAVE", False),
                    "and",
                    (None, "HAPPY", False),
                    ",",
                    ("Right-Arm", "CALL", False),
                    ",",
                    ("Head", "NOD", False),
                ),
                None,
            ),
        ),
        ("Upper-Body to, left", ((("Upper-Body", "to", False), ",", (None, "left", False)), None)),  # soft words
        # durations: decimals, every unit spelling, no blank needed before the unit
        ("WALK for 2.5 sec", (((None, "WALK", False),), 2.5)),
        ("WALK for 0.25 min", (((None, "WALK", False),), 15.0)),
        ("WALK for 3 s", (((None, "WALK", False),), 3.0)),
        ("WALK for 3 secs", (((None, "WALK", False),), 3.0)),
        ("WALK for 1 second", (((None, "WALK", False),), 1.0)),
        ("WALK for 3 seconds", (((None, "WALK", False),), 3.0)),
        ("WALK for 2 mins", (((None, "WALK", False),), 120.0)),
        ("WALK for 1 minute", (((None, "WALK", False),), 60.0)),
        ("WALK for 2 minutes", (((None, "WALK", False),), 120.0)),
        ("WALK for 10sec", (((None, "WALK", False),), 10.0)),
        # keywords in any case; words that merely start with one are words
        (
            "WALK WITH Upper-Body TALK FOR 10 SEC",
            (((None, "WALK", False), "with", ("Upper-Body", "TALK", False)), 10.0),
        ),
        ("walk AnD bye fOr 2 MiN", (((None, "walk", False), "and", (None, "bye", False)), 120.0)),
        ("android and formal", (((None, "android", False), "and", (None, "formal", False)), None)),
        ("withdraw sec_1", ((("withdraw", "sec_1", False),), None)),
        ("s1 minute-2", ((("s1", "minute-2", False),), None)),
        # names: digits, '_', '-', '.', unicode letters
        ("dataset-1_walk_normal_001", (((None, "dataset-1_walk_normal_001", False),), None)),
        ("Left-Arm walk.v2", ((("Left-Arm", "walk.v2", False),), None)),
        ("_idle", (((None, "_idle", False),), None)),
        ("走路 with 上身 說話", (((None, "走路", False), "with", ("上身", "說話", False)), None)),
        # blanks and comments around and between
        (
            "  WALK \t with  Upper-Body\tTALK   # the thesis' example",
            (((None, "WALK", False), "with", ("Upper-Body", "TALK", False)), None),
        ),
        ("WALK#no blank before the comment", (((None, "WALK", False),), None)),
        ("WALK\n", (((None, "WALK", False),), None)),
        ("WALK\r\n", (((None, "WALK", False),), None)),
    ],
)
def test_command_shapes(text: str, expected: tuple) -> None:
    assert shape(parse_command(text)) == expected


def test_positions_and_spelling_are_kept() -> None:
    text = "  Walk  WITH Upper-Body TALK and Sub wave FOR 2.5  Sec  # comment"
    command = parse_command(text)
    walk, talk, wave = command.hybrid.terms
    assert (walk.line, walk.column, walk.word_column) == (1, 3, 3)
    assert (talk.graph, talk.column, talk.word_column) == ("Upper-Body", 14, 25)
    assert (wave.graph, wave.sub, wave.column, wave.word_column) == ("Sub", True, 34, 38)
    assert command.hybrid.links == (Link("with", 9), Link("and", 30))
    assert command.hybrid.ops == ("with", "and")
    assert command.column == 3
    assert command.source_text == "Walk  WITH Upper-Body TALK and Sub wave FOR 2.5  Sec"
    assert command.duration_text == "2.5  Sec"
    assert command.duration_s == 2.5
    assert str(talk) == "Upper-Body TALK"
    assert str(walk) == "Walk"


def test_hybrid_needs_one_link_between_each_pair_of_terms() -> None:
    term = Term(None, "WALK", False, 1, 1, 1)
    with pytest.raises(ValueError):
        Hybrid((), (Link("and", 6),))
    with pytest.raises(ValueError):
        Hybrid((term, term), ())
    assert Hybrid((term, term), (Link("and", 6),)).ops == ("and",)
    assert Hybrid((), ()).terms == ()  # TURN left 90: a goal and no motion


# --- scripts ------------------------------------------------------------------------------------


def test_script_lines_comments_blank_lines_and_line_endings() -> None:
    text = (
        "\ufeff# warm up\r\n"
        "IDLE\r\n"
        "\r\n"
        "   \t  \n"
        "WALK with Upper-Body TALK for 10 sec   # talk while walking\r"
        "walk and bye for 2 min\n"
        "  # done\n"
    )
    script = parse_script(text, source="demo.ms")
    assert script.source == "demo.ms"
    assert [c.line for c in script.commands] == [2, 5, 6]
    assert [c.source_text for c in script.commands] == [
        "IDLE",
        "WALK with Upper-Body TALK for 10 sec",
        "walk and bye for 2 min",
    ]
    assert [c.duration_s for c in script.commands] == [None, 10.0, 120.0]
    assert all(t.line == c.line for c in script.commands for t in c.hybrid.terms)


def test_empty_script_has_no_commands() -> None:
    script = parse_script("# nothing yet\n\n")
    assert script.commands == ()
    assert script.source is None


def test_script_lists_every_bad_line() -> None:
    text = "IDLE\nWALK with\n# fine\nWALK for 10 hours  # typo\nTALK and IDLE\r\nfor 2 sec\n"
    with pytest.raises(ScriptSyntaxError) as info:
        parse_script(text, source="demo.ms")
    error = info.value
    assert isinstance(error, ScriptError)
    assert [(p.line, p.column) for p in error.problems] == [(2, 10), (4, 13), (6, 1)]
    assert error.line is None and error.path == "demo.ms"
    assert str(error) == (
        "demo.ms: 3 lines have syntax errors:\n"
        "line 2, column 10: expected a motion name or tag after 'with', found the end of the line\n"
        "  WALK with\n"
        "           ^\n"
        "line 4, column 13: expected 'sec' or 'min' after 10, found 'hours'\n"
        "  WALK for 10 hours  # typo\n"
        "              ^\n"
        "line 6, column 1: expected a motion name or tag at the start of the command,"
        " found the keyword 'for'\n"
        "  for 2 sec\n"
        "  ^"
    )


def test_script_with_one_bad_line_names_file_and_line() -> None:
    with pytest.raises(ScriptSyntaxError) as info:
        parse_script("IDLE\n\nWALK and and BYE\n", source="demo.ms")
    error = info.value
    assert (error.line, error.column) == (3, 10)
    assert str(error) == (
        "demo.ms:3: column 10: expected a motion name or tag after 'and', found the keyword 'and'\n"
        "  WALK and and BYE\n"
        "           ^"
    )


# --- syntax errors ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "column", "message"),
    [
        ("WALK with", 10, "expected a motion name or tag after 'with', found the end of the line"),
        (
            "for 10 sec",
            1,
            "expected a motion name or tag at the start of the command, found the keyword 'for'",
        ),
        ("WALK for ten sec", 10, "expected a number after 'for', found 'ten'"),
        ("WALK for 10 hours", 13, "expected 'sec' or 'min' after 10, found 'hours'"),
        ("WALK for 2", 11, "expected 'sec' or 'min' after 2, found the end of the line"),
        ("WALK and and BYE", 10, "expected a motion name or tag after 'and', found the keyword 'and'"),
        ("WALK for 0 sec", 10, "duration must be positive, found 0"),
        ("WALK for 0.0 min", 10, "duration must be positive, found 0.0"),
        ("WALK for " + "9" * 400 + " min", 10, "duration is too long"),
        (
            "",
            1,
            "expected a motion name or tag at the start of the command, found the end of the line",
        ),
        (
            "WALK TALK IDLE",
            11,
            "expected 'and', 'with', 'for' or the end of the line after 'TALK', found 'IDLE'"
            " (a term is at most a graph name and a motion name)",
        ),
        (
            "WALK for 10 sec and TALK",
            17,
            "expected the end of the line after 'sec', found the keyword 'and' (the time ends the command)",
        ),
        (
            "WALK with min",
            11,
            "expected a motion name or tag after 'with', found the time unit 'min'"
            " (time units are reserved words)",
        ),
        (
            "WALK with 2WAVE",
            11,
            "expected a motion name or tag after 'with', found the number 2"
            " (names cannot start with a digit)",
        ),
        (
            "WALK, TALK with WAVE",
            12,
            "expected a motion name or tag, 'and', 'for' or the end of the line after 'TALK', found the keyword"
            " 'with'"
            " (siblings end the command: a 'with' after a ',' could hang below any of them)",
        ),
        (
            "WALK with Left-Arm WAVE,",
            25,
            "expected a motion name or tag after ',', found the end of the line",
        ),
        (
            "Left-Arm WAVE, Right-Arm CALL to (1, 2)",
            31,
            "a goal moves the whole body: it goes with the first motion, before any ','",
        ),
        ("WALK for -5 sec", 10, "duration must be positive, found -5"),
        (
            "WALK with -x",
            11,
            "expected a motion name or tag after 'with', found the character '-'"
            " (names use letters, digits, '_', '-' and '.')",
        ),
        ("WALK\nTALK", 5, "a command is one line (a script takes one per line)"),
    ],
)
def test_syntax_errors(text: str, column: int, message: str) -> None:
    error = syntax_error(text)
    assert isinstance(error, ScriptError)
    assert (error.column, error.line, error.path) == (column, None, None)
    (problem,) = error.problems
    assert (problem.line, problem.column, problem.message) == (1, column, message)
    shown, caret = error.caret.split("\n")
    assert caret == " " * (column - 1) + "^"
    assert str(error).startswith(f"column {column}: {message}\n")
    assert not LARK_NAMES.search(str(error))


def test_error_text_with_caret() -> None:
    assert str(syntax_error("WALK with")) == (
        "column 10: expected a motion name or tag after 'with', found the end of the line\n"
        "  WALK with\n"
        "           ^"
    )


def test_caret_lines_up_under_tabs_wide_and_invisible_characters() -> None:
    assert syntax_error("\tWALK !").caret == "\tWALK !\n\t     ^"
    assert syntax_error("走路 with !").caret == "走路 with !\n          ^"
    error = syntax_error("WALK\x00")
    assert error.caret == "WALK\ufffd\n    ^"
    assert "the character U+0000" in error.problems[0].message


def test_long_line_shows_a_window_around_the_caret() -> None:
    text = "a and " * 1000 + "and"
    error = syntax_error(text)
    shown, caret = error.caret.split("\n")
    assert shown.startswith("...") and len(shown) <= 110
    assert shown[caret.index("^") :].startswith("and")


def test_overlong_input_is_refused_fast() -> None:
    parse_command("a" * MAX_LINE_CHARS)
    error = syntax_error("a" * (MAX_LINE_CHARS + 1))
    assert "too long" in str(error)
    with pytest.raises(ScriptSyntaxError) as info:
        parse_script("IDLE\n" + "b " * MAX_LINE_CHARS + "\nWALK with\n")
    assert [p.line for p in info.value.problems] == [2, 3]
    with pytest.raises(ScriptError, match="script is too long"):
        parse_script("IDLE\n" * (MAX_SCRIPT_CHARS // 5 + 1))


# --- goals --------------------------------------------------------------------------------------


def goal_shape(text: str) -> tuple:
    """A command's goal as plain data: (kind, points as ((x, unit), (z, unit)), file, side,
    degrees), then the terms' words and the seconds."""
    command = parse_command(text)
    goal = command.goal
    assert goal is not None
    points = tuple(((p.x.value, p.x.unit), (p.z.value, p.z.unit)) for p in goal.points)
    words = tuple(str(t) for t in command.hybrid.terms)
    return (goal.kind, points, goal.path_file, goal.side, goal.degrees), words, command.duration_s


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        # to: bare numbers (the files' unit), every length unit, mixed, negative and decimal
        ("WALK to (600, 200)", (("to", (((600.0, None), (200.0, None)),), None, None, None), ("WALK",), None)),
        ("WALK to (6 m, 2 m)", (("to", (((6.0, "m"), (2.0, "m")),), None, None, None), ("WALK",), None)),
        ("WALK to (6m,2cm)", (("to", (((6.0, "m"), (2.0, "cm")),), None, None, None), ("WALK",), None)),
        ("WALK to (-1.5 MM, .5 in)", (("to", (((-1.5, "mm"), (0.5, "in")),), None, None, None), ("WALK",), None)),
        ("WALK to (3 ft, -.25)", (("to", (((3.0, "ft"), (-0.25, None)),), None, None, None), ("WALK",), None)),
        ("WALK TO (0, 0)", (("to", (((0.0, None), (0.0, None)),), None, None, None), ("WALK",), None)),
        # with parts and a duration, as commands take them
        (
            "RUN to (1000, 0) with Upper-Body TALK",
            (("to", (((1000.0, None), (0.0, None)),), None, None, None), ("RUN", "Upper-Body TALK"), None),
        ),
        (
            "WALK and HAPPY to (1, 2) with Upper-Body WAVE for 5 sec",
            (("to", (((1.0, None), (2.0, None)),), None, None, None), ("WALK", "HAPPY", "Upper-Body WAVE"), 5.0),
        ),
        (
            "Full-Body WALK to (1, 2)",
            (("to", (((1.0, None), (2.0, None)),), None, None, None), ("Full-Body WALK",), None),
        ),
        # along: points, a bare file name or a quoted path
        (
            "WALK along (0,0) (4,1) (6,5) for 20 sec",
            (
                ("along", (((0.0, None), (0.0, None)), ((4.0, None), (1.0, None)), ((6.0, None), (5.0, None))), None,
                 None, None),
                ("WALK",),
                20.0,
            ),
        ),
        ("WALK along path.json", (("along", (), "path.json", None, None), ("WALK",), None)),
        ("WALK ALONG my-path_2.CSV", (("along", (), "my-path_2.CSV", None, None), ("WALK",), None)),
        ('WALK along "paths/a b.csv"', (("along", (), "paths/a b.csv", None, None), ("WALK",), None)),
        # TURN and FACE: a command of their own, parts after `with`
        ("TURN left 90", (("turn", (), None, "left", 90.0), (), None)),
        ("turn RIGHT 45.5 for 2 s", (("turn", (), None, "right", 45.5), (), 2.0)),
        ("TURN left 90 with Upper-Body TALK", (("turn", (), None, "left", 90.0), ("Upper-Body TALK",), None)),
        ("FACE (1 m, -2 m)", (("face", (((1.0, "m"), (-2.0, "m")),), None, None, None), (), None)),
        (
            "FACE (0, 5) with WAVE and Left-Arm BYE for 3 sec",
            (("face", (((0.0, None), (5.0, None)),), None, None, None), ("WAVE", "Left-Arm BYE"), 3.0),
        ),
    ],
)
def test_goal_shapes(text: str, expected: tuple) -> None:
    assert goal_shape(text) == expected


def test_a_turn_is_a_signed_change_of_heading() -> None:
    assert parse_command("TURN left 90").goal.turn_radians == pytest.approx(math.pi / 2)
    assert parse_command("TURN right 45").goal.turn_radians == pytest.approx(-math.pi / 4)
    with pytest.raises(ValueError):
        _ = parse_command("FACE (1, 2)").goal.turn_radians


def test_goal_positions_and_spelling_are_kept() -> None:
    text = "  Walk  TO ( 6 m ,  -2.5 )  with Upper-Body TALK  for 2 s  # go"
    command = parse_command(text)
    goal = command.goal
    assert (goal.column, goal.text) == (9, "TO ( 6 m ,  -2.5 )")
    (point,) = goal.points
    assert (point.column, point.text) == (12, "( 6 m ,  -2.5 )")
    assert (point.x.column, point.z.column) == (14, 21)
    assert command.source_text == "Walk  TO ( 6 m ,  -2.5 )  with Upper-Body TALK  for 2 s"
    assert command.hybrid.links == (Link("with", 29),)
    along = parse_command('WALK along  "p.json"').goal
    assert (along.column, along.path_column) == (6, 13)
    assert parse_command("TURN left 90").hybrid == Hybrid((), ())


def test_soft_keywords_keep_names() -> None:
    """The goal words are keywords only where a goal can stand: clip names and tags spelled like
    them (old scripts) still parse as names everywhere else."""
    assert shape(parse_command("turn_left and walk-right")) == (
        ((None, "turn_left", False), "and", (None, "walk-right", False)),
        None,
    )
    assert shape(parse_command("TURN for 2 sec")) == (((None, "TURN", False),), 2.0)  # a tag TURN
    assert shape(parse_command("TURN")) == (((None, "TURN", False),), None)
    assert shape(parse_command("FACE with Upper-Body LEFT")) == (
        ((None, "FACE", False), "with", ("Upper-Body", "LEFT", False)),
        None,
    )
    assert shape(parse_command("WALK and left and right and m and in")) == (
        ((None, "WALK", False), "and", (None, "left", False), "and", (None, "right", False), "and",
         (None, "m", False), "and", (None, "in", False)),
        None,
    )
    assert shape(parse_command("to with along")) == (((None, "to", False), "with", (None, "along", False)), None)
    assert shape(parse_command("Upper-Body to with Left-Arm along for 1 s")) == (
        (("Upper-Body", "to", False), "with", ("Left-Arm", "along", False)),
        1.0,
    )
    assert shape(parse_command("Left-Arm left")) == ((("Left-Arm", "left", False),), None)
    assert parse_command("TURN and WALK to (1, 2)").goal.kind == "to"
    # what does change: a motion `to`/`along` after a graph name at the end, a graph named turn/face
    assert syntax_error("Upper-Body to").problems[0].message == (
        "expected a point '(x, z)' after 'to', found the end of the line"
    )
    assert syntax_error("turn WAVE").problems[0].message == (
        "expected 'left' or 'right' after 'turn', found 'WAVE'"
    )


@pytest.mark.parametrize(
    ("text", "column", "message"),
    [
        ("WALK to (1, )", 13, "expected a number after ',', found the character ')'"),
        ("WALK to", 8, "expected a point '(x, z)' after 'to', found the end of the line"),
        ("WALK to 1, 2", 9, "expected a point '(x, z)' after 'to', found the number 1"),
        ("WALK to (1 2)", 12, "expected a length unit (m, cm, mm, in, ft) or ',' after 1, found the number 2"),
        ("WALK to (6 km, 2)", 12, "expected a length unit (m, cm, mm, in, ft) or ',' after 6, found 'km'"),
        (
            "WALK to (6 s, 2)",
            12,
            "expected a length unit (m, cm, mm, in, ft) or ',' after 6, found the time unit 's'",
        ),
        ("WALK to (1, 2", 14, "expected a length unit (m, cm, mm, in, ft) or ')' after 2, found the end of the line"),
        ("WALK to (1e3, 2)", 11, "expected a length unit (m, cm, mm, in, ft) or ',' after 1, found 'e3'"),
        ("WALK to (" + "9" * 400 + ", 1)", 10, "number is too large"),
        (
            "WALK to (1, 2) m",
            16,
            "expected 'and', 'with', 'for' or the end of the line after ')', found 'm'",
        ),
        ("WALK along (1,2)", 6, "a path needs at least two points (for one, say 'to (x, z)')"),
        (
            "WALK along",
            11,
            "expected a point '(x, z)' or a path file (.json or .csv) after 'along', found the end of the line",
        ),
        ("WALK along path.txt", 12, "a path file is .json or .csv, found 'path.txt'"),
        (
            "WALK along paths/p.csv",
            17,
            "expected 'and', 'with', 'for' or the end of the line after 'paths', found the character '/'"
            " (a path holding folders goes in double quotes: along \"paths/...\")",
        ),
        ('WALK along  ""', 13, "a path file is .json or .csv, found ''"),
        ("WALK along (0, 0) p.json", 19, "expected a point '(x, z)', 'and', 'with', 'for' or the end of the line"
         " after ')', found 'p.json'"),
        ("TURN up 90", 6, "expected 'left' or 'right' after 'TURN', found 'up'"),
        ("TURN 90", 6, "expected 'left' or 'right' after 'TURN', found the number 90"),
        ("TURN left", 10, "expected a number after 'left', found the end of the line"),
        ("TURN left 0", 11, "a turn is more than 0 and at most 360 degrees, found 0"),
        ("TURN right  -90", 13, "a turn is more than 0 and at most 360 degrees, found -90"),
        ("TURN left 400", 11, "a turn is more than 0 and at most 360 degrees, found 400"),
        ("TURN left 90 and", 14, "expected 'with', 'for' or the end of the line after 90, found the keyword 'and'"),
        ("FACE 1, 2", 6, "expected a point '(x, z)' after 'FACE', found the number 1"),
        ("WALK to (1,2) with TALK to (3,4)", 25, "a command has one goal, and this is a second ('to' at column 6)"),
        ("TURN left 90 with WALK to (1,2)", 24, "a command has one goal, and this is a second ('TURN' at column 1)"),
        ("WALK with A to (3,4)", 13, "a goal moves the whole body: it goes with the first motion, before any 'with'"),
        ("WALK to (1,2) to (3,4)", 15, "expected 'and', 'with', 'for' or the end of the line after ')', found 'to'"),
        ("(1, 2)", 1, "expected a motion name or tag at the start of the command, found the character '('"
         " (names use letters, digits, '_', '-' and '.')"),
    ],
)
def test_goal_syntax_errors(text: str, column: int, message: str) -> None:
    error = syntax_error(text)
    (problem,) = error.problems
    assert (problem.column, problem.message) == (column, message)
    assert error.caret.split("\n")[1] == " " * (column - 1) + "^"
    assert not LARK_NAMES.search(re.sub(r"'[^']*'", "", message))


# --- completion ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "partial", "kinds"),
    [
        ("", "", {"graph", "motion", "turn", "face"}),
        ("WA", "WA", {"graph", "motion", "turn", "face"}),
        ("WALK ", "", {"motion", "to", "along", "and", "with", "sibling", "for", "end"}),
        ("WALK with Upper-Body T", "T", {"motion", "and", "with", "sibling", "for", "end"}),  # no goal after `with`
        ("WALK with Upper-Body TALK ", "", {"and", "with", "sibling", "for", "end"}),
        ("WALK and ", "", {"graph", "motion"}),
        ("WALK for ", "", {"number"}),
        ("WALK for 10 s", "s", {"unit"}),
        ("WALK for 10 sec ", "", {"end"}),
        ("WALK and and ", "", set()),
        ("WALK # and ", "", set()),
        ("WALK ! ", "", set()),
        # goals
        ("Upper-Body TALK ", "", {"to", "along", "and", "with", "sibling", "for", "end"}),
        ("WALK to ", "", {"point"}),
        ("WALK to (", "", {"number"}),
        ("WALK to (6 ", "", {"length", "comma"}),
        ("WALK to (6 c", "c", {"length", "comma"}),
        ("WALK to (6 m, -2", "-2", {"number"}),  # the cursor in a number
        ("WALK to (6 m, 2 m", "m", {"length", "close"}),
        ("WALK to (6 m, 2 m) ", "", {"and", "with", "sibling", "for", "end"}),
        ("WALK along ", "", {"point", "file"}),
        ("WALK along (0, 0) ", "", {"point", "and", "with", "sibling", "for", "end"}),
        ("TURN ", "", {"direction"}),
        ("TURN r", "r", {"direction"}),
        ("TURN left ", "", {"number"}),
        ("TURN left 90 ", "", {"with", "for", "end"}),
        ("FACE ", "", {"point"}),
        ("TURN for ", "", {"number"}),  # a tag TURN
        # siblings: no goal after a ',', no 'with' after a sibling
        ("WALK with Left-Arm WAVE, ", "", {"graph", "motion"}),
        ("WALK with Left-Arm WAVE, Right-Arm CALL ", "", {"and", "sibling", "for", "end"}),
        ("Left-Arm WAVE, CALL ", "", {"motion", "and", "sibling", "for", "end"}),
        ("WALK to (6 m, 2 m), ", "", {"graph", "motion"}),
    ],
)
def test_completion_context(text: str, partial: str, kinds: set[str]) -> None:
    assert completion_context(text) == (partial, frozenset(kinds))


# --- generated and fuzzed input -----------------------------------------------------------------

ASCII_WORDS = st.from_regex(r"[A-Za-z_][A-Za-z0-9_.\-]{0,12}", fullmatch=True).filter(
    lambda w: w.lower() not in RESERVED | SOFT
)
KEYWORD_CASES = st.sampled_from(sorted(RESERVED)).flatmap(
    lambda w: st.tuples(*(st.sampled_from((c.lower(), c.upper())) for c in w)).map("".join)
)
VOCABULARY = st.one_of(
    KEYWORD_CASES,
    ASCII_WORDS,
    st.sampled_from(["Sub", "Upper-Body", "WALK", "IDLE", "10", "2.5", "0", "-", ".", "#", "!"]),
    st.sampled_from(["to", "along", "TURN", "FACE", "left", "right", "(", ")", ",", "-2.5", ".5", "m", "in"]),
    st.sampled_from(['"p.json"', "p.csv", '"', "(1, 2)", "(-3 m,4cm)"]),
    st.from_regex(r"[0-9]{1,4}(\.[0-9]{1,3})?", fullmatch=True),
)
BLANKS = st.sampled_from([" ", "  ", "\t", " # note ", "\n", "\r\n", "\r", ""])
# 2 s as in the other fuzz tests: 500 ms failed on a 0.5 ms case when the machine was loaded
PROPERTY = settings(max_examples=300, deadline=2000, suppress_health_check=[HealthCheck.too_slow])
FUZZ = budget(25)


@st.composite
def valid_commands(draw: st.DrawFn) -> tuple[str, tuple, tuple | None]:
    """A command drawn from the grammar itself, with the shape it must parse to and its goal."""
    items: list = []
    parts: list[str] = []
    first_end = 0
    for i in range(draw(st.integers(1, 4))):
        if i:
            op = draw(st.sampled_from(["and", ","] if "," in items else ["and", "with", ","]))  # siblings end it
            items.append(op)
            parts.append(draw(st.sampled_from([op, op.upper(), op.title()])))
        graph = draw(st.one_of(st.none(), ASCII_WORDS, st.sampled_from(["Sub", "sub"])))
        word = draw(ASCII_WORDS)
        items.append((graph, word, graph is not None and graph.lower() == "sub"))
        parts.extend([word] if graph is None else [graph, word])
        first_end = first_end or len(parts)
    goal = None
    if draw(st.booleans()):  # `to (x, z)` after the first term, in any unit or none
        x, z = draw(st.integers(-10_000, 10_000)) / 100, draw(st.integers(-10_000, 10_000)) / 100
        unit = draw(st.sampled_from([None, "m", "cm", "MM", "in", "ft"]))
        written = f"{x:g}" if unit is None else f"{x:g}{draw(st.sampled_from(['', ' ']))}{unit}"
        keyword = draw(st.sampled_from(["to", "TO", "To"]))
        parts[first_end:first_end] = [keyword, f"({written},", f"{z:g})"]
        goal = (x, None if unit is None else unit.lower(), z)
    seconds = None
    if draw(st.booleans()):
        value = draw(st.integers(1, 10_000))
        unit = draw(st.sampled_from(["s", "sec", "SECS", "second", "min", "Minutes"]))
        seconds = float(value) * (60.0 if unit.lower().startswith("min") else 1.0)
        parts.extend(["for", str(value), unit])
    gaps = draw(st.lists(st.sampled_from([" ", "  ", "\t"]), min_size=len(parts), max_size=len(parts)))
    text = "".join(g + p for g, p in zip(gaps, parts, strict=True))
    return text, (tuple(items), seconds), goal


@PROPERTY
@given(valid_commands())
def test_generated_commands_parse_to_their_shape(case: tuple[str, tuple, tuple | None]) -> None:
    text, expected, goal = case
    command = parse_command(text)
    assert shape(command) == expected
    assert command.source_text == text.strip()
    if goal is None:
        assert command.goal is None
    else:
        (point,) = command.goal.points
        assert (point.x.value, point.x.unit, point.z.value, point.z.unit) == (*goal, None)


def check_positions(command: Command, line: str) -> None:
    """Every position the AST reports points at what it says is there."""
    hybrid = command.hybrid
    assert len(hybrid.links) == max(len(hybrid.terms) - 1, 0)
    assert line[command.column - 1 :].startswith(command.source_text)
    for term in hybrid.terms:
        assert line[term.column - 1 :].startswith(term.graph or term.word)
        assert line[term.word_column - 1 :].startswith(term.word)
    for link in hybrid.links:
        assert line[link.column - 1 : link.column - 1 + len(link.op)].lower() == link.op
    if command.duration_s is not None:
        assert 0 < command.duration_s < float("inf")
    goal = command.goal
    if goal is not None:
        assert line[goal.column - 1 :].startswith(goal.text) and goal.text.split()[0].lower() == goal.kind
        for point in goal.points:
            assert line[point.column - 1 :].startswith(point.text)
            for c in (point.x, point.z):
                assert float(re.match(r"-?[0-9.]+", line[c.column - 1 :]).group()) == c.value


def check_error(error: ScriptSyntaxError, lines: list[str]) -> None:
    assert error.problems
    for problem in error.problems:
        assert 1 <= problem.column <= len(problem.text) + 1
        assert problem.text == lines[problem.line - 1]
        assert problem.caret.split("\n")[1].endswith("^")
        assert not LARK_NAMES.search(re.sub(r"'[^']*'", "", problem.message))


def run_command(text: str) -> None:
    try:
        command = parse_command(text)
    except ScriptSyntaxError as error:
        check_error(error, [text.removesuffix("\n").removesuffix("\r")])
    else:
        check_positions(command, text)


def run_script(text: str) -> None:
    lines = LINE_BREAK.split(text.removeprefix("\ufeff"))
    try:
        script = parse_script(text)
    except ScriptSyntaxError as error:
        check_error(error, lines)
    else:
        for command in script.commands:
            check_positions(command, lines[command.line - 1])


@pytest.mark.fuzz
@FUZZ
@given(st.text(max_size=300))
def test_fuzz_any_text(text: str) -> None:
    run_command(text)
    run_script(text)
    completion_context(text)


@pytest.mark.fuzz
@FUZZ
@given(st.lists(st.tuples(VOCABULARY, BLANKS), max_size=40))
def test_fuzz_vocabulary_sequences(pairs: list[tuple[str, str]]) -> None:
    text = "".join(w + b for w, b in pairs)
    run_command(text)
    run_script(text)
    completion_context(text)


@pytest.mark.fuzz
@FUZZ
@given(st.lists(st.one_of(VOCABULARY, st.text(max_size=4)), max_size=60))
def test_fuzz_words_glued_and_spaced(words: list[str]) -> None:
    for text in ("".join(words), " ".join(words)):
        run_command(text)
        run_script(text)
        completion_context(text)


def test_a_line_written_again_is_parsed_once_at_its_own_line(monkeypatch):
    """A script of 199,000 WALK lines parses in a dictionary look-up a line, not 199,000 parses."""
    from mlmg.script import parser

    calls = []
    real = parser._parse_line
    monkeypatch.setattr(parser, "_parse_line", lambda text, number: calls.append(number) or real(text, number))
    script = parse_script("WALK with Upper-Body TALK\n" * 300 + "IDLE\n")
    assert calls == [1, 301]
    assert [c.line for c in script.commands] == list(range(1, 302))
    assert {t.line for t in script.commands[299].hybrid.terms} == {300}


def test_a_goal_line_written_again_keeps_its_goal():
    first, again = parse_script("WALK to (1, 2)\nWALK to (1, 2)\n").commands
    assert first.goal is not None
    assert again.goal == first.goal
    assert again.line == 2


def test_many_bad_lines_list_twenty_then_count_the_rest():
    """20,000 bad lines printed 60,001 lines of errors; now 20 with their carets, and a count."""
    with pytest.raises(ScriptSyntaxError) as info:
        parse_script("1\n" * 5000 + "WALK\n" + "?\n" * 5)
    error = info.value
    assert len(error.problems) == 20 and error.more == 4985
    assert str(error).startswith("5,005 lines have syntax errors:\n")
    assert str(error).endswith("\nand 4,985 more lines with syntax errors")
    assert len(str(error).splitlines()) == 1 + 20 * 3 + 1
