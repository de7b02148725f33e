"""Our three FMUs in another FMI tool: libcosimpy (OSP libcosim) on the exported .ssp.

libcosim's fixed-step algorithm is Jacobi, so it is compared with our
master's Jacobi run.  (The fmutool container of these three pythonfmu FMUs
aborts the Python process when stepped under fmpy here; it is tested on the
fixture FMUs in test_orch_exchange.py only.)  Paper
scenario shortened to 2.5 s (disturbance at 1 s, fault at 2 s) for run time.
"""
from __future__ import annotations

import numpy as np
import pytest

from orchestration.case_study import Scenario, scenario_system
from orchestration.master import run
from orchestration.ssp import export_ssp, run_ssp_libcosim

VARS = ["plant.x[1]", "plant.x[2]", "plant.x[3]", "plant.x[4]", "uio.gamma_hat[2]", "uio.r_norm[1]",
        "uio.r_norm[2]", "ctrl.u[1]", "ctrl.u[2]", "ctrl.mode"]


@pytest.fixture(scope="module")
def vtol(built_fmus):
    d = built_fmus["VtolPlant"].parent
    sc = Scenario(stop=2.5, algorithm="jacobi")
    system = scenario_system(sc, "accommodated", d).with_record(VARS)
    return system, run(system)


def test_libcosim_matches_master_jacobi(vtol, tmp_path):
    system, ours = vtol
    ssp = export_ssp(system, tmp_path / "vtol.ssp")
    theirs = run_ssp_libcosim(ssp, 2.5, 1e-3, VARS)
    assert len(theirs) == len(ours) - 1  # libcosim has no t0 row
    np.testing.assert_allclose(theirs["time"], ours["time"][1:], atol=1e-12)
    for v in VARS:
        np.testing.assert_allclose(theirs[v], ours[v][1:], rtol=0, atol=1e-9, err_msg=v)
    # the scenario really happened in both: fault isolated and accommodated
    assert theirs["ctrl.mode"][-1] == 1.0 and abs(theirs["uio.gamma_hat[2]"][-1] - 0.7) < 7e-3
