"""Helpers shared by the landing-pad tests."""

from __future__ import annotations

from collections.abc import Sequence

import pytest

from landing_target.cli import main as cli_main


def run_cli(monkeypatch: pytest.MonkeyPatch, name: str, argv: Sequence[str]) -> int:
    """Run one subcommand through the real ``main`` (its parser and error mapping), listing only
    that subcommand so the test does not depend on the others being present."""
    monkeypatch.setattr(cli_main, "SUBCOMMANDS", (name,))
    return cli_main.main([name, *argv])
