"""The experiments' scripts run on the sample graph and write what experiments/report.py reads."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "experiments"))

from report import combinations_section, path_section  # noqa: E402

pytestmark = pytest.mark.long


def _run(name: str, graph: Path, out: Path, *extra: str) -> dict:
    """Run experiments/NAME.py on ``graph`` into ``out``; its JSON, once it exited 0 and wrote its PNG."""
    done = subprocess.run(
        [sys.executable, str(REPO / "experiments" / f"{name}.py"), "--graph", str(graph), "--out", str(out), *extra],
        capture_output=True, text=True, timeout=900, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    assert (out / f"{name}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    return json.loads((out / f"{name}.json").read_text(encoding="utf-8"))


def test_path_following_writes_the_figure_and_the_json_its_report_section_reads(sample_graph_path, tmp_path):
    data = _run("path_following", sample_graph_path, tmp_path)
    section = path_section(data)  # a field the report reads and the script does not write: KeyError
    runs = [*data["paths"], *(f"to {n}" for n in data["points"])]
    assert len(runs) == 9
    for name in runs:
        assert f"| {name} |" in section
    # every path followed within the mean bound, and the waving run waved throughout
    assert max(s["deviation_m_mean"] for s in data["paths"].values()) <= 0.25
    (wave,) = [s for s in data["paths"].values() if "upper_wave_share" in s]
    assert wave["upper_wave_share"] >= 0.9


def test_combinations_writes_the_flags_its_report_section_reads(sample_graph_path, tmp_path):
    data = _run("combinations", sample_graph_path, tmp_path, "--sheet", "6", "--judge", "2")
    assert (tmp_path / "combinations-flags.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    section = combinations_section(data)  # a field the report reads and the script does not write: KeyError
    flagged = [r for r in data["rows"] if r["flagged"]]
    assert data["flagged"] == len(flagged) > 0
    assert f"| {len(flagged)} ({len(flagged) / data['combinations']:.0%};" in section
