"""Shared test fixtures: the bundled sample clips and the other-rig clips in ../shared."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

from stride.io import sample_names, sample_path

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
"""The shared folder beside the repository (``../shared``)."""
OTHER_RIGS = SHARED / "data" / "other-rigs"


@pytest.fixture(scope="session")
def other_rigs() -> Path:
    """``../shared/data/other-rigs``; skips the test when it is missing, fails it on CI."""
    if not OTHER_RIGS.is_dir():
        message = "../shared/data/other-rigs not found: these tests need the shared data beside the repo"
        if os.environ.get("CI", "").lower() not in ("", "0", "false"):
            pytest.fail(message)
        pytest.skip(message)
    return OTHER_RIGS


@pytest.fixture(scope="session")
def samples() -> dict[str, Path]:
    """Bundled sample clips: name (e.g. ``"bandai_walk"``) -> path."""
    return {name: sample_path(name) for name in sample_names()}
