"""The user docs stay true: the Python API page's examples run, every command shown in the Motion
Script reference prints what the page says it prints, the .mlmg format page names every entry
a saved graph holds, the architecture page places every module in its stage, and the site `make
docs` builds (mkdocs --strict; CI runs it) opens from disk with no network."""

from __future__ import annotations

import re
import shlex
import shutil
import subprocess
import sys
import zipfile
from html.parser import HTMLParser

import pytest
from conftest import REPO, sample_files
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


def test_the_own_clips_guide_shows_what_init_build_and_info_print(tmp_path, monkeypatch):
    """The guide's walkthrough on the sample clips copied as one's own: the lines it shows for
    `mlmg info` of a clip and `mlmg init`, and `mlmg info` of the built graph's layer summary."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "clips").mkdir()
    for f in sample_files():
        shutil.copy(f, tmp_path / "clips" / f.name)
    env = {"COLUMNS": "300"}
    (_, console), (_, info_block) = blocks("guide.md", "console")[0], blocks("guide.md", "text")[0]
    shown = [line for line in console.splitlines() if not line.startswith(("$", "..."))]
    clip_info = CliRunner().invoke(app, ["info", "clips/dataset-1_walk_normal_001.bvh"], env=env)
    init = CliRunner().invoke(app, ["init", "clips", "-o", "my.toml"], env=env)
    assert clip_info.exit_code == 0 and init.exit_code == 0
    assert shown == clip_info.output.splitlines()[-3:] + init.output.splitlines()
    assert CliRunner().invoke(app, ["build", "my.toml", "-o", "my.mlmg"], env=env).exit_code == 0
    graph_info = CliRunner().invoke(app, ["info", "my.mlmg"], env=env).output.splitlines()
    assert info_block.splitlines() == graph_info[: len(info_block.splitlines())]


def test_the_architecture_page_places_every_module_in_its_stage():
    """Each module of src/mlmg is named in the entry of its stage (top-level package) on the
    architecture page's map, so a module added, moved or renamed shows there too."""
    section = (DOCS / "architecture.md").read_text(encoding="utf-8").split("## Stage packages")[1].split("\n## ")[0]
    entries = {}
    for entry in re.split(r"\n(?=- )", section):
        stage = re.match(r"- `(\w+)/`", entry)
        if stage or entry.startswith("- Top level"):
            entries[stage.group(1) if stage else ""] = entry
    src = REPO / "src" / "mlmg"
    modules = [p.relative_to(src) for p in src.rglob("*.py") if p.name != "__init__.py"]
    assert len(modules) > 90 and len(entries) == 9
    unplaced = [str(m) for m in modules if f"`{m.stem}`" not in entries.get(m.parts[0] if len(m.parts) > 1 else "", "")]
    assert unplaced == []


class _Refs(HTMLParser):
    """The resources a page loads (link href, script and img src) and the links it has (a href)."""

    def __init__(self) -> None:
        super().__init__()
        self.loads: list[str] = []
        self.links: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        found = dict(attrs)
        if tag == "a" and found.get("href"):
            self.links.append(found["href"] or "")
        elif tag in ("link", "script", "img") and (found.get("href") or found.get("src")):
            self.loads.append(found.get("href") or found.get("src") or "")


def test_the_site_opens_from_disk_with_no_network(tmp_path):
    """The built site loads nothing from the network (no web fonts, no CDN: fonts.googleapis.com
    failed offline) and every link between its pages names an .html file that is there (a folder
    URL, guide/, opened from disk shows a directory listing)."""
    pytest.importorskip("material", reason="the docs extra (make docs installs it)")
    site = tmp_path / "site"
    command = [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(site)]
    env = {"NO_MKDOCS_2_WARNING": "1", "PATH": ""}
    build = subprocess.run(command, cwd=REPO, capture_output=True, text=True, env=env, timeout=300)
    assert build.returncode == 0, build.stderr
    pages = sorted(p for p in site.rglob("*.html") if p.name != "404.html")  # a server's page, site-absolute
    assert len(pages) >= 10
    remote = re.compile(r"^(https?:)?//")
    for page in pages:
        refs = _Refs()
        refs.feed(page.read_text(encoding="utf-8"))
        assert [u for u in refs.loads if remote.match(u)] == [], page.name
        local = [u.split("#")[0] for u in refs.links if not remote.match(u) and not u.startswith(("#", "mailto:"))]
        assert local and [u for u in local if not u.endswith(".html")] == [], page.name
        assert all((page.parent / u).is_file() for u in local), page.name
    styles = "".join(p.read_text(encoding="utf-8") for p in site.rglob("*.css"))
    assert not re.search(r"@import|url\((['\"]?)(https?:)?//", styles)
