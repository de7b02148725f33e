"""Run-time edges of the master: whose log, non-finite values, bounded memory, no leftovers, Ctrl-C.

The CLI cases run ``ftcfmu run --system`` in a child interpreter (as a user does), with
a private TMPDIR so that leftover unpacked FMU folders can be seen.
"""
from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from ftcfmu.orchestration.master import NonFiniteError, SimulationError, run
from ftcfmu.orchestration.results import read_csv
from ftcfmu.orchestration.system import load_system

from conftest import H, write_system

CLI = [sys.executable, "-m", "ftcfmu.orchestration.cli"]


def cli(args, tmpdir: Path, timeout=300) -> subprocess.CompletedProcess:
    tmpdir.mkdir(exist_ok=True)
    env = {**os.environ, "TMPDIR": str(tmpdir)}
    return subprocess.run(CLI + args, capture_output=True, text=True, timeout=timeout, env=env)


def one_line(stderr: str) -> str:
    lines = [ln for ln in stderr.splitlines() if not ln.startswith("ftcfmu: warning:")]
    assert len(lines) == 1, stderr
    assert "Traceback" not in stderr
    return lines[0]


# ------------------------------------------------------------------ item 3: each FMU's own log
@pytest.mark.parametrize("position", [0, 1, 2])
def test_log_reaches_the_failing_fmu_whatever_its_position(tmp_path, fmus, position):
    """fmpy's logger proxy has one static target; each FMU must still get its own messages."""
    tables = {
        "ramp": f'[components.ramp]\nfmu = "{fmus["ftcfix_ramp"]}"\n',
        "int": f'[components.int]\nfmu = "{fmus["ftcfix_integrator"]}"\n',
    }
    bad = (f'[components.bad]\nfmu = "{fmus["ftcfix_failing"]}"\n'
           '[components.bad.parameters]\nmode = 0\nfail_at = 0.05\n')
    names = ["ramp", "int"]
    names.insert(position, "bad")
    body = "\n".join(bad if n == "bad" else tables[n] for n in names)
    path = tmp_path / "log.toml"
    path.write_text('connections = ["ramp.y -> bad.u", "bad.y -> int.u"]\n'
                    f"[experiment]\nstop = 0.1\nstep = {H}\n" + body)
    with pytest.raises(SimulationError) as ei:
        run(load_system(path))
    e = ei.value
    assert e.component == "bad"
    assert any("ftcfix_failing gives up" in m for m in e.messages), e.messages
    assert "gives up" in str(e)


def _vtol_toml(built_fmus, tmp_path, plant_params: dict, stop=0.05) -> Path:
    from ftcfmu.orchestration.scenario import Scenario, scenario_system

    system = scenario_system(Scenario(stop=stop), "accommodated", built_fmus["VtolPlant"].parent)
    return system.with_parameters({"plant": plant_params}).write_toml(tmp_path / "system.toml")


def test_cli_names_the_plant_reason_for_a_nan_gamma(built_fmus, tmp_path):
    """The plant is listed first: its initialisation error must carry its own reason."""
    path = _vtol_toml(built_fmus, tmp_path, {"fault_gamma[2]": math.nan})
    p = cli(["run", "--system", str(path), "--out", str(tmp_path / "o")], tmp_path / "tmp")
    assert p.returncode == 1, p.stderr
    line = one_line(p.stderr)
    assert "FMU 'plant'" in line and "fault_gamma[2]" in line and "not finite" in line, line
    assert list((tmp_path / "tmp").iterdir()) == []      # no unpacked FMU left behind


# ------------------------------------------------------------------ item 13: nan / inf outputs
@pytest.fixture
def overflow_system(tmp_path, fmus):
    """ramp y = slope t with slope 1e308 overflows to inf at the first t_k > 1.7976931348623157."""
    return write_system(tmp_path, "overflow.toml", f"""
        connections = ["ramp.y -> int.u"]
        [experiment]
        stop = 3.0
        step = 0.1
        [components.ramp]
        fmu = "{fmus['ftcfix_ramp']}"
        parameters = {{ slope = 1e308 }}
        [components.int]
        fmu = "{fmus['ftcfix_integrator']}"
        """)


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_non_finite_output_stops_the_run(overflow_system, tmp_path, algorithm):
    k_bad = next(k for k in range(31) if 1e308 * (k * 0.1) == math.inf)   # 18
    with pytest.raises(NonFiniteError) as ei:
        run(load_system(overflow_system), algorithm=algorithm, out_dir=tmp_path / "o")
    e = ei.value
    assert (e.component, e.variable, e.value) == ("ramp", "y", math.inf)
    assert e.time == pytest.approx(k_bad * 0.1, abs=1e-12)
    # the rows up to and including the bad one are kept, in memory and on disk
    assert len(e.partial) == k_bad + 1 and np.isfinite(e.partial["ramp.y"][:-1]).all()
    on_disk = read_csv(tmp_path / "o" / "results.csv")
    assert np.array_equal(on_disk["ramp.y"], e.partial["ramp.y"])
    assert np.array_equal(on_disk["time"], e.partial["time"])


def test_cli_non_finite_one_line(overflow_system, tmp_path):
    p = cli(["run", "--system", str(overflow_system), "--out", str(tmp_path / "o")], tmp_path / "tmp")
    assert p.returncode == 1
    line = one_line(p.stderr)
    assert "FMU 'ramp'" in line and "y = inf" in line and "t=1.8" in line and "19 rows kept" in line, line
    assert len(read_csv(tmp_path / "o" / "results.csv")) == 19
    assert list((tmp_path / "tmp").iterdir()) == []


def test_cli_unstable_plant_stops(built_fmus, tmp_path):
    """An unstable A (x' = 1000 x on x1) overflows in well under a second of simulated time."""
    path = _vtol_toml(built_fmus, tmp_path, {"A[1,1]": 1000.0}, stop=2.0)
    p = cli(["run", "--system", str(path), "--out", str(tmp_path / "o")], tmp_path / "tmp")
    assert p.returncode == 1, p.stderr
    line = one_line(p.stderr)
    assert "not finite" in line and "FMU '" in line, line
    rows = read_csv(tmp_path / "o" / "results.csv")
    t_stop = float(line.split("t=")[1].split(":")[0])
    assert 0 < t_stop < 2.0 and rows["time"][-1] == pytest.approx(t_stop, abs=1e-12)


# ------------------------------------------------------------------ item 10: bounded memory
def _maxrss_kb(args, tmpdir: Path) -> int:
    code = ("import resource, sys; from ftcfmu.orchestration.cli import main; "
            f"rc = main({args!r}); print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss); "
            "sys.stdout.flush(); import os; os._exit(rc)")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600,
                       env={**os.environ, "TMPDIR": str(tmpdir)})
    assert p.returncode == 0, p.stderr
    return int(p.stdout.split()[-1])


def test_cli_memory_does_not_grow_with_stop(tmp_path, fmus):
    """1e4 vs 1e6 steps of two native FMUs: holding all rows would add 40 MB; the CLI streams them."""
    path = write_system(tmp_path, "long.toml", f"""
        connections = ["p.meas_0 -> q.act_cmd_0", "q.meas_0 -> p.act_cmd_0"]
        [experiment]
        stop = 1.0
        step = 1e-4
        [components.p]
        fmu = "{fmus['ftcfix_cplant']}"
        parameters = {{ x0_1 = 0.5 }}
        [components.q]
        fmu = "{fmus['ftcfix_cplant']}"
        """)
    tmpdir = tmp_path / "tmp"
    tmpdir.mkdir()
    short = _maxrss_kb(["run", "--system", str(path), "--out", str(tmp_path / "a"), "--stop", "1"], tmpdir)
    long = _maxrss_kb(["run", "--system", str(path), "--out", str(tmp_path / "b"), "--stop", "100"], tmpdir)
    assert long <= 1.15 * short, (short, long)
    r = read_csv(tmp_path / "b" / "results.csv")
    assert len(r) == 1_000_001 and r["time"][-1] == 100.0


# ------------------------------------------------------------------ item 11: no leftovers
def test_hundred_runs_leave_nothing(ramp_system, tmp_path):
    """In one process: sys.path does not grow, RSS grows < 10 MB, no unpacked folder stays."""
    tmpdir = tmp_path / "tmp"
    tmpdir.mkdir()
    code = f"""
import sys, warnings
warnings.simplefilter("ignore")
from ftcfmu.orchestration.master import run
from ftcfmu.orchestration.system import load_system
def rss_kb():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * 4096 // 1024
s = load_system({str(ramp_system)!r})
for _ in range(10):
    run(s)
path0, rss0 = list(sys.path), rss_kb()
for _ in range(100):
    run(s)
print(sys.path == path0, rss_kb() - rss0)
"""
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600,
                       env={**os.environ, "TMPDIR": str(tmpdir)})
    assert p.returncode == 0, p.stderr
    same_path, growth_kb = p.stdout.split()
    assert same_path == "True"
    assert int(growth_kb) < 10 * 1024, growth_kb
    assert list(tmpdir.iterdir()) == []


def test_failed_runs_leave_nothing(tmp_path, fmus, overflow_system):
    before = list(sys.path)
    tmpdir = tmp_path / "tmp"
    p = cli(["run", "--system", str(overflow_system), "--out", str(tmp_path / "o")], tmpdir)
    assert p.returncode == 1 and list(tmpdir.iterdir()) == []
    with pytest.raises(NonFiniteError):
        run(load_system(overflow_system))
    assert sys.path == before


# ------------------------------------------------------------------ item 12: Ctrl-C
@pytest.mark.parametrize("signum,status,how", [(signal.SIGINT, 130, ""), (signal.SIGTERM, 143, " (SIGTERM)")])
def test_ctrl_c_keeps_rows_and_cleans_up(toy_system, tmp_path, signum, status, how):
    """SIGINT (Ctrl-C) or SIGTERM to a real ``ftcfmu run --system`` on a long run (a pythonfmu controller)."""
    tmpdir = tmp_path / "tmp"
    tmpdir.mkdir()
    out = tmp_path / "o"
    csv = out / "results.csv"
    child = subprocess.Popen(CLI + ["run", "--system", str(toy_system), "--out", str(out), "--stop", "1e5"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                             env={**os.environ, "TMPDIR": str(tmpdir)})
    try:
        deadline = time.monotonic() + 120
        while not (csv.is_file() and csv.stat().st_size > 20_000):   # running, some blocks written
            assert child.poll() is None and time.monotonic() < deadline, child.communicate()
            time.sleep(0.05)
        child.send_signal(signum)
        _, err = child.communicate(timeout=60)
    finally:
        if child.poll() is None:
            child.kill()
    assert child.returncode == status, err
    line = one_line(err)
    prefix = f"ftcfmu: interrupted{how} at t = "
    assert line.startswith(prefix) and line.endswith(f" rows kept in {csv}"), line
    t_text, rows_text = line[len(prefix):].split("; ")
    n_rows = int(rows_text.split()[0])
    r = read_csv(csv)
    assert len(r) == n_rows > 100
    assert r["time"][-1] == pytest.approx(float(t_text), abs=1e-9)
    assert np.array_equal(r["time"], np.arange(n_rows) * H)   # whole rows, t_k = k h
    assert list(tmpdir.iterdir()) == []


# ------------------------------------------------------------------ CSV blocks: exact floats
@pytest.mark.parametrize("with_non_finite", [False, True])
def test_csv_floats_round_trip_bit_exact(tmp_path, with_non_finite):
    """Every double written reads back to the same bits (Python's float() rounds correctly)."""
    from ftcfmu.orchestration.results import CsvRecorder

    rng = np.random.default_rng(7)
    block = rng.integers(0, 2**64, size=(400, 6), dtype=np.uint64).view(np.float64).copy()
    block[~np.isfinite(block)] = 1.0
    block[:12, 0] = [0.0, -0.0, 5e-324, -5e-324, 2.2250738585072014e-308, 1.7976931348623157e308,
                     -1.7976931348623157e308, 0.1, 1 / 3, 1e16, 1e-5, 123456789012345678.0]
    if with_non_finite:
        block[5, 3], block[6, 4], block[7, 5] = np.nan, np.inf, -np.inf
    rec = CsvRecorder(tmp_path / "r.csv", [f"c{j}" for j in range(5)], np.arange(1, 6), block=64)
    for row in block:
        rec.record(row[0], row)
    rec.close()
    lines = (tmp_path / "r.csv").read_text().splitlines()
    assert lines[0] == "time,c0,c1,c2,c3,c4" and len(lines) == 401
    back = np.array([[float(x) for x in ln.split(",")] for ln in lines[1:]])
    assert np.array_equal(back.view(np.uint64), block.view(np.uint64))   # -0.0 and the nan bits too
    assert np.array_equal(read_csv(tmp_path / "r.csv")["c4"], block[:, 5], equal_nan=True)


def test_fmu_without_binary_is_a_one_line_failure(tmp_path, fmus):
    import zipfile

    bare = tmp_path / "bare.fmu"
    with zipfile.ZipFile(fmus["ftcfix_ramp"]) as src, zipfile.ZipFile(bare, "w") as dst:
        for item in src.infolist():
            if not item.filename.startswith("binaries/"):
                dst.writestr(item, src.read(item))
    path = write_system(tmp_path, "bare.toml", f"""
        [experiment]
        stop = 0.1
        step = 0.1
        [components.ramp]
        fmu = "{bare}"
        """)
    p = cli(["run", "--system", str(path), "--out", str(tmp_path / "o")], tmp_path / "tmp")
    # the pre-run checks name the missing binary (a user error, exit 2) before anything is unpacked
    assert p.returncode == 2, p.stderr
    line = one_line(p.stderr)
    assert "no binary for this platform" in line and "ftcfix_ramp.so" in line, line
    assert list((tmp_path / "tmp").iterdir()) == []
