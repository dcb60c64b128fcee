"""Resampling clips to the project rate: slerp for rotations, linear for translations."""

from __future__ import annotations

import shutil

import numpy as np
from conftest import SAMPLES
from scipy.spatial.transform import Rotation, Slerp
from typer.testing import CliRunner

from mlmg.apps.cli import app
from mlmg.construct.layers import build_multilayer
from mlmg.motion.bvh import load_bvh, save_bvh
from mlmg.motion.resample import resample
from mlmg.project import load_project
from mlmg.project.init import write_default_config


def test_upsampling_keeps_the_original_frames_and_lasts_as_long(walk_clip):
    up = resample(walk_clip, 120.0)
    assert up.fps == 120.0 and up.n_frames == walk_clip.n_frames * 4  # 195 frames at 30 fps: 6.5 s
    assert np.allclose(up.rotations[-4:], up.rotations[-4])  # past the last source frame it holds
    # every 4th frame is an original one, exactly (up to the quaternion's sign)
    same = up.rotations[::4]
    dots = np.abs(np.sum(same * walk_clip.rotations, axis=-1))
    assert np.allclose(dots, 1.0, atol=1e-12)
    assert np.allclose(up.translations[::4], walk_clip.translations)
    back = resample(up, walk_clip.fps)
    assert back.n_frames == walk_clip.n_frames
    assert np.allclose(np.abs(np.sum(back.rotations * walk_clip.rotations, axis=-1)), 1.0, atol=1e-9)


def test_in_between_frames_match_scipy_slerp(walk_clip):
    """The vectorized path against scipy's Slerp, joint by joint, at 2.5x the rate (the file's
    "Frame Time: 0.0333333" stands for 30 fps)."""
    out = resample(walk_clip, 75.0)
    times = np.arange(walk_clip.n_frames) / 30.0
    at = np.minimum(np.arange(out.n_frames) / out.fps, times[-1])  # past the last frame its pose holds
    for j in (0, 3, 11):
        ref = Slerp(times, Rotation.from_quat(walk_clip.rotations[:, j]))(at).as_quat()
        assert np.allclose(np.abs(np.sum(ref * out.rotations[:, j], axis=-1)), 1.0, atol=1e-9)
    lerp = np.interp(at, times, walk_clip.translations[:, 1, 0])
    assert np.allclose(out.translations[:, 1, 0], lerp)


def test_a_project_resamples_clips_to_its_rate(tmp_path, walk_clip):
    """A folder of 30 fps clips and one 60 fps clip: init picks 30 (most of the time is at 30),
    the 60 fps clip is resampled once when the project loads, and seconds become frames at 30."""
    folder = tmp_path / "clips"
    folder.mkdir()
    for f in ("dataset-1_walk_happy_001.bvh", "dataset-1_bye_normal_001.bvh"):
        shutil.copy(SAMPLES / f, folder)
    save_bvh(resample(walk_clip, 60.0), folder / "walk_normal_60fps.bvh")
    [(path, config, _)] = write_default_config(folder, tmp_path / "p.toml")
    assert config["build"]["fps"] == 30
    said = CliRunner().invoke(app, ["init", str(folder), "-o", str(tmp_path / "q.toml")], env={"COLUMNS": "300"})
    assert "1 clips at 60 fps are resampled to 30 fps (the rate with the largest share" in said.output
    project = load_project(path)
    assert all(abs(c.fps - 30.0) < 1e-3 for c in project.clips)
    assert list(project.resampled) == ["walk_normal_60fps"]
    assert abs(project.resampled["walk_normal_60fps"] - 60.0) < 1e-3
    assert project.frames.window == 10 and project.frames.oms_segment == 10
    graph = build_multilayer(project)
    assert graph.build_info["resampled"] == project.resampled
    result = CliRunner().invoke(app, ["build", str(path), "-o", str(tmp_path / "g.mlmg")], env={"COLUMNS": "200"})
    assert "resampled 1 clips from 60 fps to the project's 30 fps" in result.output
    text = path.read_text().replace("fps = 30.0", "fps = 60.0")
    path.write_text(text)
    at_60 = load_project(path)
    assert at_60.frames.window == 20 and sorted(at_60.resampled) == [
        "dataset-1_bye_normal_001",  # the 60 fps file's name leaves the others no common prefix
        "dataset-1_walk_happy_001",
    ]
    loaded = load_bvh(folder / "walk_normal_60fps.bvh")
    assert abs(loaded.fps - 60.0) < 1e-3


def test_frames_keys_win_over_seconds(tmp_path):
    from mlmg.project.config import BuildParams

    params = BuildParams(window_seconds=0.5, window=7, oms_segment_seconds=1.0, same_clip_gap_seconds=0.2)
    frames = params.in_frames(120.0)
    assert frames.window == 7 and frames.oms_segment == 120 and frames.same_clip_gap == 24
    assert BuildParams().in_frames(120.0).window == 40 and BuildParams().in_frames(24.0).window == 8
    assert BuildParams().in_frames(30.0).same_clip_gap is None  # the window, as before
