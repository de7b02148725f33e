"""SSP round trip, libcosimpy cross-check, FMU container."""
from __future__ import annotations

import zipfile

import fmpy
import numpy as np
import pytest
from fmpy.ssp.ssd import read_ssd

from ftcfmu.orchestration.container import export_container
from ftcfmu.orchestration.master import run
from ftcfmu.orchestration.ssp import export_ssp, load_ssp, run_ssp_libcosim
from ftcfmu.orchestration.system import SystemFileError, load_system

from conftest import toy_expected


def max_diff(a, b, names):
    return max(float(np.max(np.abs(a[n] - b[n]))) for n in names)


def test_ssp_round_trip(toy_system, tmp_path):
    ssp = export_ssp(toy_system, tmp_path / "toy.ssp")
    with zipfile.ZipFile(ssp) as z:
        names = set(z.namelist())
    assert {"SystemStructure.ssd", "resources/ftcfix_statefb.fmu", "resources/ftcfix_cplant.fmu"} <= names
    ssd = read_ssd(str(ssp))            # validates against the SSP 1.0 schema
    ctrl = next(e for e in ssd.system.elements if e.name == "ctrl")
    params = {p.name: p.value for p in ctrl.parameterBindings[0].parameterValues[0].parameters}
    assert params == {"K[1,1]": "4.0", "K[1,2]": "2.0", "g": "1.0"}
    back = load_ssp(ssp)
    assert back.experiment == load_system(toy_system).experiment
    assert [str(c) for c in back.connections] == [str(c) for c in load_system(toy_system).connections]
    for alg in ("gauss-seidel", "jacobi"):
        a, b = run(load_system(toy_system), algorithm=alg), run(load_system(ssp), algorithm=alg)
        assert a.dtype.names == b.dtype.names
        assert max_diff(a, b, a.dtype.names) <= 1e-12


def test_ssp_without_step_needs_override(toy_system, tmp_path):
    ssp = export_ssp(toy_system, tmp_path / "toy.ssp")
    # strip the experiment, as an SSP made by another tool might
    src = zipfile.ZipFile(ssp)
    ssd = src.read("SystemStructure.ssd").decode()
    start = ssd.index("<ssd:DefaultExperiment")
    end = ssd.index("</ssd:DefaultExperiment>") + len("</ssd:DefaultExperiment>")
    bare = tmp_path / "bare.ssp"
    with zipfile.ZipFile(bare, "w") as z:
        for n in src.namelist():
            z.writestr(n, ssd[:start] + ssd[end:] if n == "SystemStructure.ssd" else src.read(n))
    with pytest.raises(SystemFileError, match="bare.ssp: the SSP gives no step size"):
        load_ssp(bare)
    r = run(load_ssp(bare, step=0.01, stop=0.5))
    np.testing.assert_allclose(r["plant.meas_0"], toy_expected(50, "gauss-seidel")[:, 0], atol=1e-12)


def test_libcosim_matches_jacobi(toy_system, tmp_path):
    ssp = export_ssp(toy_system, tmp_path / "toy.ssp")
    ours = run(load_system(toy_system), algorithm="jacobi")
    names = list(ours.dtype.names[1:])
    theirs = run_ssp_libcosim(ssp, stop=1.0, step=0.01, variables=names)
    assert len(theirs) == len(ours) - 1                    # no row at t0
    np.testing.assert_allclose(theirs["time"], ours["time"][1:], rtol=0, atol=1e-12)
    assert max_diff(ours[1:], theirs, names) <= 1e-9
    gs = run(load_system(toy_system), algorithm="gauss-seidel")
    assert max_diff(gs[1:], theirs, names) > 1e-4          # and it is not Gauss-Seidel


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_container_matches_master(toy_system, tmp_path, algorithm):
    fmu = export_container(toy_system, tmp_path / f"toy_{algorithm}.fmu", algorithm=algorithm)
    ours = run(load_system(toy_system), algorithm=algorithm)
    names = list(ours.dtype.names[1:])
    theirs = fmpy.simulate_fmu(str(fmu), start_time=0.0, stop_time=1.0, step_size=0.01,
                               output_interval=0.01, output=names)
    assert len(theirs) == len(ours)
    assert max_diff(ours, theirs, names) <= 1e-12
    other = run(load_system(toy_system), algorithm="jacobi" if algorithm == "gauss-seidel" else "gauss-seidel")
    assert max_diff(other, theirs, names) > 1e-4
