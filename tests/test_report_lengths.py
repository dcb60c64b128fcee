"""Lengths in `mlmg info` and the build's report keep two significant digits whatever the files'
unit: a metre library's plausibility bounds (0.047) and arm thresholds (0.079) printed at the
decimals a centimetre library needs read 0.0 and 0.08."""

from __future__ import annotations

import pytest

from mlmg.apps.report import length


@pytest.mark.parametrize(
    ("value", "decimals", "shown"),
    [(4.7, 1, "4.7"), (19.157, 2, "19.16"), (133.1, 1, "133.1"), (0.047, 1, "0.047"), (0.0786, 2, "0.079"),
     (0.13, 2, "0.13"), (0.0004, 1, "0.00040"), (0.0, 1, "0.0"), (float("inf"), 1, "inf")],
)  # fmt: skip
def test_a_length_keeps_its_decimals_and_at_least_two_significant_digits(value, decimals, shown):
    assert length(value, decimals) == shown
