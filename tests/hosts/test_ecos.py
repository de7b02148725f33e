"""The ecos co-simulation engine (ecospy 0.7.2) runs our exported .ssp.

ecos is a C++ engine: in-process through ecospy (its Python binding) and as its
``ecos`` command-line program, which has no Python of its own (our wrapper loads
it) and runs the FMUs in parallel threads by default.  Both are compared with
our master's Jacobi run of the same system (ecos's fixed-step algorithm is
Jacobi too).
"""

from __future__ import annotations

import os
import shutil
import stat
import subprocess
from pathlib import Path

import numpy as np
import pytest

from ftcfmu.orchestration.case_study import Scenario, scenario_system
from ftcfmu.orchestration.master import run
from ftcfmu.orchestration.ssp import export_ssp

STOP, H = 3.0, 1e-3  # the fault at 2 s, isolated and accommodated within the run
STATE = ["plant.x[1]", "plant.x[2]", "plant.x[3]", "plant.x[4]", "uio.gamma_hat[2]", "uio.r_norm[1]",
         "uio.r_norm[2]", "ctrl.mode"]
FEEDTHROUGH = ["ctrl.u[1]", "ctrl.u[2]"]  # u = G e - K x_hat depends on the current input x_hat


@pytest.fixture(scope="module")
def jacobi(built_fmus, tmp_path_factory):
    system = scenario_system(Scenario(stop=STOP, algorithm="jacobi"), "accommodated",
                             built_fmus["VtolPlant"].parent).with_record(STATE + FEEDTHROUGH)
    ssp = export_ssp(system, tmp_path_factory.mktemp("ecos") / "vtol.ssp")
    return ssp, run(system)


def test_ecospy_matches_master_jacobi(jacobi):
    from ecospy import EcosSimulation
    ssp, ours = jacobi
    names = STATE + FEEDTHROUGH
    rows = []
    with EcosSimulation(step_size=H, ssp_path=str(ssp)) as sim:
        sim.init()
        for _ in range(int(round(STOP / H))):
            t = sim.step(1)
            rows.append([t] + [sim.get_real(v.replace(".", "::", 1)) for v in names])
    rows = np.array(rows)
    # ecos has no t0 row; row k is t_{k+1}
    np.testing.assert_allclose(rows[:, 0], ours["time"][1:], rtol=0, atol=1e-12)
    for j, v in enumerate(STATE):
        np.testing.assert_allclose(rows[:, 1 + j], ours[v][1:], rtol=0, atol=1e-9, err_msg=v)
    # ecos reads outputs after its connection transfer, so a feedthrough output already sees
    # the new input (our Jacobi records it right after the step): one row later in ours.  That
    # holds while the controller's gains are fixed; after the fault its do_step also updates
    # them, so the two sampling points differ there (the plant state above, which integrates
    # every applied u, still agrees to 1e-9 over the whole run).
    pre = int(round(2.0 / H)) - 1  # rows before the fault onset at 2 s
    for j, v in enumerate(FEEDTHROUGH, start=len(STATE)):
        np.testing.assert_allclose(rows[:pre, 1 + j], ours[v][2:pre + 2], rtol=0, atol=1e-9, err_msg=v)
    assert rows[-1, 1 + STATE.index("ctrl.mode")] == 1.0
    assert abs(rows[-1, 1 + STATE.index("uio.gamma_hat[2]")] - 0.7) < 7e-3


def ecos_cli(tmp: Path) -> Path:
    """ecospy's ``ecos`` program, copied executable (wheels may drop the mode bits)."""
    import ecospy
    exe = tmp / "ecos"
    shutil.copy(Path(ecospy.__file__).parent / "binaries" / "ecos", exe)
    exe.chmod(exe.stat().st_mode | stat.S_IXUSR)
    return exe


def test_ecos_cli_runs_ssp_and_exits_normally(jacobi, tmp_path):
    ssp, ours = jacobi
    exe = ecos_cli(tmp_path)
    work = tmp_path / "run"
    work.mkdir()
    shutil.copy(ssp, work / ssp.name)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "LD_PRELOAD", "VIRTUAL_ENV")}
    proc = subprocess.run([str(exe), "simulate", "--path", ssp.name, "--stopTime", str(STOP),
                           "--stepSize", str(H), "-l", "warn"], cwd=work, env=env,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    # fields are separated by ", " (matrix names such as Kn[1,2] hold a bare comma)
    rows = [ln.split(", ") for ln in (work / (ssp.stem + ".csv")).read_text().splitlines() if ln]
    head = [h.replace("::", ".").removesuffix("[REAL]") for h in rows[0]]
    assert len(set(map(len, rows))) == 1
    last = rows[-1]
    assert float(last[head.index("time")]) == pytest.approx(STOP, abs=1e-9)
    for v in STATE:  # the CSV has 6 decimals
        assert float(last[head.index(v)]) == pytest.approx(ours[v][-1], abs=6e-7), v
