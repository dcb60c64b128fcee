"""The fuzz budget shared by every fuzz test: ``MLMG_FUZZ`` inputs per target when set (`make
fuzz`), else each test's small default, so `make test` runs every target briefly; and the damage
the file readers' fuzz tests do to a good file's bytes."""

from __future__ import annotations

import os

from hypothesis import HealthCheck, settings
from hypothesis import strategies as st


def budget(default: int) -> settings:
    """Hypothesis settings for ``MLMG_FUZZ`` (or ``default``) inputs, no deadline, no database."""
    count = int(os.environ.get("MLMG_FUZZ", default))
    return settings(max_examples=count, deadline=None, database=None, suppress_health_check=list(HealthCheck))


def truncated(source: bytes) -> st.SearchStrategy[bytes]:
    """``source`` cut off anywhere."""
    return st.integers(min_value=0, max_value=len(source)).map(lambda cut: source[:cut])


def flipped(source: bytes) -> st.SearchStrategy[bytes]:
    """``source`` with 1 to 8 bytes set to any value."""

    def flip(flips: list[tuple[int, int]]) -> bytes:
        data = bytearray(source)
        for at, value in flips:
            data[at] = value
        return bytes(data)

    return st.lists(st.tuples(st.integers(0, len(source) - 1), st.integers(0, 255)), min_size=1, max_size=8).map(flip)
