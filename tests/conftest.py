"""Shared fixtures. The real-photo corpus lives in ../shared beside the project root; tests that
need it skip cleanly where it is absent (a user's clone)."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"
SHARED = ROOT.parent / "shared"
CORPUS = SHARED / "corpus" / "real"


@pytest.fixture(scope="session")
def corpus() -> Path:
    if not (CORPUS / "reference_detections.json").is_file():
        pytest.skip("../shared/corpus/real is absent")
    return CORPUS


@pytest.fixture(scope="session")
def configs() -> Path:
    return CONFIGS


@pytest.fixture(scope="session")
def flight720(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A short synthetic descent at 1280x720 as a recording (for the daemon tests)."""
    from tests.service_util import make_flight

    return make_flight(tmp_path_factory.mktemp("flight720") / "rec", frames=20)
