"""The multi-layered build on real clips: hierarchy, membership, forbidden groups, OMS tables,
motion-level paths, and the child layers' own frame of reference."""

from __future__ import annotations

import numpy as np
from conftest import SAMPLES

from mlmg.construct.layers import build_multilayer
from mlmg.motion.clip import layer_points
from mlmg.project import load_project


def test_hierarchy_and_tables(sample_graph):
    g = sample_graph
    assert [lg.name for lg in g.layers] == ["Full-Body", "Upper-Body", "Left-Arm", "Right-Arm"]
    assert [lg.parent for lg in g.layers] == [-1, 0, 1, 1]
    for lg in g.layers:
        members = lg.members
        block = lg.oms[np.ix_(members, members)]
        assert np.all(np.isfinite(block)) and np.allclose(block, block.T)
        # the motion-level table agrees with the kept transitions
        t = lg.graph.transitions
        between = t.src_clip != t.dst_clip
        assert between.any(), lg.name
        for a, b in zip(t.src_clip[between][:50], t.dst_clip[between][:50], strict=True):
            assert np.isfinite(lg.level.cost[a, b]) and lg.level.path(int(a), int(b))[-1] == b


def test_forbidden_group_has_no_edge(sample_graph):
    g = sample_graph
    bow = {i for i, lg_tags in enumerate(g.layers[0].tags) if "BOW" in lg_tags}
    run = {i for i, lg_tags in enumerate(g.layers[0].tags) if "RUN" in lg_tags}
    assert bow and run
    t = g.layers[0].graph.transitions
    pairs = set(zip(t.src_clip.tolist(), t.dst_clip.tolist(), strict=True))
    assert not any((a, b) in pairs or (b, a) in pairs for a in bow for b in run)


def test_membership_and_per_layer_tags(tmp_path):
    files = sorted(SAMPLES.glob("dataset-1_walk_*.bvh")) + sorted(SAMPLES.glob("dataset-1_bye_*.bvh"))
    clips = []
    for f in files:
        name = f.stem.split("_", 1)[1].rsplit("_", 1)[0]
        extra = 'exclude_layers = ["Upper-Body"]\n' if name == "walk_tired" else ""
        clips.append(
            f'[[clips]]\nfile = "{f.name}"\nname = "{name}"\ntags = ["{name.split("_")[0].upper()}"]\n'
            f'layer_tags = {{ Upper-Body = ["PART"] }}\n{extra}'
        )
    config = tmp_path / "p.toml"
    config.write_text(
        f'clip_dir = "{SAMPLES.as_posix()}"\n[build]\nthreshold = 8.0\n'
        '[[layers]]\nname = "Full-Body"\nroot = "joint_Root"\n'
        '[[layers]]\nname = "Upper-Body"\nroot = "Spine"\n' + "\n".join(clips)
    )
    project = load_project(config)
    graph = build_multilayer(project)
    tired = graph.clip_index("walk_tired")
    upper = graph.layers[1]
    assert tired not in upper.members.tolist()
    assert not np.any(upper.graph.node_clip == tired)
    assert np.all(np.isinf(upper.oms[tired]))
    assert upper.tags[0] == ("PART",) and graph.layers[0].tags[0] == ("WALK",)


def test_child_layer_ignores_the_rest_of_the_body(sample_project):
    """Upper-body points are taken relative to the hips: turning the legs and moving the root
    leaves them unchanged, so what the legs do does not count."""
    clip = sample_project.clips[0]
    upper = sample_project.layers[1]
    rot_a, pos_a = clip.global_transforms()
    before = layer_points(rot_a, pos_a, sample_project.skeleton, upper)
    changed = clip.frames(0, clip.n_frames)
    sk = sample_project.skeleton
    legs = [sk.index(n) for n in ("UpperLeg_L", "LowerLeg_R", "Foot_L")]
    rng = np.random.default_rng(0)
    from scipy.spatial.transform import Rotation

    changed.rotations[:, legs] = Rotation.random(len(legs), random_state=1).as_quat()
    changed.translations[:, 1] += rng.normal(size=3) * 50  # the pelvis moves somewhere else
    rot_b, pos_b = changed.global_transforms()
    after = layer_points(rot_b, pos_b, sk, upper)
    np.testing.assert_allclose(after, before, atol=1e-9)
