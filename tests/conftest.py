"""Shared test configuration.

Hypothesis: with ``CI`` set hypothesis loads its own ``ci`` profile (derandomised, no
deadline); locally we register a ``dev`` profile without a deadline, since steps of an
estimator take longer than hypothesis's 200 ms default.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from hypothesis import settings

settings.register_profile("dev", deadline=None, max_examples=50)
if not os.environ.get("CI"):
    settings.load_profile("dev")

SHARED_DATA = Path(__file__).resolve().parents[2] / "shared" / "data"


@pytest.fixture(autouse=True)
def _isolated_cache(tmp_path_factory, monkeypatch):
    """Every test session uses its own vio_gym cache folder, never the user's."""
    root = tmp_path_factory.getbasetemp() / "vio_gym_cache"
    monkeypatch.setenv("VIO_GYM_CACHE", str(root))
    yield


@pytest.fixture
def shared_data() -> Path:
    """``../shared/data`` if present, else skip (data we did not write)."""
    if not SHARED_DATA.is_dir():
        pytest.skip("../shared/data is not present on this machine")
    return SHARED_DATA
