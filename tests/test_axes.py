"""Libraries whose files have another axis up (Z-up tools): read as Y-up, built the same, written back
as their files are. The turned files here are made with scipy directly, not with mlmg.motion.axes."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from conftest import sample_files
from graph_files import read_parts, write_parts
from scipy.spatial.transform import Rotation

from mlmg.construct.layers import build_multilayer
from mlmg.errors import ConfigError, GraphFileError
from mlmg.graph.store import load_graph, save_graph
from mlmg.motion.axes import detect_up, ground_turn, to_y_up, written_up
from mlmg.motion.bvh import format_bvh, load_bvh, load_bvhs, save_bvh
from mlmg.motion.clip import Clip
from mlmg.motion.skeleton import Skeleton
from mlmg.project import load_project
from mlmg.project.init import write_default_config
from mlmg.runtime.controller import Controller

# the turn from a Y-up world to each other convention (what a tool with that axis up would write)
FROM_Y_UP = {
    "z": Rotation.from_euler("x", 90, degrees=True),
    "-z": Rotation.from_euler("x", -90, degrees=True),
    "x": Rotation.from_euler("z", -90, degrees=True),
    "-x": Rotation.from_euler("z", 90, degrees=True),
    "-y": Rotation.from_euler("x", 180, degrees=True),
}
CLIPS = ("walk_normal", "run_proud", "bye_happy", "guide_normal")  # locomotion and gestures


def _turned(clip: Clip, up: str) -> Clip:
    """``clip`` as a tool with ``up`` up would have captured it: the whole world turned."""
    turn = FROM_Y_UP[up]
    m = turn.as_matrix()
    sk = clip.skeleton
    ends = tuple(tuple(tuple(np.asarray(e) @ m.T) for e in sites) for sites in sk.end_sites)
    skeleton = Skeleton(sk.names, sk.parents, sk.offsets @ m.T, sk.channels, ends)
    q = Rotation.from_quat(clip.rotations.reshape(-1, 4))
    rotations = (turn * q * turn.inv()).as_quat().reshape(clip.rotations.shape)
    return Clip(skeleton, rotations, clip.translations @ m.T, clip.fps, name=clip.name)


def _files(names: tuple[str, ...]) -> list[Path]:
    return [next(f for f in sample_files() if name in f.stem) for name in names]


@pytest.fixture(scope="module")
def originals() -> list[Clip]:
    return load_bvhs(sample_files())


def test_the_up_axis_is_detected_for_every_clip_in_every_convention(originals):
    for clip in originals:
        assert detect_up([clip]) == "y", clip.name
        for up in FROM_Y_UP:
            assert detect_up([_turned(clip, up)]) == up, (clip.name, up)


def test_a_z_up_file_reads_as_its_y_up_original_and_is_written_back_z_up(originals, tmp_path):
    original = next(c for c in originals if "walk_normal" in c.name)
    path = tmp_path / "walk_z.bvh"
    save_bvh(_turned(original, "z"), path)
    as_read = load_bvh(path)
    clip = to_y_up(as_read, "z")
    assert clip.skeleton.up == "z"
    np.testing.assert_allclose(clip.positions(), original.positions(), atol=1e-6)
    assert format_bvh(clip) == path.read_text()  # with the numbers it was read with: the file itself
    # written from its pose (not the file's own numbers), it comes out as the Z-up file was
    clip.channel_values = None
    again = tmp_path / "again.bvh"
    again.write_text(format_bvh(clip))
    back = load_bvh(again)
    np.testing.assert_array_equal(back.skeleton.offsets, as_read.skeleton.offsets)
    assert back.skeleton.end_sites == as_read.skeleton.end_sites
    np.testing.assert_allclose(back.positions(), as_read.positions(), atol=1e-6)


def test_a_clip_written_up_another_way_is_what_a_tool_with_that_up_writes(originals, tmp_path):
    """``written_up``'s files read back as the whole world turned (the reference ``_turned``)."""
    original = next(c for c in originals if "run_proud" in c.name)
    for up in FROM_Y_UP:
        save_bvh(written_up(original, up), tmp_path / "written.bvh")
        save_bvh(_turned(original, up), tmp_path / "turned.bvh")
        written, turned = load_bvh(tmp_path / "written.bvh"), load_bvh(tmp_path / "turned.bvh")
        np.testing.assert_allclose(written.skeleton.offsets, turned.skeleton.offsets, atol=1e-6)
        np.testing.assert_allclose(written.positions(), turned.positions(), atol=1e-4)
        assert detect_up([written]) == up


@pytest.fixture(scope="module")
def two_libraries(tmp_path_factory, originals) -> tuple[Path, Path]:
    """The same four sample clips as their Y-up files and as Z-up files, each with `mlmg init`'s config."""
    root = tmp_path_factory.mktemp("axes")
    configs = []
    for up in ("y", "z"):
        folder = root / up
        folder.mkdir()
        for file in _files(CLIPS):
            if up == "y":
                shutil.copy(file, folder / file.name)
            else:
                save_bvh(_turned(load_bvh(file), up), folder / file.name)
        [(config, _, _)] = write_default_config(folder, root / f"{up}.toml")
        configs.append(config)
    return configs[0], configs[1]


def test_init_writes_the_detected_up_axis(two_libraries):
    y_config, z_config = two_libraries
    assert 'up = "y"' in y_config.read_text()
    assert 'up = "z"' in z_config.read_text()


def test_a_z_up_library_builds_and_plays_as_its_y_up_original(two_libraries, tmp_path):
    y_project, z_project = (load_project(c) for c in two_libraries)
    assert not z_project.up_detected  # init wrote it down
    y_graph, z_graph = build_multilayer(y_project), build_multilayer(z_project)
    for y_layer, z_layer in zip(y_graph.layers, z_graph.layers, strict=True):
        assert z_layer.threshold == pytest.approx(y_layer.threshold, rel=1e-5)
        for column in ("src_clip", "src_frame", "dst_clip", "dst_frame"):
            np.testing.assert_array_equal(getattr(z_layer.graph.transitions, column),
                                          getattr(y_layer.graph.transitions, column))  # fmt: skip
    save_graph(z_graph, tmp_path / "z.mlmg")
    z_loaded = load_graph(tmp_path / "z.mlmg")
    assert z_loaded.skeleton.up == "z"
    players = [Controller(g, start="walk_normal_001", seed=3) for g in (y_graph, z_loaded)]
    frames = [[c.step() for _ in range(90)] for c in players]
    skeleton = z_loaded.skeleton
    played = [Clip(skeleton, np.stack([r for r, _ in f]), np.stack([t for _, t in f]), z_loaded.fps) for f in frames]
    np.testing.assert_allclose(played[1].positions(), played[0].positions(), atol=1e-6)
    # what is written is Z-up, as the library's files are
    out = tmp_path / "out.bvh"
    out.write_text(format_bvh(played[1]))
    written = load_bvh(out)
    np.testing.assert_allclose(written.positions(), FROM_Y_UP["z"].apply(played[0].positions().reshape(-1, 3))
                               .reshape(written.positions().shape), atol=1e-6)  # fmt: skip


def test_a_config_with_an_unknown_up_axis_is_refused(tmp_path):
    config = tmp_path / "bad.toml"
    config.write_text('up = "w"\n[[layers]]\nname = "Full"\nroot = "joint_Root"\n[[clips]]\nfile = "a.bvh"\n')
    with pytest.raises(ConfigError, match=r"up: Input should be 'auto', 'y', 'z'"):
        load_project(config)


def test_a_graph_file_with_an_unknown_up_axis_is_refused(sample_graph_path, tmp_path):
    meta, arrays = read_parts(sample_graph_path)
    meta["skeleton"]["up"] = "w"
    damaged = write_parts(tmp_path / "up.mlmg", meta, arrays)
    with pytest.raises(GraphFileError, match=r"meta.skeleton.up is 'w', not one of y, z, x, -y, -z, -x"):
        load_graph(damaged)


@pytest.mark.parametrize("up", sorted(FROM_Y_UP))
def test_a_point_on_the_files_ground_is_where_the_turned_world_has_it(up):
    """(a, b) on the two axes other than up, in order, is mlmg's (x, z) as the reference turn puts it."""
    axis = "xyz".index(up[-1])
    a, b = 3.0, -2.0
    point = np.zeros(3)
    point[[i for i in range(3) if i != axis]] = (a, b)
    inside = FROM_Y_UP[up].inv().apply(point)
    assert inside[1] == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(ground_turn(up) @ (a, b), inside[[0, 2]], atol=1e-12)
