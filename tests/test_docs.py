"""The user docs stay true: the Python API page's examples run, every command shown in the Motion
Script reference prints what the page says it prints, the .mlmg format page names every entry
a saved graph holds, the architecture page places every module in its stage, and the site `make
docs` builds (mkdocs --strict; CI runs it) opens from disk with no network."""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
import zipfile
from html.parser import HTMLParser

import guide_check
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


@pytest.mark.long
def test_the_guide_followed_word_for_word_prints_what_it_shows(tmp_path):
    """Every command of docs/guide.md, run in order in an empty folder (tests/guide_check.py), prints
    what the guide shows, and the prose names no command the check does not run."""
    assert guide_check.check(tmp_path) == []


def test_the_guide_check_finds_a_difference_and_a_command_it_does_not_run(tmp_path):
    page = "Run `mlmg explain x.mlmg WALK`.\n\n```console\n$ mlmg --version\nmlmg 0.0.0-never\n...\n```\n"
    problems = guide_check.check(tmp_path, page)
    assert len(problems) == 2
    assert problems[0].startswith("docs/guide.md:4: $ mlmg --version (exit 0)\n") and "+mlmg " in problems[0]
    assert problems[1] == "docs/guide.md: `mlmg explain x.mlmg WALK` is in the prose but no console block runs it"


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
