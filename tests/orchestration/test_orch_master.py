"""Master algorithms against analytic results."""
from __future__ import annotations

import numpy as np
import pytest

from ftcfmu.orchestration.master import Master, SimulationError, run
from ftcfmu.orchestration.results import read_csv
from ftcfmu.orchestration.system import load_system

from conftest import H, toy_expected, write_system


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_ramp_into_integrator(ramp_system, algorithm):
    """No direct feedthrough anywhere: both algorithms give the same sampled-data answer."""
    r = run(load_system(ramp_system), algorithm=algorithm)
    h, n = 0.1, 10
    assert len(r) == n + 1
    assert np.array_equal(r["time"], 0.0 + np.arange(n + 1) * h)   # t_k = t0 + k*h, not accumulated
    k = np.arange(n + 1)
    np.testing.assert_allclose(r["ramp.y"], k * h, rtol=0, atol=1e-14)
    # the integrator holds ramp(t_k) over [t_k, t_k+1): y_k = h^2 k (k - 1) / 2
    np.testing.assert_allclose(r["int.y"], h * h * k * (k - 1) / 2, rtol=0, atol=1e-14)


@pytest.fixture
def gain_chain(tmp_path, fmus):
    """ramp -> gain with direct feedthrough (u = g - K x, K = [-2, 0]) -> integrator."""
    return write_system(tmp_path, "chain.toml", f"""
        connections = ["ramp.y -> gain.x[1]", "gain.u[1] -> int.u"]
        [experiment]
        stop = 1.0
        step = 0.1
        [components.int]
        fmu = "{fmus['ftcfix_integrator']}"
        [components.gain]
        fmu = "{fmus['ftcfix_statefb']}"
        parameters = {{ K = [[-2.0, 0.0]], g = 0.0 }}
        [components.ramp]
        fmu = "{fmus['ftcfix_ramp']}"
        """)


def test_jacobi_lags_gauss_seidel_by_one_step(gain_chain):
    """Through a feedthrough FMU, Gauss-Seidel sees u(t_k) = 2 t_k, Jacobi u(t_{k-1})."""
    h, n = 0.1, 10
    k = np.arange(n + 1)
    gs = run(load_system(gain_chain), algorithm="gauss-seidel")
    ja = run(load_system(gain_chain), algorithm="jacobi")
    np.testing.assert_allclose(gs["int.y"], h * h * k * (k - 1), rtol=0, atol=1e-13)
    np.testing.assert_allclose(ja["int.y"], h * h * np.maximum(k - 1, 0) * np.maximum(k - 2, 0), rtol=0, atol=1e-13)
    np.testing.assert_allclose(ja["int.y"][1:], gs["int.y"][:-1], rtol=0, atol=1e-13)
    assert abs(gs["int.y"][-1] - ja["int.y"][-1]) > 0.1     # and they really differ


def test_gauss_seidel_resolution_order(gain_chain):
    """The gain (feedthrough on x[1]) is resolved after the ramp that feeds it."""
    m = Master(load_system(gain_chain), algorithm="gauss-seidel")
    names = [m.checked.components[i].name for i in m.order]
    assert names.index("ramp") < names.index("gain")


def test_explicit_order_overrides_and_is_checked(gain_chain):
    from ftcfmu.orchestration.system import SystemFileError

    base = load_system(gain_chain)          # declared: int, gain, ramp
    m = Master(base.with_experiment(order=("ramp", "int", "gain")))
    assert [m.checked.components[i].name for i in m.order] == ["ramp", "int", "gain"]
    with pytest.raises(SystemFileError, match=r"chain.toml: experiment.order .* every component exactly once"):
        Master(base.with_experiment(order=("ramp", "gain")))


def test_oscillator_loop(tmp_path, fmus):
    """Two integrators in a loop, no feedthrough: both algorithms are explicit Euler."""
    path = write_system(tmp_path, "osc.toml", f"""
        connections = ["a.y -> b.u", "b.y -> a.u"]
        [experiment]
        stop = 2.0
        step = 0.05
        [components.a]
        fmu = "{fmus['ftcfix_integrator']}"
        parameters = {{ x0 = 1.0 }}
        [components.b]
        fmu = "{fmus['ftcfix_integrator']}"
        parameters = {{ k = -1.0 }}
        """)
    h, n = 0.05, 40
    ja = run(load_system(path), algorithm="jacobi")
    gs = run(load_system(path), algorithm="gauss-seidel")
    mj = np.array([[1, h], [-h, 1]])
    xj = [np.array([1.0, 0.0])]
    for _ in range(n):
        xj.append(mj @ xj[-1])
    np.testing.assert_allclose(np.c_[ja["a.y"], ja["b.y"]], xj, rtol=0, atol=1e-13)
    np.testing.assert_allclose(np.c_[gs["a.y"], gs["b.y"]], xj, rtol=0, atol=1e-13)
    # explicit Euler: energy grows by exactly (1 + h^2) per step
    energy = ja["a.y"] ** 2 + ja["b.y"] ** 2
    np.testing.assert_allclose(energy, (1 + h * h) ** np.arange(n + 1), rtol=1e-13)


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_toy_closed_loop_native_plant(toy_system, algorithm):
    """Swap (a)+(b): native C plant with other variable names + plain state feedback."""
    m = Master(load_system(toy_system), algorithm=algorithm)
    assert [m.checked.components[i].name for i in m.order] == ["plant", "ctrl"]
    r = m.run()
    x = toy_expected(100, algorithm)
    np.testing.assert_allclose(r["plant.meas_0"], x[:, 0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(r["plant.meas_1"], x[:, 1], rtol=0, atol=1e-12)


def test_start_time_and_record_inputs(ramp_system):
    sysm = load_system(ramp_system).with_experiment(start=0.5, stop=1.5).with_record(
        ["int.u", "ramp.y", "int.y"])
    gs = run(sysm)
    ja = run(sysm, algorithm="jacobi")
    assert gs.dtype.names == ("time", "int.u", "ramp.y", "int.y")
    assert np.array_equal(gs["time"], 0.5 + np.arange(11) * 0.1)
    # input recorded = value held during the step that ended at t_k
    np.testing.assert_allclose(gs["int.u"], gs["ramp.y"], atol=1e-14)
    np.testing.assert_allclose(ja["int.u"][1:], ja["ramp.y"][:-1], atol=1e-14)
    assert ja["int.u"][0] == pytest.approx(0.5)    # initial propagation at t0


def test_with_parameters_override(ramp_system):
    base = load_system(ramp_system)
    r = run(base.with_parameters({"ramp": {"slope": 2.0}, "int": {"x0": 1.0}}))
    np.testing.assert_allclose(r["ramp.y"], 2 * r["time"], atol=1e-14)
    assert r["int.y"][0] == 1.0
    assert base.component("ramp").parameters == {}       # frozen: base unchanged


def test_csv_matches_array(ramp_system, tmp_path):
    r = run(load_system(ramp_system), out_dir=tmp_path / "out")
    back = read_csv(tmp_path / "out" / "results.csv")
    assert back.dtype.names == r.dtype.names
    for n in r.dtype.names:
        assert np.array_equal(back[n], r[n])


@pytest.mark.parametrize("mode,text", [(0, "gives up"), (1, "exploded")])
@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_failing_fmu_keeps_partial_results(tmp_path, fmus, mode, text, algorithm):
    path = write_system(tmp_path, "fail.toml", f"""
        connections = ["ramp.y -> bad.u"]
        [experiment]
        stop = 1.0
        step = {H}
        [components.ramp]
        fmu = "{fmus['ftcfix_ramp']}"
        [components.bad]
        fmu = "{fmus['ftcfix_failing']}"
        parameters = {{ mode = {mode}, fail_at = 0.5 }}
        """)
    with pytest.raises(SimulationError) as ei:
        run(load_system(path), algorithm=algorithm, out_dir=tmp_path / "out")
    e = ei.value
    assert e.component == "bad" and e.call == "fmi2DoStep"
    assert e.time == pytest.approx(0.5, abs=1e-12)
    assert any(text in m for m in e.messages), e.messages
    assert "t=0.5" in str(e) and "'bad'" in str(e)
    # rows t_0 .. t_50 = 0.5 completed; the step from 0.5 failed
    assert len(e.partial) == 51 and e.partial["time"][-1] == pytest.approx(0.5)
    np.testing.assert_allclose(e.partial["ramp.y"], e.partial["time"], atol=1e-14)
    on_disk = read_csv(tmp_path / "out" / "results.csv")
    assert len(on_disk) == 51
    assert np.array_equal(on_disk["bad.y"], e.partial["bad.y"])
