"""FMU reuse across runs (``orchestration/session.py``): a reset instance gives a fresh instance's rows.

The reference of every comparison is a run without a session (each FMU unpacked,
instantiated and freed for that run alone); the rows must be equal bit for bit,
whatever ran on the reused instances before (other parameters, noise, a run that
failed in initialisation, a run that blew up to inf).
"""
from __future__ import annotations

import numpy as np
import pytest

from ftcfmu.orchestration.master import Master, NonFiniteError, SimulationError
from ftcfmu.orchestration.scenario import Scenario, scenario_system
from ftcfmu.orchestration.session import Session

from tests.campaign.campaign_helpers import same_rows

STOP = 0.6


def _system(fmu_dir, **kw):
    sc = Scenario(stop=STOP, **{"onset": (0.3,), "disturbance_onset": 0.1, **kw})
    return scenario_system(sc, "accommodated", fmu_dir)


@pytest.fixture(scope="module")
def systems(fmu_dir):
    return {
        "paper": _system(fmu_dir),
        "actuator 1, 0.4": _system(fmu_dir, actuators=(1,), magnitude=(0.4,)),
        "noise seed 3": _system(fmu_dir, noise_std=1e-3, seed=3, threshold=0.05),
        "both, ramp": _system(fmu_dir, actuators=(1, 2), magnitude=(0.5,), ramp=(0.1,)),
    }


def test_reused_instances_give_fresh_rows(systems):
    fresh = {k: Master(s).run() for k, s in systems.items()}
    with Session() as session:
        for key in ["paper", "actuator 1, 0.4", "noise seed 3", "paper", "both, ramp", "noise seed 3"]:
            rows = Master(systems[key]).run(session=session)
            assert same_rows(rows, fresh[key]), key
        assert session.instantiations == 3  # one per FMU: every later run reused them
        assert session.reuses == 3 * 5


def test_reuse_after_failed_runs(systems, fmu_dir):
    ref = Master(systems["paper"]).run()
    bad_init = systems["paper"].with_parameters({"plant": {"fault_gamma[2]": 1.5}})  # gamma >= 1: init fails
    unstable = systems["paper"].with_parameters({"plant": {"A[1,1]": 2e5}})  # overflows to inf in a few steps
    with Session() as session:
        Master(systems["noise seed 3"]).run(session=session)
        with pytest.raises(SimulationError) as init_err:
            Master(bad_init).run(session=session)
        assert "fault_gamma[2]" in str(init_err.value)
        assert same_rows(Master(systems["paper"]).run(session=session), ref)
        with pytest.raises(NonFiniteError):
            Master(unstable).run(session=session)
        assert same_rows(Master(systems["paper"]).run(session=session), ref)
        # the failed runs' log messages are not carried into the next run's error
        with pytest.raises(SimulationError) as again:
            Master(bad_init).run(session=session)
        assert str(again.value).count("fault_gamma[2]") == str(init_err.value).count("fault_gamma[2]")
        assert session.instantiations == 3


def test_closed_session_frees_and_refuses(systems):
    session = Session()
    Master(systems["paper"]).run(session=session)
    folders = list(session._folders.values())
    assert folders and all(d.is_dir() for d in folders)
    session.close()
    assert not any(d.exists() for d in folders)
    with pytest.raises(RuntimeError, match="closed"):
        Master(systems["paper"]).run(session=session)


def test_noise_free_references_of_any_seed_are_one_run(fmu_dir):
    """The fact the campaign's reference sharing rests on: without noise (and no drawn plant) the seed
    changes no bit of a run; with noise it does, and then each seed keeps its own reference."""
    import tomllib

    from ftcfmu.orchestration.campaign_run import prepare
    from ftcfmu.orchestration.campaign_spec import parse_spec

    ref = {seed: Master(_system(fmu_dir, seed=seed, magnitude=(0.0,), activation="never")).run() for seed in (0, 7)}
    assert same_rows(ref[0], ref[7])
    noisy = {seed: Master(_system(fmu_dir, seed=seed, noise_std=1e-3, threshold=0.05)).run() for seed in (0, 7)}
    assert not np.array_equal(noisy[0]["plant.y[1]"], noisy[7]["plant.y[1]"])

    text = f"[base]\nstop = {STOP}\n[factors]\nactuator = [2]\nonset = [0.3]\nnoise_std = [0.0, 1e-3]\nseed = [0, 7, 9]\n"
    scenarios, refs, plan = prepare(parse_spec(tomllib.loads(text), "t.toml"))
    by_noise = {}
    for s in scenarios:
        by_noise.setdefault(s.params["noise_std"], set()).add(plan[s.id][2])
    assert len(by_noise[0.0]) == 1 and len(by_noise[1e-3]) == 3
    assert len(refs) == 4
