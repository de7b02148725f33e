"""Fixtures shared by every test folder."""
from __future__ import annotations

from pathlib import Path

import pytest

from ftcfmu.fmus.build import build_all

FTCFMU_NAMES = ("VtolPlant", "UioBank", "PimController")


@pytest.fixture(scope="session")
def built_fmus(tmp_path_factory) -> dict[str, Path]:
    """``{model name: .fmu}`` for the three ftcfmu FMUs, built once by :func:`ftcfmu.fmus.build.build_all`."""
    paths = build_all(tmp_path_factory.mktemp("ftcfmu_fmus"))
    out = {p.stem: p for p in paths}
    assert set(out) == set(FTCFMU_NAMES), out
    return out


@pytest.fixture(scope="session")
def built_fmus3(tmp_path_factory) -> dict[str, Path]:
    """The same three FMUs built as FMI 3.0 co-simulation FMUs (``build_all(fmi_version="3")``), once."""
    paths = build_all(tmp_path_factory.mktemp("ftcfmu_fmus3"), fmi_version="3")
    out = {p.stem: p for p in paths}
    assert set(out) == set(FTCFMU_NAMES), out
    return out
