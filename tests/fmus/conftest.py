"""Session fixtures for the ftcfmu FMUs: built once into a temporary directory."""
from __future__ import annotations


import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave



@pytest.fixture(scope="session")
def unzipped(built_fmus, tmp_path_factory) -> dict[str, str]:
    """Persistent extraction dirs (fmpy.simulate_fmu accepts them and does not delete them).

    Each FMU is instantiated once here so that the vendored core package (the
    same name in all three) is imported from a directory that lives as long
    as the test session.
    """
    root = tmp_path_factory.mktemp("ftcfmu_unzipped")
    dirs = {}
    for name, fmu in built_fmus.items():
        d = extract(str(fmu), unzipdir=str(root / name))
        md = read_model_description(d)
        s = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier=md.coSimulation.modelIdentifier,
                      instanceName="warmup")
        s.instantiate(loggingOn=False)
        s.freeInstance()
        dirs[name] = d
    return dirs
