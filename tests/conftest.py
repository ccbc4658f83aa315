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
