"""Fixtures of the campaign tests."""
from __future__ import annotations

from pathlib import Path

import pytest

from tests.campaign.campaign_helpers import TINY


@pytest.fixture(scope="session")
def fmu_dir(built_fmus) -> Path:
    return next(iter(built_fmus.values())).parent


@pytest.fixture
def tiny_spec(tmp_path) -> Path:
    p = tmp_path / "tiny.toml"
    p.write_text(TINY)
    return p
