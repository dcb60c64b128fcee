"""The user docs stay true: the Python API page's examples run, every command shown in the Motion
Script reference prints what the page says it prints, and the .mlmg format page names every entry
a saved graph holds. (`make docs` builds the site with mkdocs --strict; CI runs it.)"""

from __future__ import annotations

import re
import shlex
import zipfile

import pytest
from conftest import REPO
from typer.testing import CliRunner

from mlmg.apps.cli import app

DOCS = REPO / "docs"
FENCE = re.compile(r"^```(\w+)\n(.*?)^```", re.M | re.S)


def blocks(page: str, language: str) -> list[tuple[int, str]]:
    """The page's fenced blocks in ``language``: (line of the block's first line, its text)."""
    text = (DOCS / page).read_text(encoding="utf-8")
    return [(text.count("\n", 0, m.start(2)) + 1, m.group(2)) for m in FENCE.finditer(text) if m.group(1) == language]


def test_the_api_examples_run_as_one_session(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code = blocks("api.md", "python")
    assert len(code) >= 15
    namespace: dict = {}
    for line, body in code:  # compiled at its own line, so a failure points into the page
        exec(compile("\n" * (line - 1) + body, str(DOCS / "api.md"), "exec"), namespace)  # noqa: S102 - our docs
    assert (tmp_path / "walk.glb").is_file() and (tmp_path / "sample.mlmg").is_file()


def console_examples() -> list[tuple[str, str]]:
    examples = []
    for _, body in blocks("motion-script.md", "console"):
        command, _, shown = body.partition("\n")
        examples.append((command.removeprefix("$ "), shown.rstrip("\n")))
    return examples


@pytest.mark.parametrize(("command", "shown"), console_examples(), ids=lambda x: x if "\n" not in x else "")
def test_motion_script_reference_shows_what_mlmg_prints(command, shown, sample_graph_path, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    words = shlex.split(command)
    assert words[:1] == ["mlmg"] and words[2] == "sample.mlmg"
    result = CliRunner().invoke(app, [words[1], str(sample_graph_path), *words[3:]], env={"COLUMNS": "300"})
    assert result.output.rstrip("\n") == shown
    assert result.exit_code == (0 if not shown.startswith("error:") else 2)


def test_the_format_page_names_every_entry_of_a_saved_graph(sample_graph_path):
    page = (DOCS / "format.md").read_text(encoding="utf-8")
    names = zipfile.ZipFile(sample_graph_path).namelist()
    missing = []
    for name in names:
        entry = re.sub(r"^arrays/(.*)\.npy$", r"\1", name)
        entry = re.sub(r"^layers/\d+/", "layers/I/", entry)
        if f"`{entry}`" not in page and f"`{entry.rsplit('/', 1)[-1]}`" not in page:
            missing.append(entry)
    assert not missing, f"docs/format.md does not describe {sorted(set(missing))}"
