"""The build's profile: `mlmg build` keeps each phase's seconds and peak memory beside the graph,
`mlmg info` shows them, and the graph itself (its content digest) is the same as without them."""

from __future__ import annotations

import json
import mmap
import re
import resource
import time
import tomllib
import zipfile
from pathlib import Path

import numpy as np
import pytest
import tomli_w
from conftest import EXAMPLE_CONFIG, SAMPLES
from typer.testing import CliRunner

from mlmg.apps.cli import app
from mlmg.construct.layers import build_multilayer
from mlmg.construct.profile import SAMPLE_SECONDS, Profile
from mlmg.graph.store import MANIFEST, content_digest, save_graph
from mlmg.project import load_project

runner = CliRunner()
CLIPS = ["walk_normal", "run_happy", "bow_tired"]
LAYER_PHASES = ("scan", "candidates", "threshold", "bridges", "pruning", "paths", "diagnostics", "oms")


def small_config(folder):  # noqa: ANN001, ANN201 - a Path in, a Path out
    """The sample config's four layers over three clips, with no threshold (the coverage search runs)."""
    config = tomllib.loads(EXAMPLE_CONFIG.read_text())
    config["clip_dir"] = str(SAMPLES)
    config["clips"] = [c for c in config["clips"] if c["name"] in CLIPS]
    config.pop("transitions", None)
    config["build"].pop("threshold", None)
    for layer in config["layers"]:
        layer.pop("threshold", None)
    path = folder / "small.toml"
    path.write_bytes(tomli_w.dumps(config).encode("utf-8"))
    return path


def test_build_keeps_a_profile_of_every_phase_that_sums_to_its_time_and_info_shows_it(tmp_path):
    config, graph = small_config(tmp_path), tmp_path / "g.mlmg"
    result = runner.invoke(app, ["build", str(config), "-o", str(graph), "--no-cache"], env={"COLUMNS": "160"})
    assert result.exit_code == 0, result.output
    wall = float(re.search(r"wrote .* in ([0-9.]+) s", result.output.replace("\n", "")).group(1))
    with zipfile.ZipFile(graph) as zf:
        stored = json.loads(zf.read(MANIFEST))["build_profile"]
    profile = Profile.from_json(stored)
    layers = [layer["name"] for layer in tomllib.loads(config.read_text())["layers"]]
    for name in layers:
        assert [p.phase for p in profile.phases if p.layer == name] == list(LAYER_PHASES)
    assert {"load clips", "forward kinematics", "save"} <= {p.phase for p in profile.phases if p.layer is None}
    # the phases cover the build from loading to saving, nothing twice (the time it reports, to 0.1 s)
    assert abs(profile.seconds - wall) <= 0.02 * wall + 0.06
    assert all(p.peak_bytes > 10e6 for p in profile.phases)  # the interpreter itself is more
    assert "where the build's" in result.output
    info = runner.invoke(app, ["info", str(graph)], env={"COLUMNS": "160"})
    assert info.exit_code == 0, info.output
    table = info.output[info.output.index("where the build's") :]
    assert all(phase in table for phase in LAYER_PHASES)


def test_the_profile_leaves_the_graph_as_it_is(tmp_path):
    config = small_config(tmp_path)
    built = runner.invoke(app, ["build", str(config), "-o", str(tmp_path / "cli.mlmg"), "--no-cache"])
    assert built.exit_code == 0, built.output
    save_graph(build_multilayer(load_project(config)), tmp_path / "api.mlmg")
    assert (tmp_path / "cli.mlmg").read_bytes() != (tmp_path / "api.mlmg").read_bytes()  # the profile differs
    assert content_digest(tmp_path / "cli.mlmg") == content_digest(tmp_path / "api.mlmg")


@pytest.mark.skipif(not Path("/proc/self/statm").exists(), reason="the sampler reads /proc")
def test_each_phase_peak_is_its_own_and_the_process_high_water_mark_stays():
    profile = Profile.started()
    held = mmap.mmap(-1, 50_000_000)  # pages of its own (freed heap may hold an array's), touched
    np.frombuffer(held, dtype=np.uint8)[:] = 1
    time.sleep(5 * SAMPLE_SECONDS)  # seen by the sampler even where the process once held more
    held.close()
    profile.lap("big")  # the 50 MB were held in this phase only
    profile.lap("small")
    profile.close()
    big, small = profile.phases
    assert profile.per_phase_peak
    assert big.peak_bytes - small.peak_bytes > 40e6
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 >= big.peak_bytes  # not reset
