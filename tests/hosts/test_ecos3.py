"""The ecos engine (ecospy 0.7.2) runs the FMI 3.0 variants' exported .ssp.

The same checks as ``test_ecos.py`` for FMI 2.0: in-process through ecospy against
our master's Jacobi run of the same system, and the ``ecos`` command-line program (a
C++ host with no Python of its own: the FMI 3.0 wrapper loads it) exiting normally.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ftcfmu.orchestration.case_study import Scenario, scenario_system
from ftcfmu.orchestration.master import run
from ftcfmu.orchestration.ssp import export_ssp

sys.path.insert(0, str(Path(__file__).parent))
from test_ecos import ecos_cli  # noqa: E402

STOP, H = 3.0, 1e-3  # the fault at 2 s, isolated and accommodated within the run
STATE = ["plant.x[1]", "plant.x[2]", "plant.x[3]", "plant.x[4]", "uio.gamma_hat[2]", "uio.r_norm[1]",
         "uio.r_norm[2]", "ctrl.mode"]


@pytest.fixture(scope="module")
def jacobi3(built_fmus3, tmp_path_factory):
    system = scenario_system(Scenario(stop=STOP, algorithm="jacobi"), "accommodated",
                             built_fmus3["VtolPlant"].parent).with_record(STATE)
    ssp = export_ssp(system, tmp_path_factory.mktemp("ecos3") / "vtol3.ssp")
    return ssp, run(system)


def test_ecospy_runs_fmi3_ssp_like_master_jacobi(jacobi3):
    from ecospy import EcosSimulation
    ssp, ours = jacobi3
    rows = []
    with EcosSimulation(step_size=H, ssp_path=str(ssp)) as sim:
        sim.init()
        for _ in range(int(round(STOP / H))):
            t = sim.step(1)
            rows.append([t] + [sim.get_real(v.replace(".", "::", 1)) for v in STATE])
    rows = np.array(rows)
    np.testing.assert_allclose(rows[:, 0], ours["time"][1:], rtol=0, atol=1e-12)  # ecos has no t0 row
    for j, v in enumerate(STATE):
        np.testing.assert_allclose(rows[:, 1 + j], ours[v][1:], rtol=0, atol=1e-9, err_msg=v)
    assert rows[-1, 1 + STATE.index("ctrl.mode")] == 1.0  # accommodated within the run


def test_ecos_cli_runs_fmi3_ssp_and_exits_normally(jacobi3, tmp_path):
    ssp, ours = jacobi3
    exe = ecos_cli(tmp_path)
    work = tmp_path / "run"
    work.mkdir()
    shutil.copy(ssp, work / ssp.name)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "LD_PRELOAD", "VIRTUAL_ENV")}
    proc = subprocess.run([str(exe), "simulate", "--path", ssp.name, "--stopTime", str(STOP),
                           "--stepSize", str(H), "-l", "warn"], cwd=work, env=env,
                          capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    rows = [ln.split(", ") for ln in (work / (ssp.stem + ".csv")).read_text().splitlines() if ln]
    head = [h.replace("::", ".").removesuffix("[REAL]") for h in rows[0]]
    last = rows[-1]
    assert float(last[head.index("time")]) == pytest.approx(STOP, abs=1e-9)
    for v in STATE:  # the CSV has 6 decimals
        assert float(last[head.index(v)]) == pytest.approx(ours[v][-1], abs=6e-7), v
