"""Shared closed-loop runs of the paper scenario (computed once per session)."""
import pytest

from paper_runs import paper_run


@pytest.fixture(scope="session")
def vtol_runs_diag():
    """{0-based faulty actuator: (ClosedLoopResult, Diagnoser)} for actuators 2 and 1."""
    return {act: paper_run(act) for act in (1, 0)}


@pytest.fixture(scope="session")
def vtol_runs(vtol_runs_diag):
    return {act: run for act, (run, _) in vtol_runs_diag.items()}
