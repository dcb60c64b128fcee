"""Names from a user's files are printed as they are: never read as rich markup or emoji codes."""

from __future__ import annotations

from pathlib import Path

from typer.testing import CliRunner

from mlmg.apps.cli import app

_BVH = """HIERARCHY
ROOT [bold]hips[/]
{
OFFSET 0 0 0
CHANNELS 3 Xposition Yposition Zposition
JOINT :smile:
{
OFFSET 0 1 0
CHANNELS 1 Zrotation
End Site
{
OFFSET 0 1 0
}
}
}
MOTION
Frames: 1
Frame Time: 0.0333333
0 0 0 0
"""


def test_info_prints_markup_like_names_verbatim(tmp_path: Path):
    path = tmp_path / "[red]clip:x:.bvh"
    path.write_text(_BVH)
    result = CliRunner().invoke(app, ["info", str(path)])
    assert result.exit_code == 0, result.output
    assert "[red]clip:x:.bvh" in result.output
    assert "[bold]hips[/]" in result.output and ":smile:" in result.output


def test_an_error_about_a_markup_like_name_is_one_plain_line(tmp_path: Path):
    path = tmp_path / "[red]broken:x:.bvh"
    path.write_text(_BVH.replace("Frames: 1", "Frames: 2"))
    result = CliRunner().invoke(app, ["info", str(path)])
    assert result.exit_code == 2
    assert result.output.startswith(f"error: {path}:")
    assert "[red]broken:x:.bvh" in result.output and "file is truncated" in result.output


HOSTILE = "\u001b[2J\u001b]0;pwned\u0007"  # clears the terminal and sets its title when printed raw


def test_names_from_a_graph_file_reach_the_terminal_with_control_characters_escaped(sample_graph_path, tmp_path):
    """A clip named with escape sequences cleared the terminal; one with a line break split info's
    table. Every place a name reaches a terminal (info, explain, run's explanations and summary)
    prints it escaped, on its own line."""
    import sys

    sys.path.insert(0, str(Path(__file__).parent))
    from graph_files import read_parts, write_parts

    meta, arrays = read_parts(sample_graph_path)
    walks = [i for i, c in enumerate(meta["clips"]) if c["name"].startswith("walk_")]
    meta["clips"][walks[0]]["name"] = "walk" + HOSTILE
    meta["clips"][walks[1]]["name"] = "walk\nsplit"
    meta["name"] = "graph\u0007"
    graph = write_parts(tmp_path / "hostile.mlmg", meta, arrays)
    outputs = [  # wide: a table cell never wraps a name
        CliRunner(env={"COLUMNS": "400"}).invoke(app, ["info", str(graph)]),
        CliRunner(env={"COLUMNS": "400"}).invoke(app, ["explain", str(graph), "WALK"]),
        CliRunner(env={"COLUMNS": "400"}).invoke(app, ["run", str(graph), "-c", "WALK", "--seconds", "1",
                                                   "-o", str(tmp_path / "o.bvh")]),
    ]
    for result in outputs:
        assert result.exit_code == 0, result.output
        assert not any(ch in result.output for ch in "\u001b\u0007"), result.output
        assert "walk\\x1b[2J\\x1b]0;pwned\\x07" in result.output
        assert "walk\\nsplit" in result.output and "\nsplit" not in result.output
