"""The project config: the bundled example, mlmg init, and each kind of bad config."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from conftest import EXAMPLE_CONFIG, SAMPLES

from mlmg.errors import ConfigError
from mlmg.project import load_project
from mlmg.project.config import load_config, parse_config
from mlmg.project.init import write_default_config

MINIMAL = """
clip_dir = "{clip_dir}"
[[layers]]
name = "Full-Body"
root = "joint_Root"
{extra_layers}
[[clips]]
file = "dataset-1_walk_normal_001.bvh"
name = "walk"
tags = ["WALK"]
[[clips]]
file = "dataset-1_bye_normal_001.bvh"
name = "bye"
tags = ["BYE", "IDLE"]
{extra}
"""


def write(tmp_path: Path, extra: str = "", extra_layers: str = "") -> Path:
    path = tmp_path / "p.toml"
    path.write_text(MINIMAL.format(clip_dir=SAMPLES.as_posix(), extra=extra, extra_layers=extra_layers))
    return path


def test_bundled_example_loads(sample_project):
    names = [layer.name for layer in sample_project.layers]
    assert names == ["Full-Body", "Upper-Body", "Left-Arm", "Right-Arm"]
    assert sample_project.parents == [-1, 0, 1, 1]
    walk = [c.name for c in sample_project.clips].index("walk_normal")
    assert "WALK" in sample_project.tags(walk, 0)
    assert sample_project.tags(walk, 1) == ("SWING_HAND",)
    assert len(sample_project.clips) == len(list(SAMPLES.glob("*.bvh")))


def test_forbidden_group_in_example(sample_project):
    names = [c.name for c in sample_project.clips]
    allowed = sample_project.allowed_pairs(0)
    bow, run = names.index("bow_normal"), names.index("run_happy")
    assert not allowed[bow, run] and not allowed[run, bow]
    assert allowed[bow, names.index("walk_normal")]
    assert sample_project.allowed_pairs(1)[bow, run]  # the rule names Full-Body only


def test_allow_rules_restrict_to_their_groups(tmp_path):
    rule = '[[transitions]]\nrule = "allow"\nbetween = ["walk"]\nand = ["walk"]\n'
    project = load_project(write(tmp_path, rule))
    allowed = project.allowed_pairs(0)
    assert np.array_equal(allowed, np.eye(2, dtype=bool))


def test_init_writes_a_loadable_config(tmp_path):
    folder = tmp_path / "clips"
    folder.mkdir()
    for f in sorted(SAMPLES.glob("dataset-1_walk_*.bvh"))[:2] + [SAMPLES / "dataset-1_bye_normal_001.bvh"]:
        shutil.copy(f, folder)
    out = tmp_path / "project.toml"
    [(path, config, _)] = write_default_config(folder, out)
    assert path == out and config["build"]["fps"] == 30
    assert [x["root"] for x in config["layers"]] == ["joint_Root", "Spine", "Shoulder_L", "Shoulder_R"]
    project = load_project(out)
    by_name = {c.name: c for c in project.clips}
    assert "bye_normal_001" in by_name and by_name["bye_normal_001"].tags == ("BYE", "NORMAL")
    with pytest.raises(ConfigError, match="already exists"):
        write_default_config(folder, out)


@pytest.mark.parametrize(
    ("extra", "extra_layers", "message"),
    [
        ("[build]\nwindwo = 3\n", "", r"build\.windwo: unknown key"),
        ("[build]\nwindow = 'ten'\n", "", r"build\.window: .*integer"),
        ("[build]\nthreshold = -1\n", "", r"build\.threshold: -1 is outside the allowed range 0 < threshold"),
        ("[build]\nthreshold = 1\nthreshold_quantile = 0.1\n", "", "either threshold or threshold_quantile"),
        ('[[transitions]]\nrule = "ban"\nbetween = ["a"]\nand = ["b"]\n', "", r"transitions\[0\]\.rule"),
        ("", '[[layers]]\nname = "Arm"\nroot = "Shoulder_X"\n', "no joint named 'Shoulder_X'.*Shoulder_"),
        ("", '[[layers]]\nname = "Arm"\nroot = "Shoulder_L"\nweights = { Head = 2.0 }\n', "not in the layer"),
        ("", '[[layers]]\nname = "Arm"\nroot = "Shoulder_L"\nweights = { Hnad_L = 2.0 }\n', "Hnad_L"),
        (
            "",
            '[[layers]]\nname = "A"\nroot = "Chest"\nexclude = ["Shoulder_L"]\n'
            '[[layers]]\nname = "B"\nroot = "Shoulder_L"\n[[layers]]\nname = "C"\nroot = "Spine"\n'
            'exclude = ["Neck"]\n',
            "share joints but neither contains",
        ),
        ("", '[[layers]]\nname = "Full-Body"\nroot = "Spine"\n', "defined twice"),
    ],
)
def test_bad_configs_name_the_key(tmp_path, extra, extra_layers, message):
    path = write(tmp_path, extra, extra_layers)
    with pytest.raises(ConfigError, match=message) as info:
        load_project(path)
    assert str(path) in str(info.value)


def test_toml_syntax_error_names_the_line(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text('name = "x"\n[[layers]\nname = 1\n')
    with pytest.raises(ConfigError, match=r"bad\.toml:2: not valid TOML"):
        load_config(path)


def test_unknown_layer_in_clip_tags(tmp_path):
    text = MINIMAL.format(clip_dir=SAMPLES.as_posix(), extra="", extra_layers="").replace(
        'tags = ["WALK"]', 'tags = ["WALK"]\nlayer_tags = { Uper-Body = ["SWING"] }'
    )
    with pytest.raises(ConfigError, match="clips\\[0\\] names layer 'Uper-Body'"):
        parse_config(text, "x.toml")


def test_missing_clip_file_and_duplicate_names(tmp_path):
    path = write(tmp_path, '[[clips]]\nfile = "nope.bvh"\n')
    with pytest.raises(ConfigError, match="'nope.bvh' not found"):
        load_project(path)
    path = write(tmp_path, '[[clips]]\nfile = "dataset-1_run_happy_001.bvh"\nname = "WALK"\n')
    with pytest.raises(ConfigError, match=r"clips\[2\] is named 'WALK' like clips\[0\]: every clip needs its own name"):
        load_project(path)


def test_a_long_take_cut_into_clips_that_share_its_file(tmp_path):
    """Two [[clips]] of one file, from 0 to 2 s and from 2 s on: each is those frames of the file
    (read once), with its own name and tags; a cut past the file's end names the clip and the
    file's length."""
    cut = MINIMAL.format(clip_dir=SAMPLES.as_posix(), extra="", extra_layers="").replace(
        'name = "walk"\ntags = ["WALK"]',
        'name = "walk_start"\nend = 2.0\ntags = ["START"]\n[[clips]]\nfile = "dataset-1_walk_normal_001.bvh"\n'
        'name = "walk_rest"\nstart = 2.0\ntags = ["WALK"]',
    )
    path = tmp_path / "cut.toml"
    path.write_text(cut)
    project = load_project(path)
    whole = load_project(write(tmp_path)).clips[0]
    start, rest = project.clips[0], project.clips[1]
    assert (start.name, start.tags, rest.name, rest.tags) == ("walk_start", ("START",), "walk_rest", ("WALK",))
    assert start.n_frames == 60 and rest.n_frames == whole.n_frames - 60
    np.testing.assert_array_equal(np.concatenate([start.rotations, rest.rotations]), whole.rotations)
    path.write_text(cut.replace("start = 2.0", "start = 20.0"))
    with pytest.raises(ConfigError, match=r"clips\[1\]: start = 20 s is past the end of dataset-1_walk_normal_001.bvh, "
                                          r"which lasts 6.5 s \(195 frames at 30 fps\)"):
        load_project(path)
    path.write_text(cut.replace("end = 2.0", "end = 0.5\nstart = 1.0"))
    with pytest.raises(ConfigError, match=r"clips\[0\]: start \(1 s\) must come before end \(0.5 s\)"):
        load_project(path)


def test_example_config_parses_on_its_own():
    config = load_config(EXAMPLE_CONFIG)
    assert config.build.in_frames(30.0).window == 10


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        ("[build]\noms_segment = 1180591620717411303424\n",  # 2**70
         "build.oms_segment: 1180591620717411303424 is outside the allowed range 1 <= oms_segment <= 1000000"),
        ("[build]\nsame_clip_gap = 1180591620717411303424\n",  # reached numba as a TypingError
         "build.same_clip_gap: 1180591620717411303424 is outside the allowed range 1 <= same_clip_gap <= 1000000"),
        ("[build]\nthreshold = inf\n", "build.threshold: inf is outside the allowed range 0 < threshold <= 1000000"),
        ("[build]\nthreshold = nan\n", "build.threshold: nan is outside the allowed range 0 < threshold <= 1000000"),
        ("[build]\nwindow = 1000000000\n",
         "build.window: 1000000000 is outside the allowed range 2 <= window <= 1000000"),
        ("[build]\ntile = 1000000\n", "build.tile: 1000000 is outside the allowed range 64 <= tile <= 8192"),
        ("[build]\nfps = 1e9\n", "build.fps: 1000000000.0 is outside the allowed range 1 <= fps <= 10000"),
        ("[build]\nceiling = -inf\n", "build.ceiling: -inf is outside the allowed range 0 < ceiling <= 1000000"),
        ("[build]\nwindow_seconds = 1e300\n",
         "build.window_seconds: 1e+300 is outside the allowed range 0 < window_seconds <= 3600"),
        ("[build]\ntransitions_per_clip = 9223372036854775807\n",
         "build.transitions_per_clip: 9223372036854775807 is outside the allowed range "
         "0 <= transitions_per_clip <= 1000000"),
        ('[[transitions]]\nrule = "threshold"\nthreshold = 1e400\nbetween = ["walk"]\nand = ["bye"]\n',
         "transitions[0].threshold: inf is outside the allowed range 0 < threshold <= 1000000"),
    ],
)
def test_numbers_out_of_bounds_name_the_key_and_the_range(tmp_path, extra, message):
    """Every number has an upper bound and must be finite: the message is the key and its range."""
    path = write(tmp_path, extra)
    with pytest.raises(ConfigError) as info:
        load_project(path)
    assert str(info.value) == f"{path}: {message}"


def test_layer_numbers_out_of_bounds(tmp_path):
    for layer, message in [
        ("threshold = inf", "layers[1].threshold: inf is outside the allowed range 0 < threshold <= 1000000"),
        ("weights = { Hand_L = 1e9 }",
         "layers[1].weights: weights['Hand_L'] is 1000000000.0, outside the allowed range 0 <= weight <= 1000000"),
        ("weights = { Hand_L = nan }", "layers[1].weights.Hand_L: Input should be a finite number"),
    ]:
        path = write(tmp_path, extra_layers=f'[[layers]]\nname = "Arm"\nroot = "Shoulder_L"\n{layer}\n')
        with pytest.raises(ConfigError) as info:
            load_project(path)
        assert str(info.value) == f"{path}: {message}"


def test_a_time_key_that_gives_too_many_frames(tmp_path):
    """Each key is within its bounds, but an hour at 10,000 fps is 36 million frames."""
    path = write(tmp_path, "[build]\nfps = 10000\nwindow_seconds = 3600\n")
    with pytest.raises(ConfigError) as info:
        load_project(path)
    assert str(info.value) == f"{path}: a time key gives 36,000,000 frames at 10000 fps, above the 1,000,000 allowed"


def test_toml_nested_100k_deep(tmp_path):
    """tomllib recurses per level: 100,000 nested arrays were a RecursionError."""
    path = tmp_path / "deep.toml"
    path.write_text("x = " + "[" * 100_000 + "]" * 100_000 + "\n")
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert str(info.value) == f"{path}: not a config: tables or arrays nested too deep"


def test_a_cut_list_past_the_clip_limit_is_refused_in_one_line():
    from mlmg.project.config import MAX_CLIPS

    clips = "".join(f'[[clips]]\nfile = "a.bvh"\nname = "c{i}"\n' for i in range(MAX_CLIPS + 1))
    with pytest.raises(ConfigError) as info:
        parse_config('[[layers]]\nname = "Full-Body"\nroot = "Hips"\n' + clips, "many.toml")
    assert str(info.value) == "many.toml: clips: 10,001 entries, at most 10,000 allowed"
