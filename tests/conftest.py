"""Fixtures shared by test modules."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

QUICK_START = Path(__file__).resolve().parents[1] / "fixtures" / "ee_hand_dsec_t000.bag"


@pytest.fixture(scope="session")
def quickstart_analysis() -> Any:
    """The whole pipeline with the default options on the quick start's recording (recorded +
    fi, bec, dsec), once for the session (its readers do not change it)."""
    if not QUICK_START.exists():  # a checkout without the bundled fixtures
        pytest.skip(f"fixture {QUICK_START.name} missing: regenerate the fixtures with `make fixtures`")
    from dsec_replay.analysis import AnalyzeOptions, analyze_recording

    return analyze_recording(QUICK_START, AnalyzeOptions())
