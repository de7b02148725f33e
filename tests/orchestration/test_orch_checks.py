"""Pre-run checks: each error names file, component and variable."""
from __future__ import annotations

import warnings

import pytest

from ftcfmu.orchestration.master import Master
from ftcfmu.orchestration.system import SystemFileError, SystemFileWarning, load_system

from conftest import write_system


def make(tmp_path, fmus, connections, params_a="", fmu_b="ftcfix_integrator", extra=""):
    conns = ", ".join(f'"{c}"' for c in connections)
    return write_system(tmp_path, "sys.toml", f"""
        connections = [{conns}]
        {extra}
        [experiment]
        stop = 1.0
        step = 0.1
        [components.a]
        fmu = "{fmus['ftcfix_ramp']}"
        parameters = {{ {params_a} }}
        [components.b]
        fmu = "{fmus[fmu_b]}"
        """)


def check_error(path, *fragments):
    with pytest.raises(SystemFileError) as ei:
        Master(load_system(path))
    msg = str(ei.value)
    assert str(path.name) in msg
    for f in fragments:
        assert f in msg, msg
    return ei.value


def test_unknown_fmu_file(tmp_path, fmus):
    p = write_system(tmp_path, "sys.toml", """
        [experiment]
        stop = 1.0
        step = 0.1
        [components.plant]
        fmu = "missing.fmu"
        """)
    e = check_error(p, "plant", "FMU file not found", "missing.fmu")
    assert e.component == "plant"


def test_unknown_variable(tmp_path, fmus):
    check_error(make(tmp_path, fmus, ["a.y -> b.nope"]), "b.nope", "unknown variable")
    check_error(make(tmp_path, fmus, ["a.yy -> b.u"]), "a.yy", "unknown variable")


def test_unknown_component(tmp_path, fmus):
    check_error(make(tmp_path, fmus, ["c.y -> b.u"]), ": c:", "unknown component")


def test_causality(tmp_path, fmus):
    check_error(make(tmp_path, fmus, ["b.u -> a.y"]), "b.u", "must start at an output", "input")
    check_error(make(tmp_path, fmus, ["a.y -> b.y"]), "b.y", "must end at an input", "output")
    check_error(make(tmp_path, fmus, ["a.slope -> b.u"]), "a.slope", "must start at an output")


def test_type_mismatch(tmp_path, fmus):
    check_error(make(tmp_path, fmus, ["a.y -> b.enable"]), "b.enable", "type mismatch", "Real", "Boolean")


def test_input_connected_twice(tmp_path, fmus):
    p = write_system(tmp_path, "sys.toml", f"""
        connections = ["a.y -> c.u", "b.y -> c.u"]
        [experiment]
        stop = 1.0
        step = 0.1
        [components.a]
        fmu = "{fmus['ftcfix_ramp']}"
        [components.b]
        fmu = "{fmus['ftcfix_ramp']}"
        [components.c]
        fmu = "{fmus['ftcfix_integrator']}"
        """)
    check_error(p, "c.u", "connected twice", "a.y", "b.y")


def test_unknown_parameter_and_non_parameter(tmp_path, fmus):
    check_error(make(tmp_path, fmus, ["a.y -> b.u"], "nope = 1.0"), "a.nope", "unknown parameter")
    check_error(make(tmp_path, fmus, ["a.y -> b.u"], "y = 1.0"), "a.y", "not a parameter",
                "causality=output")
    check_error(make(tmp_path, fmus, ["a.y -> b.u"], 'slope = "fast"'), "a.slope", "does not fit", "Real")


def test_unit_mismatch_warns(tmp_path, fmus):
    # meas_0 [m] -> act_cmd_0 [N, through declaredType Force]
    p = write_system(tmp_path, "sys.toml", f"""
        connections = ["p1.meas_0 -> p2.act_cmd_0", "p2.meas_0 -> p1.act_cmd_0"]
        [experiment]
        stop = 0.1
        step = 0.1
        [components.p1]
        fmu = "{fmus['ftcfix_cplant']}"
        [components.p2]
        fmu = "{fmus['ftcfix_cplant']}"
        """)
    with pytest.warns(SystemFileWarning, match=r"unit mismatch.*'p1.meas_0 -> p2.act_cmd_0': unit 'm' -> 'N'"):
        m = Master(load_system(p))
    m.run()   # a warning only: the system still runs


def test_unconnected_inputs_one_warning(tmp_path, fmus):
    p = make(tmp_path, fmus, [])
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        Master(load_system(p))
    msgs = [str(x.message) for x in w if issubclass(x.category, SystemFileWarning)]
    assert len(msgs) == 1
    assert "2 unconnected input(s)" in msgs[0] and "b.u" in msgs[0] and "b.enable" in msgs[0]


def test_experiment_errors(tmp_path, fmus):
    p = write_system(tmp_path, "bad.toml", f"""
        [experiment]
        stop = 1.0
        step = 0.3
        [components.a]
        fmu = "{fmus['ftcfix_ramp']}"
        """)
    check_error(p, "is not an integer")
    p = write_system(tmp_path, "bad2.toml", """
        [experiment]
        stop = 1.0
        step = 0.1
        algorithm = "euler"
        [components.a]
        fmu = "x.fmu"
        """)
    with pytest.raises(SystemFileError, match="bad2.toml: experiment.algorithm = 'euler'"):
        load_system(p)
    p = tmp_path / "bad3.toml"
    p.write_text("[experiment\n")
    with pytest.raises(SystemFileError, match="bad3.toml: invalid TOML"):
        load_system(p)
    with pytest.raises(SystemFileError, match="not of the form"):
        load_system(make(tmp_path, fmus, ["a.y b.u"]))


def test_record_unknown_variable(tmp_path, fmus):
    p = make(tmp_path, fmus, ["a.y -> b.u"], extra='record = ["b.zz"]')
    check_error(p, "b.zz", "unknown variable")
