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


def test_path_following_writes_the_figure_and_the_json_its_report_section_reads(sample_graph_path, tmp_path):
    script = REPO / "experiments" / "path_following.py"
    done = subprocess.run(
        [sys.executable, str(script), "--graph", str(sample_graph_path), "--out", str(tmp_path)],
        capture_output=True, text=True, timeout=900, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    assert (tmp_path / "path_following.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    data = json.loads((tmp_path / "path_following.json").read_text(encoding="utf-8"))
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
    script = REPO / "experiments" / "combinations.py"
    done = subprocess.run(
        [sys.executable, str(script), "--graph", str(sample_graph_path), "--out", str(tmp_path), "--sheet", "6",
         "--judge", "2"],
        capture_output=True, text=True, timeout=900, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    assert (tmp_path / "combinations-flags.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    data = json.loads((tmp_path / "combinations.json").read_text(encoding="utf-8"))
    section = combinations_section(data)  # a field the report reads and the script does not write: KeyError
    flagged = [r for r in data["rows"] if r["flagged"]]
    assert data["flagged"] == len(flagged) > 0
    assert f"| {len(flagged)} ({len(flagged) / data['combinations']:.0%};" in section
