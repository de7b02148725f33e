"""Branching from a saved FMU state (``Master.run_branches``): each branch equals its own run, bit for bit.

The reference is each system run alone from t0 (fresh instances); the branches share
the run up to a step before the earliest fault onset, then restore every FMU's state
and set their own (tunable) fault parameters.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from ftcfmu.orchestration.master import BranchError, Master, SimulationError
from ftcfmu.orchestration.scenario import Scenario, scenario_system
from ftcfmu.orchestration.session import Session

from tests.campaign.campaign_helpers import same_rows

STOP, H = 0.6, 1e-3
FAULTS = [dict(actuators=(2,), magnitude=(0.7,), onset=(0.3,)),
          dict(actuators=(1,), magnitude=(0.4,), onset=(0.35,), ramp=(0.1,)),
          dict(actuators=(1, 2), magnitude=(0.5, 0.6), onset=(0.32, 0.4)),
          dict(actuators=(1,), magnitude=(0.0,))]  # fault-free


def _systems(fmu_dir, **kw):
    return [scenario_system(Scenario(stop=STOP, disturbance_onset=0.1, **f, **kw), "accommodated", fmu_dir)
            for f in FAULTS]


K_BRANCH = math.floor(0.3 / H - 1e-9)  # the last step before the earliest onset (t = 0.299 s)


@pytest.mark.parametrize("kw", [{}, {"algorithm": "jacobi"}, {"controller_step": 2e-3},
                                {"noise_std": 1e-3, "seed": 4, "threshold": 0.05}],
                         ids=["gauss-seidel", "jacobi", "multi-rate", "noisy"])
def test_each_branch_is_its_own_run(fmu_dir, kw):
    systems = _systems(fmu_dir, **kw)
    alone = [Master(s).run() for s in systems]
    with Session() as session:
        branched = Master(systems[0]).run_branches(K_BRANCH, systems, session=session)
        again = Master(systems[1]).run_branches(K_BRANCH, systems[::-1], session=session)  # reused instances
    for a, b, c in zip(alone, branched, again[::-1]):
        assert same_rows(a, b) and same_rows(a, c)
    assert np.max(alone[0]["plant.gamma[2]"]) == 0.7  # the faults did act (after the branch point)
    assert not same_rows(alone[0], alone[3])


def test_a_failing_branch_is_its_error_and_the_next_one_runs(fmu_dir):
    systems = _systems(fmu_dir)
    bad = systems[1].with_parameters({"plant": {"fault_gamma[1]": 1.5}})  # gamma >= 1: refused when set
    out = Master(systems[0]).run_branches(K_BRANCH, [systems[0], bad, systems[2]])
    assert isinstance(out[1], SimulationError) and "fault_gamma[1]" in str(out[1])
    assert same_rows(out[0], Master(systems[0]).run()) and same_rows(out[2], Master(systems[2]).run())


@pytest.mark.parametrize("change, needle", [
    ({"plant": {"noise_seed": 9}}, "plant.noise_seed differs and is not a tunable parameter"),
    ({"uio": {"threshold[1]": 1e-3}}, "uio.threshold[1] differs and is not a tunable parameter"),
])
def test_a_branch_that_differs_in_more_than_tunable_parameters_is_refused(fmu_dir, change, needle):
    systems = _systems(fmu_dir)
    with pytest.raises(BranchError, match=needle.replace("[", r"\[").replace("]", r"\]")):
        Master(systems[0]).run_branches(K_BRANCH, [systems[1], systems[1].with_parameters(change)])


def test_the_branch_step_must_be_inside_the_run(fmu_dir):
    s = _systems(fmu_dir)[0]
    for k in (0, round(STOP / H)):
        with pytest.raises(BranchError, match="branch step"):
            Master(s).run_branches(k, [s])


@pytest.mark.parametrize("name, bad", [("fault_gamma[1]", float("nan")), ("fault_gamma[1]", float("inf")),
                                       ("fault_gamma[1]", -0.5), ("fault_gamma[1]", 1e300),
                                       ("fault_onset[1]", float("inf")), ("fault_ramp[1]", -1.0)])
def test_a_refused_fault_parameter_while_stepping_leaves_the_plant_as_it_was(fmu_dir, name, bad):
    from fmpy import extract, read_model_description
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi2 import FMU2Slave

    path = str(fmu_dir / "VtolPlant.fmu")
    md = read_model_description(path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    s = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName="plant")
    s.instantiate()
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    s.doStep(0.0, H)
    before = s.getReal([vr[name]])
    with pytest.raises(FMICallException):
        s.setReal([vr[name]], [bad])
    assert s.getReal([vr[name]]) == before  # refused: the old value stands
    s.setReal([vr["fault_gamma[1]"], vr["fault_onset[1]"]], [0.3, 2 * H])  # and a good one is taken
    s.doStep(H, H)
    s.doStep(2 * H, H)
    assert s.getReal([vr["gamma[1]"]]) == [0.3]
    s.terminate()
    s.freeInstance()
