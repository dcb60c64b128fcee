"""The command line as a user meets it: versions, summaries, errors without tracebacks, and the
main job (build, run, write) end to end."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

from conftest import EXAMPLE_CONFIG, REPO, SAMPLES
from typer.testing import CliRunner

import mlmg
from mlmg.apps.cli import app, print_run_summary
from mlmg.apps.repl import Session
from mlmg.apps.synthesis import run_script
from mlmg.runtime.controller import Settings
from mlmg.script import parse_script

runner = CliRunner()


def test_version_and_help():
    result = runner.invoke(app, ["--version"])
    assert result.exit_code == 0 and mlmg.__version__ in result.output
    result = runner.invoke(app, ["--help"], env={"COLUMNS": "120"})
    assert result.exit_code == 0
    listed = re.findall(r"^│ (\w+)  ", result.output, re.M)  # the rows of the Commands box
    assert {"info", "init", "build", "run", "explain", "repl", "serve", "view", "demo", "plot"} <= set(listed)


def test_help_shows_no_type_after_a_flag_and_no_line_break_inside_a_sentence():
    shown = runner.invoke(app, ["build", "--help"], env={"COLUMNS": "200"}).output
    rows = {m.group(1): m.group(2) for m in re.finditer(r"^│ (--[\w-]+)\s+(?:-\w\s+)?(.*?)\s*│$", shown, re.M)}
    assert rows["--force"] == "Replace an output file even if it is read-only."
    assert rows["--no-cache"] == "Keep no tiles (a stopped build starts over)."
    assert rows["--help"] == "Show this message and exit."
    assert rows["--output"].startswith("<str> ")
    lines = [line.strip() for line in shown.splitlines()]
    assert "Finished tiles are cached: a stopped build resumes, an edited clip recomputes only its tiles." in lines


def test_info_on_a_clip_and_a_graph(sample_graph_path):
    result = runner.invoke(app, ["info", str(SAMPLES / "dataset-1_walk_normal_001.bvh")])
    assert result.exit_code == 0
    assert "Hand_L" in result.output and "frames 195" in result.output and "Upper-Body (Spine)" in result.output
    result = runner.invoke(app, ["info", str(sample_graph_path)], env={"COLUMNS": "200"})
    assert result.exit_code == 0
    assert "Full-Body" in result.output and "transitions" in result.output and "best OMS match" in result.output


def test_user_errors_are_one_line_and_exit_2(tmp_path):
    bad = tmp_path / "bad.bvh"
    bad.write_text("HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 0\n")
    # a real process: no traceback may reach the terminal
    proc = subprocess.run([sys.executable, "-m", "mlmg", "info", str(bad)], capture_output=True, text=True, cwd=REPO)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr and "bad.bvh:4" in proc.stderr
    result = runner.invoke(app, ["build", str(tmp_path / "missing.toml"), "-o", str(tmp_path / "g.mlmg")])
    assert result.exit_code == 2 and "cannot read the config" in result.output
    result = runner.invoke(app, ["run", str(tmp_path / "missing.mlmg"), "-c", "WALK"])
    assert result.exit_code == 2 and "no such graph file" in result.output


def test_run_writes_bvh_and_events(sample_graph_path, tmp_path):
    out = tmp_path / "walk.bvh"
    result = runner.invoke(
        app,
        [
            "run",
            str(sample_graph_path),
            "-c",
            "WALK for 2 sec",
            "-c",
            "WALK with Upper-Body TALK for 2 sec",
            "-o",
            str(out),
        ],
    )
    assert result.exit_code == 0, result.output
    clip = mlmg.load_bvh(out)
    assert clip.n_frames > 4 * 30
    events = json.loads(out.with_suffix(".events.json").read_text())
    assert {"metrics", "events", "problems"} <= events.keys()
    layers = {e["layer"] for e in events["events"] if e["event"] == "arrive"}
    assert {"Full-Body", "Upper-Body"} <= layers
    assert "foot skating" in result.output


def test_run_lists_every_bad_line_before_playing(sample_graph_path, tmp_path):
    script = tmp_path / "bad.ms"
    script.write_text("WALK\nWALK with Upper-Body TALKK\nIDLE for 2 sec\nFull-Body WAV\n")
    out = tmp_path / "never.bvh"
    result = runner.invoke(app, ["run", str(sample_graph_path), str(script), "-o", str(out)])
    assert result.exit_code == 2
    assert "line 2" in result.output and "line 4" in result.output and "TALKK" in result.output
    assert not out.exists()


def test_demo_without_serving(tmp_path, monkeypatch):
    monkeypatch.chdir(REPO)
    result = runner.invoke(
        app, ["demo", str(EXAMPLE_CONFIG), "--out", str(tmp_path), "--no-serve"], env={"COLUMNS": "200"}
    )
    assert result.exit_code == 0, result.output
    assert (tmp_path / "bandai.mlmg").is_file() and (tmp_path / "demo.bvh").is_file()
    assert mlmg.load_bvh(tmp_path / "demo.bvh").n_frames > 30 * 20


def test_init_example_copies_a_sample_project_that_loads_from_its_new_folder(tmp_path):
    from mlmg.project import load_project

    dest = tmp_path / "my project"
    result = runner.invoke(app, ["init", "--example", str(dest)])
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in dest.iterdir()) == ["bandai-namco-1", "bandai.toml", "demo.ms"]
    assert (dest / "bandai-namco-1" / "LICENSE").read_text().startswith("Attribution-NonCommercial 4.0")
    project = load_project(dest / "bandai.toml")
    assert len(project.clips) == 21
    assert all(Path(c.source).is_relative_to(dest) for c in project.clips)
    again = runner.invoke(app, ["init", "--example", str(dest)])
    assert again.exit_code == 2 and "not an empty folder" in again.output
    neither = runner.invoke(app, ["init"])
    assert neither.exit_code == 2 and "--example DIR" in neither.output


def test_the_run_summary_counts_the_blends_that_stand_in_for_a_graph_way(sample_graph, tmp_path, capsys):
    """Blend-ins (a part whose graph had no way to its target in time) and forced blends back are
    named in the summary when a run has them, and only then."""
    script = parse_script("WALK with Upper-Body guide_tired for 2 sec")
    for settings, shown in ((Settings(), False), (Settings(fade_in_seconds=1.0), True)):
        result = run_script(sample_graph, script, start="walk_normal", seed=0, settings=settings)
        fades = sum(e["event"] == "fade-in" for e in result.events)
        print_run_summary(result, tmp_path / "x.bvh", tmp_path / "x.events.json", sample_graph.fps)
        text = " ".join(capsys.readouterr().out.split())
        assert (fades > 0) == shown
        assert (f"blend-ins {fades} (a part whose graph had no quick way to its target)" in text) == shown


def test_run_settings_take_effect(sample_graph_path, tmp_path):
    """`--set KEY=VALUE` reaches the controller: with fade_in_seconds=1 the upper body, whose way
    to guide_tired takes 2.45 s, blends in; with the default it takes the graph's way."""
    fades = {}
    for pairs in ([], ["--set", "fade_in_seconds=1", "--set", "foot_lock=off"]):
        out = tmp_path / f"run{len(pairs)}.bvh"
        result = runner.invoke(app, ["run", str(sample_graph_path), "-c", "WALK with Upper-Body guide_tired for 2 sec",
                                     "--start", "walk_normal", "-o", str(out), *pairs])  # fmt: skip
        assert result.exit_code == 0, result.output
        events = json.loads(out.with_suffix(".events.json").read_text())["events"]
        fades[len(pairs)] = sum(e["event"] == "fade-in" for e in events)
    assert fades == {0: 0, 4: 1}


def test_the_repl_plays_with_the_settings_given(sample_graph):
    settings = Settings().with_pairs(["blending=inertialize", "early_children=yes"])
    assert settings.blending == "inertialize" and settings.early_children is True
    assert Session(sample_graph, settings=settings).controller.settings == settings


def test_output_to_a_pipe_is_not_wrapped_even_with_a_narrow_terminal_on_stdin():
    """``mlmg info clip.bvh | cat`` from a 40-column terminal: each line comes whole (rich would take
    the width of stdin's terminal and break ``Y up (detected)`` mid-phrase)."""
    import fcntl
    import os
    import pty
    import struct
    import termios

    leader, follower = pty.openpty()
    fcntl.ioctl(follower, termios.TIOCSWINSZ, struct.pack("HHHH", 25, 40, 0, 0))
    env = {k: v for k, v in os.environ.items() if k not in ("COLUMNS", "LINES")}
    try:
        command = [sys.executable, "-m", "mlmg", "info", str(SAMPLES / "dataset-1_walk_normal_001.bvh")]
        proc = subprocess.run(command, stdin=follower, capture_output=True, text=True, cwd=REPO, env=env, timeout=120)
    finally:
        os.close(follower)
        os.close(leader)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert "joints 22, channels 132, frames 195, fps 30.000, duration 6.50 s, Y up (detected)" in lines
    guess = "Full-Body (joint_Root), Upper-Body (Spine), Left-Arm (Shoulder_L), Right-Arm (Shoulder_R)"
    assert f"layers mlmg init would guess: {guess}" in lines
