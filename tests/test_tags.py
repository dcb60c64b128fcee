"""`mlmg tags suggest`: groups of a layer's clips by OMS, with tags to paste into the config."""

from __future__ import annotations

import tomllib

from conftest import EXAMPLE_CONFIG, SAMPLES
from typer.testing import CliRunner

from mlmg.apps.cli import app
from mlmg.apps.tags import suggest_groups
from mlmg.project import load_project

runner = CliRunner()


def test_groups_split_the_layer_and_the_walks_go_together(sample_graph):
    groups = suggest_groups(sample_graph, "full-body")
    clips = [c for g in groups for c in g.clips]
    assert sorted(clips) == sorted(sample_graph.layers[0].members.tolist())  # each clip once
    walks = {c for c, n in enumerate(sample_graph.clip_names) if n.startswith("walk_")}
    [walking] = [g for g in groups if walks <= set(g.clips)]
    assert walking.tag == "WALK" and walking.within < walking.to_others
    assert len(suggest_groups(sample_graph, "Full-Body", n_groups=3)) == 3


def test_the_printed_toml_pastes_into_the_config(sample_graph_path, tmp_path):
    result = runner.invoke(app, ["tags", "suggest", str(sample_graph_path), "--layer", "Upper-Body"])
    assert result.exit_code == 0, result.output
    tables = tomllib.loads(result.output)["tag_groups"]
    assert tables and all(t["layers"] == ["Upper-Body"] for t in tables)
    text = EXAMPLE_CONFIG.read_text().replace('clip_dir = "bandai-namco-1"', f'clip_dir = "{SAMPLES.as_posix()}"')
    path = tmp_path / "p.toml"
    path.write_text(text + "\n" + result.output)
    project = load_project(path)
    names = [c.name for c in project.clips]
    upper = project.layer_index("Upper-Body")
    for table in tables:
        for name in table["clips"]:
            i = names.index(name)
            assert table["tag"] in project.tags(i, upper)
            assert project.tags(i, 0) == project.config.clips[i].tags  # the group names Upper-Body only
