"""The fuzz budget shared by every fuzz test: ``MLMG_FUZZ`` inputs per target when set (`make
fuzz`), else each test's small default, so `make test` runs every target briefly."""

from __future__ import annotations

import os

from hypothesis import HealthCheck, settings


def budget(default: int) -> settings:
    """Hypothesis settings for ``MLMG_FUZZ`` (or ``default``) inputs, no deadline, no database."""
    count = int(os.environ.get("MLMG_FUZZ", default))
    return settings(max_examples=count, deadline=None, database=None, suppress_health_check=list(HealthCheck))
