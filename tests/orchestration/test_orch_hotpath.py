"""The master's hot path: pre-converted ctypes arguments, the GIL policy, the calls per step, hooks."""
from __future__ import annotations

import ctypes
import warnings

import numpy as np
import pytest

from ftcfmu.orchestration.master import CallTimer, Master
from ftcfmu.orchestration.scenario import Scenario, scenario_system
from ftcfmu.orchestration.session import Session
from ftcfmu.orchestration.system import System

N = 50  # steps of the paper loop below (h = 1 ms)


@pytest.fixture
def paper(built_fmus) -> System:
    return scenario_system(Scenario(stop=N * 1e-3), "accommodated", next(iter(built_fmus.values())).parent,
                           threshold=1e-6)


def _counting_hook(calls: dict):
    def hook(name, fn):
        def counted(c, *args):
            calls.setdefault((name, c), []).append(args)
            return fn(c, *args)
        return counted
    return hook


def test_calls_per_step_of_the_paper_loop(paper):
    """Gauss-Seidel over plant -> uio -> ctrl (module docstring of schedule): the plant (no
    feedthrough, every input from ctrl, later) sets its inputs once per resolution, the bank (y from
    the plant, u from ctrl) twice, the controller once; each steps N times; the bank and the
    controller (feedthrough) read at each of the N + 1 resolutions, everyone after each step and once
    after initialization."""
    calls: dict = {}
    m = Master(paper)
    m.run(hook=_counting_hook(calls))
    names = [c.name for c in m.checked.components]
    per = {}
    for (name, c), args in calls.items():
        per.setdefault(c, {})[name] = len(args)
    assert len(per) == 3
    got = dict(zip(names, per.values()))  # first calls: each FMU's outputs after initialization, in order
    assert got["plant"] == {"fmi2SetReal": N + 1, "fmi2DoStep": N, "fmi2GetReal": 1 + N}
    assert got["uio"] == {"fmi2SetReal": 2 * (N + 1), "fmi2DoStep": N, "fmi2GetReal": 1 + (N + 1) + N}
    assert got["ctrl"] == {"fmi2SetReal": N + 1, "fmi2DoStep": N, "fmi2GetReal": 1 + (N + 1) + N}


def test_hook_sees_python_values(paper):
    """A hook gets fmpy's functions and Python values: an int component, float t = k h (exactly
    the loop's t0 + k*h), float h, 1; an int count with a value-reference array."""
    calls: dict = {}
    Master(paper).run(hook=_counting_hook(calls))
    for (name, c), args in calls.items():
        assert type(c) is int
        if name == "fmi2DoStep":
            t, h, flag = zip(*args)
            assert all(type(x) is float for x in t + h) and set(flag) == {1}
            assert list(t) == [0.0 + k * 1e-3 for k in range(N)] and set(h) == {1e-3}
        else:
            assert all(type(a[1]) is int and isinstance(a[0], ctypes.Array) for a in args)


def test_timed_run_gives_the_same_rows(paper):
    """The CallTimer wraps the loop's own functions (ctypes arguments passed through): same bits,
    and the time it sums is a part of the run's."""
    m = Master(paper)
    plain = m.run()
    timed = m.run(timed=True)
    assert plain.tobytes() == timed.tobytes()
    assert 0 < m.stats.fmu_time < m.stats.wall
    assert CallTimer.ctypes_args


def test_gil_kept_only_for_fmus_running_python(toy_system):
    """The toy system's native C plant is called through a GIL-releasing prototype, its pythonfmu
    controller through a GIL-keeping one (ctypes' PYTHONAPI flag), both without argtypes."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        m = Master(System.load(toy_system))
    with Session() as s:
        insts = {c.name: s.acquire(c.name, c.fmu, c.md) for c in m.checked.components}
        m._initialize(list(insts.values()), 0.0, 1.0)
        assert not insts["plant"].hosts_python and insts["ctrl"].hosts_python
        for name, inst in insts.items():
            fns = inst.functions()
            for fn in (fns.set_real, fns.get_real, fns.do_step):
                keeps = bool(fn._flags_ & ctypes._FUNCFLAG_PYTHONAPI)
                assert keeps == (name == "ctrl") and not fn.argtypes  # () : no conversion
            # the typed tables stay fmpy's own (argtypes, Python values)
            assert fns.get["Integer"].argtypes is not None


def test_failing_step_still_names_fmu_and_call(paper):
    """A non-zero status of the fast doStep (turned into fmi2Error by a hook from t = 0.02 on)
    reaches Instance.check: the FMU, the FMI call and the step's time."""
    from ftcfmu.orchestration.master import SimulationError

    def hook(name, fn):
        if name != "fmi2DoStep":
            return fn
        return lambda c, t, h, nsp: fn(c, t, h, nsp) or (3 if t >= 0.02 - 1e-12 else 0)

    with pytest.raises(SimulationError) as ei:
        Master(paper).run(hook=hook)
    assert ei.value.component == "plant" and ei.value.call == "fmi2DoStep"
    assert ei.value.time == pytest.approx(0.02, abs=1e-12) and ei.value.rows == 21
    assert np.array_equal(ei.value.partial["time"], np.arange(21) * 1e-3)
