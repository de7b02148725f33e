"""The figures drawn in a child process (FigureProcess) against make_figures in this process.

No FMU runs here: the results are synthetic structured arrays with the case study's
columns (the CLI's own figures are checked against its CSVs in test_case_study.py).
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from ftcfmu.orchestration.figures import FIGURES, NEEDS, FigureProcess, FigureSettings, make_figures

ROOT = Path(__file__).resolve().parents[2]
SETTINGS = FigureSettings(actuators=(2,), onsets=(0.2,), disturbance_onset=0.1, delta_th=1e-3)
COLUMNS = ([f"plant.y[{i}]" for i in range(1, 5)] + [f"ctrl.u[{j}]" for j in (1, 2)]
           + [f"uio.r_norm[{j}]" for j in (1, 2)] + [f"plant.gamma[{j}]" for j in (1, 2)]
           + [f"uio.gamma_hat[{j}]" for j in (1, 2)] + ["ctrl.activation_time"]
           + [f"ctrl.accommodation_time[{j}]" for j in (1, 2)])


def _results(seed: int = 0, rows: int = 51) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    out = {}
    for v in ("nominal", "disturbed", "faulty", "accommodated", "accommodated_oracle"):
        r = np.zeros(rows, dtype=[("time", float)] + [(c, float) for c in COLUMNS])
        r["time"] = np.arange(rows) * 0.01
        for c in COLUMNS:
            r[c] = rng.normal(size=rows)
        r["ctrl.activation_time"] = r["ctrl.accommodation_time[2]"] = 0.25
        r["ctrl.accommodation_time[1]"] = -1.0
        out[v] = r
    return out


def test_child_draws_the_same_pngs_as_make_figures(tmp_path):
    """Same bytes, whatever the order the variants arrive in (each figure once its variants are in)."""
    res = _results()
    here, there = tmp_path / "here", tmp_path / "there"
    here.mkdir()
    there.mkdir()
    make_figures(res, SETTINGS, [1e-3, 2e-3], here)
    fp = FigureProcess()
    try:
        fp.start(SETTINGS, [1e-3, 2e-3], there)
        for v in ("accommodated", "faulty", "accommodated_oracle", "nominal", "disturbed"):
            fp.add(v, res[v])
        paths = fp.finish()
    finally:
        fp.close()
    assert sorted(p.name for p in paths) == sorted(FIGURES)
    for name in FIGURES:
        assert (there / name).read_bytes() == (here / name).read_bytes(), name


def test_each_figure_needs_only_its_variants(tmp_path):
    """NEEDS is what each figure reads: drawn from those variants alone, it does not fail."""
    res = _results(1)
    for name, needs in NEEDS.items():
        make_figures({v: res[v] for v in needs}, SETTINGS, 1e-3, tmp_path, [name])
        with pytest.raises(KeyError):  # and each of them is needed
            make_figures({v: res[v] for v in needs[1:]}, SETTINGS, 1e-3, tmp_path, [name])


def test_child_error_is_raised_in_the_parent(tmp_path):
    """A figure that cannot be written: finish() raises the error make_figures raises here."""
    res = _results(2)
    (tmp_path / "fig5_residuals.png").mkdir()  # a folder of that name: savefig fails
    with pytest.raises(IsADirectoryError) as here:
        make_figures(res, SETTINGS, 1e-3, tmp_path)
    fp = FigureProcess()
    try:
        fp.start(SETTINGS, 1e-3, tmp_path)
        for v in res:
            fp.add(v, res[v])
        with pytest.raises(IsADirectoryError) as there:
            fp.finish()
    finally:
        fp.close()
    assert str(there.value) == str(here.value)


def test_dead_child_and_close(tmp_path):
    """A child that died is a ChildProcessError (an OSError: one line in the CLI); close() stops a
    running child and removes its folder; the child is in a session of its own (no Ctrl-C)."""
    res = _results(3)
    fp = FigureProcess()
    try:
        assert os.getsid(fp._proc.pid) == fp._proc.pid != os.getsid(0)
        fp.start(SETTINGS, 1e-3, tmp_path)
        os.kill(fp._proc.pid, signal.SIGKILL)
        fp._proc.wait()
        for v in res:
            fp.add(v, res[v])  # no BrokenPipeError here
        with pytest.raises(ChildProcessError, match="drawing process ended with status -9"):
            fp.finish()
    finally:
        fp.close()
    fp = FigureProcess()
    folder = fp._dir
    fp.start(SETTINGS, 1e-3, tmp_path)
    fp.add("nominal", res["nominal"])
    fp.close()
    assert fp._proc.poll() is not None and not folder.exists()


def test_child_that_cannot_start_is_one_line(tmp_path):
    """A child that fails before its protocol (here: an interpreter that cannot import a module) is a
    ChildProcessError quoting the last line it printed (nothing printed on this process's stderr)."""
    fp = FigureProcess([sys.executable, "-I", "-c", "import ftcfmu_not_there"])
    folder = fp._dir
    try:
        fp.start(SETTINGS, 1e-3, tmp_path)
        with pytest.raises(ChildProcessError, match=r"status 1 .*ModuleNotFoundError: No module named "
                                                    r"'ftcfmu_not_there'\)$"):
            fp.finish()
    finally:
        fp.close()
    assert not folder.exists()


def test_child_prints_nothing_on_stdout_and_ends_with_its_parent(tmp_path):
    """The child of a parent that ends without finish() (EOF on its stdin) ends quietly."""
    code = ("from ftcfmu.orchestration.figures import FigureProcess, FigureSettings\n"
            "fp = FigureProcess()\n"
            f"fp.start(FigureSettings((2,), (0.2,), 0.1, 1e-3), 1e-3, {str(tmp_path)!r})\n"
            "print(fp._proc.pid)\n")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0 and p.stderr == ""
    pid = int(p.stdout)
    deadline = time.monotonic() + 60
    while _alive(pid):  # it reads EOF on its stdin and exits
        assert time.monotonic() < deadline, "the figures child outlived its parent"
        time.sleep(0.05)
    assert list(tmp_path.iterdir()) == []


def _alive(pid: int) -> bool:
    """``pid`` runs (a zombie, or a reaped process, does not)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except (FileNotFoundError, ProcessLookupError):
        return False
