"""Paths of the zone files and missions in tests/data/airspace (made by make_airspace.py)."""
from __future__ import annotations

from pathlib import Path

import pytest

DATA = Path(__file__).resolve().parents[1] / "data" / "airspace"


@pytest.fixture
def data() -> Path:
    return DATA
