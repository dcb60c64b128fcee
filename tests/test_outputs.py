"""Outputs: checked before work starts, written whole, written as a pair, and a killed writer's
leftovers cleaned up by the next write to the same target."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import REPO
from typer.testing import CliRunner

from mlmg.apps.cli import app
from mlmg.errors import OutputError
from mlmg.fileio import atomic_write_bytes, atomic_write_files, check_writable


def test_check_writable_refuses_what_cannot_be_written(tmp_path: Path):
    with pytest.raises(OutputError, match="is a directory"):
        check_writable(tmp_path)
    with pytest.raises(OutputError, match="does not exist"):
        check_writable(tmp_path / "missing" / "x.bvh")
    with pytest.raises(OutputError, match="empty"):
        check_writable("")


def test_a_read_only_target_is_refused_unless_forced(tmp_path: Path):
    """The mode is what the user said (os.access says yes to root), so the check reads the mode bits."""
    locked = tmp_path / "keep.bvh"
    locked.write_text("mine")
    locked.chmod(0o444)
    with pytest.raises(OutputError, match="read-only; pass --force"):
        check_writable(locked)
    assert locked.read_text() == "mine"
    assert check_writable(locked, force=True) == locked


def test_a_pair_is_written_together_and_a_failed_one_leaves_the_old_pair(tmp_path: Path):
    a, b = tmp_path / "out.bvh", tmp_path / "out.events.json"
    atomic_write_files({a: b"one", b: b"1"})
    assert (a.read_bytes(), b.read_bytes()) == (b"one", b"1")
    with pytest.raises(OutputError, match="cannot write"):
        atomic_write_files({a: b"two", tmp_path / "no-such-dir" / "x": b"2"})
    assert (a.read_bytes(), b.read_bytes()) == (b"one", b"1")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.bvh", "out.events.json"]


_KILLED_MID_PAIR = """
import os, sys
from pathlib import Path
import mlmg.fileio as f
target = Path(sys.argv[1])
real_replace = os.replace
calls = []
def replace_then_die(src, dst):
    real_replace(src, dst)
    calls.append(dst)
    os._exit(9)  # killed between the two renames
f.os.replace = replace_then_die
f.atomic_write_files({target: b"new bvh", target.with_suffix(".events.json"): b"new events"})
"""


def test_a_kill_between_the_renames_is_rolled_forward_by_the_next_write(tmp_path: Path):
    target = tmp_path / "run.bvh"
    events = target.with_suffix(".events.json")
    atomic_write_files({target: b"old bvh", events: b"old events"})
    done = subprocess.run([sys.executable, "-c", _KILLED_MID_PAIR, str(target)], check=False)
    assert done.returncode == 9
    assert target.read_bytes() == b"new bvh" and events.read_bytes() == b"old events"  # half a pair
    atomic_write_bytes(target, b"newest bvh")  # the next write to the target finishes the last one first
    assert target.read_bytes() == b"newest bvh" and events.read_bytes() == b"new events"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.bvh", "run.events.json"]


def test_temporaries_of_a_dead_writer_are_removed_and_a_live_ones_kept(tmp_path: Path):
    target = tmp_path / "g.mlmg"
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    stale = tmp_path / f".g.mlmg.{dead.stdout.strip()}.abc.tmp"
    live = tmp_path / f".g.mlmg.{os.getpid()}.xyz.tmp"
    stale.write_bytes(b"half")
    live.write_bytes(b"in progress")
    atomic_write_bytes(target, b"graph")
    assert not stale.exists() and live.exists() and target.read_bytes() == b"graph"


@pytest.mark.parametrize("seconds", ["inf", "nan", "0", "-1", "1e308"])
def test_run_refuses_seconds_out_of_range(seconds: str, tmp_path: Path):
    result = CliRunner().invoke(app, ["run", str(tmp_path / "none.mlmg"), "-c", "walk", "--seconds", seconds])
    assert result.exit_code == 2
    assert "--seconds must be a number of seconds above 0 and at most 3600" in result.output


def test_run_refuses_a_negative_seed_and_a_script_that_is_not_utf8(tmp_path: Path):
    result = CliRunner().invoke(app, ["run", str(tmp_path / "none.mlmg"), "-c", "walk", "--seed", "-1"])
    assert result.exit_code == 2 and "greater than or equal to 0" in result.output
    script = tmp_path / "bad.ms"
    script.write_bytes(b"WALK\nTALK \xff\n")
    result = CliRunner().invoke(app, ["run", str(tmp_path / "none.mlmg"), str(script)])
    assert result.exit_code == 2
    assert f"{script}:2: the script is not UTF-8 text" in result.output


def test_run_checks_its_output_before_loading_anything(tmp_path: Path):
    result = CliRunner().invoke(app, ["run", str(tmp_path / "none.mlmg"), "-c", "walk", "-o", str(tmp_path)])
    assert result.exit_code == 2
    assert "is a directory" in result.output and "none.mlmg" not in result.output  # the graph was never opened


def _dead_pid() -> str:
    return subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True, check=True).stdout.strip()  # fmt: skip


@pytest.mark.parametrize("command", ["build", "run-graph", "run-script", "run-link"])
def test_an_output_that_is_an_input_is_refused_before_anything_is_read(command: str, tmp_path: Path):
    """`build p.toml -o p.toml`, `run g.mlmg -c WALK -o g.mlmg`, the script as -o, and the graph
    through a link: each input is left as it was (the check comes before any file is opened)."""
    config, graph, script = tmp_path / "p.toml", tmp_path / "g.mlmg", tmp_path / "s.ms"
    for path in (config, graph, script):
        path.write_bytes(b"mine")
    (tmp_path / "link.mlmg").symlink_to(graph)
    args = {
        "build": ["build", str(config), "-o", str(config)],
        "run-graph": ["run", str(graph), "-c", "WALK", "-o", str(graph)],
        "run-script": ["run", str(graph), str(script), "-o", str(script)],
        "run-link": ["run", str(tmp_path / "link.mlmg"), "-c", "WALK", "-o", str(graph)],
    }[command]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 2
    assert "is an input of this command" in result.output
    assert all(p.read_bytes() == b"mine" for p in (config, graph, script))


def test_only_regular_files_are_replaced_and_a_trailing_slash_means_a_folder(tmp_path: Path):
    with pytest.raises(OutputError, match="not a regular file"):
        check_writable("/dev/null")
    assert Path("/dev/null").is_char_device()
    with pytest.raises(OutputError, match="names a folder"):
        check_writable(f"{tmp_path}/newdir/")
    assert not (tmp_path / "newdir").exists()


def test_names_too_long_for_the_folder_are_refused_before_work(tmp_path: Path):
    """A 249-character graph name fits the folder (255) but its temporary does not; a run's -o
    whose own temporary fits is refused for its events file's (NAME.events.json is 8 longer)."""
    with pytest.raises(OutputError, match="name is too long"):
        check_writable(tmp_path / ("g" * 244 + ".mlmg"))
    result = CliRunner().invoke(app, ["run", str(tmp_path / "none.mlmg"), "-c", "WALK",
                                      "-o", str(tmp_path / ("r" * 226 + ".bvh"))])  # fmt: skip
    assert result.exit_code == 2 and "name is too long: 238 bytes" in result.output


@pytest.mark.parametrize(
    "record", ['[["/x/victim", "/x/precious"]]', "5", '[["a"]]', "{", '[[".out.bvh.1.ab.tmp", "../out.bvh"]]']
)
def test_a_journal_that_is_not_mlmgs_is_refused_and_never_acted_on(record: str, tmp_path: Path):
    victim, precious = tmp_path / "victim", tmp_path / "precious"
    victim.write_bytes(b"victim")
    precious.write_bytes(b"precious")
    record = record.replace("/x/", f"{tmp_path}/")
    journal = tmp_path / ".out.bvh.pair"
    journal.write_text(record)
    with pytest.raises(OutputError, match="not a journal mlmg wrote"):
        atomic_write_files({tmp_path / "out.bvh": b"new", tmp_path / "out.events.json": b"{}"})
    assert victim.read_bytes() == b"victim" and precious.read_bytes() == b"precious"
    assert journal.read_text() == record and not (tmp_path / "out.bvh").exists()


def test_a_folder_named_as_a_journal_is_refused_not_followed(tmp_path: Path):
    (tmp_path / ".out.events.json.pair").mkdir()
    with pytest.raises(OutputError, match="not a small regular file"):
        atomic_write_files({tmp_path / "out.bvh": b"new", tmp_path / "out.events.json": b"{}"})
    assert (tmp_path / ".out.events.json.pair").is_dir() and not (tmp_path / "out.bvh").exists()


def test_a_journals_temporary_made_by_another_user_is_refused(tmp_path: Path, monkeypatch):
    target = tmp_path / "out.bvh"
    tmp = tmp_path / f".out.bvh.{_dead_pid()}.abcdefgh.tmp"
    tmp.write_bytes(b"planted")
    (tmp_path / ".out.bvh.pair").write_text(f'[["{tmp}", "{target}"]]')
    monkeypatch.setattr(os, "geteuid", lambda: os.getuid() + 1)  # as if the file were someone else's
    with pytest.raises(OutputError, match="not a file this user made"):
        atomic_write_files({target: b"new", tmp_path / "out.events.json": b"{}"})
    assert not target.exists()


def test_orphan_clean_up_matches_names_literally_and_removes_only_regular_files(tmp_path: Path):
    """`-o '[ab].bvh'` once deleted `.a.bvh.PID.y.tmp`, another output's temporary (a glob), and a
    folder or a link named like an orphan gave a traceback or could be followed."""
    pid = _dead_pid()
    other = tmp_path / f".a.bvh.{pid}.y.tmp"
    other.write_bytes(b"another output's")
    folder = tmp_path / f".[ab].bvh.{pid}.z.tmp"
    folder.mkdir()
    kept = tmp_path / "kept"
    kept.write_bytes(b"kept")
    link = tmp_path / f".[ab].bvh.{pid}.w.tmp"
    link.symlink_to(kept)
    orphan = tmp_path / f".[ab].bvh.{pid}.v.tmp"
    orphan.write_bytes(b"half")
    no_pid = tmp_path / f".[ab].bvh.{'9' * 20}.u.tmp"  # no process has such a PID (os.kill overflowed)
    no_pid.write_bytes(b"not ours")
    atomic_write_bytes(tmp_path / "[ab].bvh", b"motion")
    assert other.exists() and folder.is_dir() and link.is_symlink() and kept.read_bytes() == b"kept"
    assert no_pid.exists()
    assert not orphan.exists() and (tmp_path / "[ab].bvh").read_bytes() == b"motion"


def test_init_refuses_a_folder_name_and_one_of_its_clips_as_output(tmp_path: Path):
    clips = tmp_path / "clips"
    clips.mkdir()
    clip = clips / "walk.bvh"
    clip.write_bytes((REPO / "data" / "bandai-namco-1" / "dataset-1_walk_normal_001.bvh").read_bytes())
    folder = CliRunner().invoke(app, ["init", str(clips), "-o", f"{tmp_path}/newdir/"])
    assert folder.exit_code == 2 and "names a folder" in folder.output and not (tmp_path / "newdir").exists()
    own = CliRunner().invoke(app, ["init", str(clips), "-o", str(clip), "--force"])
    assert own.exit_code == 2 and "is an input of this command" in own.output
    assert clip.read_bytes().startswith(b"HIERARCHY")
