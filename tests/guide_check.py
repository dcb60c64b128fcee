"""Follow docs/guide.md word for word in a fresh folder and diff what mlmg prints with what the guide
shows. Run it alone (``python tests/guide_check.py``: the diff, exit 1 on any) or through
tests/test_docs.py.

Read from the page, in order:
- a ``console`` block: each ``$ mlmg ...`` line is run in a real process (stdout and stderr to a
  pipe, as a user's ``| less`` would be), and the lines after it up to the next ``$`` are what it
  must print. A line ``...`` there stands for any lines, ``...`` inside a line for any text, and
  timing figures (``in 2.8 s``, ``7.5 tiles/s``, ``0:00:01``) for any figure. ``mlmg serve`` and
  ``mlmg view`` run until stopped: they are given a free port (``--port 0``), their first line is
  compared (any port), then they are stopped.
- a block with a ``title="NAME"``: a file the guide asks you to write, written as shown.
- every inline ``mlmg ...`` of the page's prose must be a command some console block runs (its
  prefix), so that no command is shown that the check does not run; only the few in ``PROSE_ONLY``
  (interactive, or another project's) are exempt.
"""

from __future__ import annotations

import difflib
import os
import re
import select
import shlex
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

GUIDE = Path(__file__).resolve().parent.parent / "docs" / "guide.md"
FENCE = re.compile(r"^```(\w+)([^\n]*)\n(.*?)^```", re.M | re.S)
TITLE = re.compile(r'title="([^"]+)"')
INLINE = re.compile(r"(?<!`)`(mlmg [^`]+)`")
TIMING = re.compile(r"(?<=\bin )\d+(?:\.\d+)? s\b|\b\d+(?:\.\d+)? tiles/s\b|\b\d+:\d\d:\d\d\b|-:--:--")
PORT = re.compile(r"(https?://[^/\s]+?):\d+/")
SERVING = ("serve", "view")
COMMAND_SECONDS = 600  # a command that takes longer than this is a failure, not a wait
PROSE_ONLY = {
    "mlmg repl my.mlmg": "interactive: it waits for typed commands",
}


@dataclass
class Step:
    """One thing the guide has the reader do: run ``command`` and see ``shown``, or write ``file``."""

    line: int
    command: str = ""
    shown: list[str] = field(default_factory=list)
    file: str = ""
    text: str = ""


def steps(page: str) -> list[Step]:
    """The commands and files of the page, in reading order."""
    found: list[Step] = []
    for m in FENCE.finditer(page):
        language, info, body = m.groups()
        line = page.count("\n", 0, m.start(3)) + 1
        title = TITLE.search(info)
        if title:
            found.append(Step(line, file=title.group(1), text=body))
        elif language == "console":
            for i, text in enumerate(body.splitlines()):
                if text.startswith("$ "):
                    found.append(Step(line + i, command=text[2:]))
                elif found and found[-1].command:
                    found[-1].shown.append(text)
    return found


def unmatched_prose(page: str, run: list[str]) -> list[str]:
    """Inline ``mlmg ...`` commands of the prose that no console block runs (nor PROSE_ONLY exempts)."""
    prose = FENCE.sub("", page)
    named = dict.fromkeys(INLINE.findall(prose))
    return [c for c in named if c not in PROSE_ONLY and not any(r.startswith(c) for r in run)]


def _normal(line: str) -> str:
    """A line with its timing figures (and the port of a server's address) as placeholders and, where
    there were any, its runs of blanks as one (a wider figure pads its table's columns)."""
    timed = TIMING.sub("<t>", PORT.sub(r"\1:<port>/", line.rstrip()))
    return re.sub(r" {2,}", " ", timed) if timed != line.rstrip() else timed


def _pattern(shown: str) -> re.Pattern[str]:
    return re.compile(".*".join(re.escape(part) for part in _normal(shown).split("...")) + r"\Z")


def matches(shown: list[str], printed: list[str]) -> bool:
    """Whether ``printed`` is what ``shown`` shows: line by line, ``...`` alone any lines."""
    patterns = [None if s.strip() == "..." else _pattern(s) for s in shown]
    lines = [_normal(p) for p in printed]
    reach = {0}  # how many printed lines the patterns so far can have matched
    for p in patterns:
        if not reach:
            return False
        if p is None:
            reach = set(range(min(reach), len(lines) + 1))
        else:
            reach = {i + 1 for i in reach if i < len(lines) and p.match(lines[i])}
    return len(lines) in reach


def _argv(command: str) -> list[str]:
    words = shlex.split(command, comments=True)
    if words[:1] != ["mlmg"]:
        raise ValueError(f"the guide runs {command!r}: only mlmg commands are checked")
    return [sys.executable, "-m", "mlmg", *words[1:]]


def _run(argv: list[str], folder: Path, env: dict[str, str]) -> tuple[int, list[str]]:
    if argv[3:4] and argv[3] in SERVING:
        with subprocess.Popen([*argv, "--port", "0"], cwd=folder, env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, text=True) as server:  # fmt: skip
            try:  # the address line, if it comes within COMMAND_SECONDS (a server that says nothing fails)
                ready = select.select([server.stdout], [], [], COMMAND_SECONDS)[0] if server.stdout else []
                first = server.stdout.readline() if ready and server.stdout else ""
            finally:
                server.terminate()
                server.wait(timeout=30)
        return 0 if first else 1, [first.rstrip("\n")]
    proc = subprocess.run(argv, cwd=folder, env=env, capture_output=True, text=True, timeout=COMMAND_SECONDS)
    return proc.returncode, (proc.stdout + proc.stderr).splitlines()


def check(folder: Path, page: str | None = None) -> list[str]:
    """Follow the guide in ``folder`` (empty); the differences found, one text each (none: it holds)."""
    page = GUIDE.read_text(encoding="utf-8") if page is None else page
    env = {k: v for k, v in os.environ.items() if k not in ("COLUMNS", "LINES")}
    problems = []
    todo = steps(page)
    for step in todo:
        if step.file:
            (folder / step.file).write_text(step.text, encoding="utf-8")
            continue
        code, printed = _run(_argv(step.command), folder, env)
        if code != 0 or not matches(step.shown, printed):
            diff = "\n".join(difflib.unified_diff(step.shown, printed, "the guide shows", "mlmg prints", lineterm=""))
            problems.append(f"docs/guide.md:{step.line}: $ {step.command} (exit {code})\n{diff}")
    problems += [f"docs/guide.md: `{c}` is in the prose but no console block runs it"
                 for c in unmatched_prose(page, [s.command for s in todo if s.command])]  # fmt: skip
    return problems


def main() -> int:
    with tempfile.TemporaryDirectory(prefix="mlmg-guide-") as folder:
        problems = check(Path(folder))
    for problem in problems:
        print(problem, end="\n\n")
    print(f"{len(problems)} differences between docs/guide.md and what mlmg prints")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
