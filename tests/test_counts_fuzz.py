"""Huge counts, the class of bad input that once hung or flooded: scripts of many lines (repeated
and bad), cut lists of many clips of one file, worker counts and scheduler addresses. Each gives
its result or a clean error, with every line accounted for and a bounded message, never a hang."""

from __future__ import annotations

import time

import pytest
import tomli_w
from conftest import REPO
from fuzzing import budget
from hypothesis import given
from hypothesis import strategies as st

from mlmg.construct.executors import check_executor
from mlmg.errors import BuildError, ConfigError, ScriptError
from mlmg.project import load_project
from mlmg.project.config import MAX_CLIPS, MAX_CUT_SHARE
from mlmg.runtime.controller import Controller
from mlmg.script import parse_script
from mlmg.script.parser import MAX_LISTED_LINES, MAX_SCRIPT_CHARS, ScriptSyntaxError
from mlmg.script.runner import ScriptRunner

pytestmark = pytest.mark.fuzz

HANG_SECONDS = 30.0  # far above what each input takes (a 1 MB script parses in about 2 s here)
LINES = st.sampled_from(["WALK", "IDLE for 2 sec", "WALK with Upper-Body TALK", "1", "?", "WALKK", "Full-Body TALK",
                         "", "# a comment", "walk_normal and", "TALK for 0 sec"])  # fmt: skip


@budget(10)
@given(st.lists(st.tuples(LINES, st.integers(1, 20_000)), min_size=1, max_size=5))
def test_many_lines_parse_in_bounded_time_each_one_counted(runs):
    lines = [line for line, n in runs for _ in range(n)]
    text = "\n".join(lines)[:MAX_SCRIPT_CHARS]
    written = [line for line in text.split("\n") if line.split("#", 1)[0].strip()]
    started = time.perf_counter()
    try:
        script = parse_script(text)
        assert len(script.commands) == len(written)
    except ScriptSyntaxError as exc:
        assert len(exc.problems) <= MAX_LISTED_LINES
        assert str(exc).count("\n") <= 3 * MAX_LISTED_LINES + 1
        assert 0 < len(exc.problems) + exc.more <= len(written)
    assert time.perf_counter() - started < HANG_SECONDS


@budget(10)
@given(st.lists(st.tuples(st.sampled_from(["WALK", "IDLE", "WALKK", "Uper-Body WAVE", "Left-Arm WAVE"]),
                          st.integers(1, 3_000)), min_size=1, max_size=4))  # fmt: skip
def test_many_lines_resolve_in_bounded_time_with_a_bounded_message(sample_graph, runs):
    script = parse_script("\n".join(word for word, n in runs for _ in range(n)))
    runner = ScriptRunner(Controller(sample_graph, start="walk_normal", seed=0))
    started = time.perf_counter()
    try:
        assert len(runner.resolve_script(script)) == len(script.commands)
    except ScriptError as exc:
        listed = str(exc).count("\nline ")
        assert 0 < listed <= MAX_LISTED_LINES
        assert (listed == MAX_LISTED_LINES) == ("more" in str(exc).rsplit("\n", 1)[-1])
    assert time.perf_counter() - started < HANG_SECONDS


@budget(8)
@given(st.one_of(st.integers(1, 40), st.integers(1, MAX_CLIPS + 10)), st.floats(0.0, 6.0), st.floats(0.05, 7.0))
def test_many_cuts_of_one_file_load_or_are_refused_before_copying(tmp_path_factory, count, start, length):
    folder = tmp_path_factory.mktemp("cuts")
    clip = {"file": "dataset-1_walk_normal_001.bvh", "start": round(start, 3), "end": round(start + length, 3)}
    config = {"name": "cuts", "up": "y", "clip_dir": str(REPO / "data" / "bandai-namco-1"),
              "layers": [{"name": "Full-Body", "root": "joint_Root"}],
              "clips": [{**clip, "name": f"c{i}"} for i in range(count)]}  # fmt: skip
    path = folder / "cuts.toml"
    path.write_text(tomli_w.dumps(config))
    started = time.perf_counter()
    try:
        project = load_project(path)
        assert len(project.clips) == count
        assert sum(c.n_frames for c in project.clips) <= MAX_CUT_SHARE * 195  # the file's frames
    except ConfigError as exc:
        assert str(exc).startswith(f"{path}: "), str(exc)
    assert time.perf_counter() - started < HANG_SECONDS


ADDRESSES = st.from_regex(r"(tcp://)?[a-z0-9.]{1,12}(:[0-9]{0,7})?", fullmatch=True)


@budget(50)
@given(st.one_of(st.none(), st.text(max_size=30), ADDRESSES), st.one_of(st.none(), st.integers(-(2**63), 2**63)))
def test_any_worker_count_or_scheduler_address_is_checked_before_any_cluster(scheduler, workers):
    try:
        check_executor(scheduler, workers)
    except BuildError as exc:
        assert "\n" not in str(exc)
        return
    assert workers is None or workers >= 1
