"""`mlmg init` on real folders: one config per skeleton, names and tags Motion Script can say."""

from __future__ import annotations

import shutil

import pytest
from conftest import SAMPLES
from typer.testing import CliRunner

from mlmg.apps.cli import app
from mlmg.names import is_script_word
from mlmg.project import load_project
from mlmg.project.init import write_default_config
from mlmg.script import parse_command
from mlmg.script.parser import ScriptSyntaxError

runner = CliRunner()


def test_a_folder_of_two_skeletons_gets_a_config_each(tmp_path):
    """Three clips of the sample skeleton and two whose spine joint is named otherwise (another
    naming of the same rig): one graph needs one skeleton, so init writes two configs and says
    which clips went where and how the skeletons differ; each loads on its own."""
    folder = tmp_path / "mixed"
    folder.mkdir()
    for f in ("dataset-1_walk_happy_001.bvh", "dataset-1_bye_normal_001.bvh", "dataset-1_run_happy_001.bvh"):
        shutil.copy(SAMPLES / f, folder)
    for f in ("dataset-1_walk_normal_001.bvh", "dataset-1_guide_normal_001.bvh"):
        text = (SAMPLES / f).read_text()
        (folder / f"other_{f}").write_text(text.replace("JOINT Spine\n", "JOINT Spine1\n", 1))
    out = tmp_path / "project.toml"
    result = runner.invoke(app, ["init", str(folder), "-o", str(out)], env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    said = " ".join(result.output.split())  # as one line, whatever the terminal's width
    assert "clips of 2 skeletons" in said
    assert "joint #2 is 'Spine' in one and 'Spine1' in the other" in said
    first, second = tmp_path / "project-1.toml", tmp_path / "project-2.toml"
    assert f"wrote {first}: 3 clips" in said and f"wrote {second}: 2 clips" in said
    assert not out.exists()
    a, b = load_project(first), load_project(second)
    assert sorted(c.name for c in a.clips) == ["bye_normal_001", "run_happy_001", "walk_happy_001"]
    assert sorted(c.name for c in b.clips) == ["guide_normal_001", "walk_normal_001"]
    assert b.skeleton.names[2] == "Spine1" and [layer.root for layer in b.layers][1] == "Spine1"
    result = runner.invoke(app, ["init", str(folder), "-o", str(out)])
    assert result.exit_code == 2 and "project-1.toml already exists" in result.output


@pytest.mark.parametrize(
    ("word", "said"),
    [
        ("walk_not-confident_001", True), ("Walk-Fast_02", True), ("NOT-CONFIDENT", True), ("walk.v2", True),
        ("_2nd", True), ("上身", True), ("2ND", False), ("001", False), ("and", False), ("S", False),
        ("Mins", False), ("-x", False), ("sec_1", True), ("android", True),
    ],
)  # fmt: skip
def test_script_words_agree_with_the_grammar(word, said):
    assert is_script_word(word) is said
    if said:
        [term] = parse_command(word).hybrid.terms
        assert term.word == word and term.graph is None
    else:
        with pytest.raises(ScriptSyntaxError):
            parse_command(word)


def test_names_and_tags_from_awkward_file_names_are_script_words(tmp_path):
    folder = tmp_path / "clips"
    folder.mkdir()
    for name in ("Walk-Fast_02", "01_run", "take_2nd_and_s", "Bye.Wave_Happy", "walk 1", "walk_1"):
        shutil.copy(SAMPLES / "dataset-1_walk_normal_001.bvh", folder / f"{name}.bvh")
    [(path, config, _)] = write_default_config(folder, tmp_path / "p.toml")
    by_file = {c["file"]: c for c in config["clips"]}
    assert {by_file["walk 1.bvh"]["name"], by_file["walk_1.bvh"]["name"]} == {"walk_1", "walk_1_2"}  # cleaned alike
    load_project(path)  # which needs every name its own
    assert by_file["01_run.bvh"]["name"] == "clip_01_run" and by_file["01_run.bvh"]["tags"] == ["RUN"]
    assert by_file["take_2nd_and_s.bvh"]["tags"] == ["TAKE"]  # 2ND, AND and S cannot be said
    assert by_file["Walk-Fast_02.bvh"]["tags"] == ["WALK-FAST"]
    assert by_file["Bye.Wave_Happy.bvh"]["tags"] == ["BYE", "WAVE", "HAPPY"]
    for clip in config["clips"]:
        for word in [clip["name"], *clip["tags"]]:
            [term] = parse_command(f"{word} with Upper-Body {word.lower()}").hybrid.terms[:1]
            assert term.word == word


def test_clips_too_short_for_a_transition_are_left_out_and_named(tmp_path):
    """A T-pose file (one frame) and a clip shorter than the window beside real takes: the build
    refuses such clips, so init leaves them out of the config, says which, and the config builds."""
    from mlmg.construct.layers import build_multilayer
    from mlmg.motion.bvh import load_bvh, save_bvh

    folder = tmp_path / "takes"
    folder.mkdir()
    for f in ("dataset-1_walk_happy_001.bvh", "dataset-1_bye_normal_001.bvh"):
        shutil.copy(SAMPLES / f, folder)
    walk = load_bvh(folder / "dataset-1_walk_happy_001.bvh")
    save_bvh(walk.frames(0, 1), folder / "dataset-1_tpose_001.bvh")
    save_bvh(walk.frames(0, 10), folder / "dataset-1_short_001.bvh")  # the window is 10 frames at 30 fps
    out = tmp_path / "project.toml"
    result = runner.invoke(app, ["init", str(folder), "-o", str(out)], env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    said = " ".join(result.output.split())
    left_out = "dataset-1_short_001.bvh, dataset-1_tpose_001.bvh"
    assert f"left out 2 clips shorter than a window and a frame: {left_out}" in said
    assert f"wrote {out}: 2 clips" in said
    project = load_project(out)
    assert sorted(c.name for c in project.clips) == ["bye_normal_001", "walk_happy_001"]
    assert len(build_multilayer(project).clips) == 2


def test_init_on_a_folder_whose_clips_are_in_subfolders_names_them(tmp_path, monkeypatch):
    """Only the folder itself is read (one config names one folder's clips); a folder whose BVH files
    are all below it says so and names the subfolders that hold them, with the command for one."""
    monkeypatch.chdir(tmp_path)
    for sub in ("clips/walks", "clips/gestures/waves"):
        (tmp_path / sub).mkdir(parents=True)
    shutil.copy(SAMPLES / "dataset-1_walk_happy_001.bvh", tmp_path / "clips/walks")
    shutil.copy(SAMPLES / "dataset-1_walk_normal_001.bvh", tmp_path / "clips/walks")
    shutil.copy(SAMPLES / "dataset-1_bye_normal_001.bvh", tmp_path / "clips/gestures/waves")
    result = runner.invoke(app, ["init", "clips"])
    assert result.exit_code == 2
    assert result.output == (
        "error: no .bvh, .glb or .gltf files in clips (subfolders are not searched; .bvh files below it: "
        "clips/gestures/waves: 1, "
        "clips/walks: 2): run `mlmg init clips/gestures/waves`, or put one project's clips in one folder\n"
    )
    assert not (tmp_path / "project.toml").exists()


def test_build_on_a_folder_says_to_init_it_first(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "clips").mkdir()
    result = runner.invoke(app, ["build", "clips/"])
    assert result.exit_code == 2
    assert result.output == ("error: clips is a folder, and a build reads a project config: write one with "
                             "`mlmg init clips -o project.toml`, then `mlmg build project.toml`\n")  # fmt: skip
