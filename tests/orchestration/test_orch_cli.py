"""The ftcfmu command line."""
from __future__ import annotations

import sys
import types

import numpy as np

from ftcfmu.orchestration.cli import main
from ftcfmu.orchestration.results import read_csv

from conftest import toy_expected


def test_run_system(toy_system, tmp_path, capsys):
    assert main(["run", "--system", str(toy_system), "--algorithm", "jacobi", "--out", str(tmp_path / "o")]) == 0
    r = read_csv(tmp_path / "o" / "results.csv")
    np.testing.assert_allclose(r["plant.meas_0"], toy_expected(100, "jacobi")[:, 0], atol=1e-12)


def test_run_ssp_and_exports(toy_system, tmp_path):
    ssp = tmp_path / "t.ssp"
    assert main(["export-ssp", "--system", str(toy_system), "--out", str(ssp)]) == 0
    assert main(["run", "--system", str(ssp), "--out", str(tmp_path / "o"), "--stop", "0.5"]) == 0
    r = read_csv(tmp_path / "o" / "results.csv")
    np.testing.assert_allclose(r["plant.meas_0"], toy_expected(50, "gauss-seidel")[:, 0], atol=1e-12)
    fmu = tmp_path / "t.fmu"
    assert main(["export-container", "--system", str(toy_system), "--out", str(fmu)]) == 0
    assert fmu.is_file()


def test_errors_are_one_line(tmp_path, capsys):
    assert main(["run", "--system", str(tmp_path / "nope.toml")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "nope.toml: system file not found" in err
    assert "Traceback" not in err


def test_plain_run_delegates_to_case_study(monkeypatch):
    seen = {}
    fake = types.ModuleType("ftcfmu.orchestration.case_study")
    fake.main = lambda argv: seen.setdefault("argv", argv) and 0
    monkeypatch.setitem(sys.modules, "ftcfmu.orchestration.case_study", fake)
    assert main(["run", "--scenario", "s1", "--out", "x"]) == 0
    assert seen["argv"] == ["--scenario", "s1", "--out", "x"]


def test_build_delegates(monkeypatch, tmp_path):
    seen = {}
    fake = types.ModuleType("ftcfmu.fmus.build")
    fake.build_all = lambda out_dir=None: seen.setdefault("out", out_dir)
    monkeypatch.setitem(sys.modules, "ftcfmu.fmus.build", fake)
    assert main(["build", "--out", str(tmp_path)]) == 0
    assert seen["out"] == str(tmp_path)


def test_export_default_system_uses_case_study(monkeypatch, toy_system, tmp_path):
    from ftcfmu.orchestration.system import load_system
    fake = types.ModuleType("ftcfmu.orchestration.case_study")
    fake.default_system = lambda: load_system(toy_system)
    monkeypatch.setitem(sys.modules, "ftcfmu.orchestration.case_study", fake)
    assert main(["export-ssp", "--out", str(tmp_path / "d.ssp")]) == 0
    assert (tmp_path / "d.ssp").is_file()
