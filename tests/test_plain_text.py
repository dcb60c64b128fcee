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
