"""Lengths in `mlmg info`, the build's report and the plots keep two significant digits whatever
the files' unit, and the plots name that unit: a metre library's plausibility bounds (0.047) and
arm thresholds (0.079) printed at the decimals a centimetre library needs read 0.0 and 0.08, and
its OMS plot said cm with every cell 0.1 to 0.3."""

from __future__ import annotations

import pytest

from mlmg.apps.report import length
from mlmg.apps.viz import plots


@pytest.mark.parametrize(
    ("value", "decimals", "shown"),
    [(4.7, 1, "4.7"), (19.157, 2, "19.16"), (133.1, 1, "133.1"), (0.047, 1, "0.047"), (0.0786, 2, "0.079"),
     (0.13, 2, "0.13"), (0.0004, 1, "0.00040"), (0.0, 1, "0.0"), (float("inf"), 1, "inf")],
)  # fmt: skip
def test_a_length_keeps_its_decimals_and_at_least_two_significant_digits(value, decimals, shown):
    assert length(value, decimals) == shown


def test_plots_label_lengths_in_the_unit_the_figure_is_a_persons_height_in(sample_graph, monkeypatch):
    """The OMS and distance plots said cm on a glTF library, which is in metres."""
    assert plots._units(sample_graph, None) == "cm"
    monkeypatch.setattr(plots, "figure_height", lambda _: 1.33)
    assert plots._units(sample_graph, None) == "m"
    monkeypatch.setattr(plots, "figure_height", lambda _: 20.0)
    assert plots._units(sample_graph, None) == "skeleton units"
    assert plots._units(sample_graph, "in") == "in"
