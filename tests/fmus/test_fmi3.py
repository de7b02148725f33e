"""FMI 3.0 variants of the three FMUs (``build_all(fmi_version="3")``) and the master's FMI 3.0 path.

Independent facts: the FMI 2.0 FMUs built from the same scripts (their modelDescription as
parsed by fmpy, their results under our master), fmpy's own validation of FMI 3.0, and
fmpy's FMU3Slave driven directly (no master) for the state round trip.
"""
from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from ftcfmu.orchestration.checks import check_system
from ftcfmu.orchestration.master import Master, SimulationError, run
from ftcfmu.orchestration.scenario import Scenario, scenario_system
from ftcfmu.orchestration.ssp import export_ssp
from ftcfmu.orchestration.system import System, SystemFileError

ROOT = Path(__file__).resolve().parents[2]
FTCFMU = [sys.executable, "-m", "ftcfmu.orchestration.cli"]
FIXTURES = ROOT / "tests" / "fixtures"
TOL = 1e-12  # the bound for FMI 3.0 against FMI 2.0 (observed: bit-identical)


def _cli(*args, cwd):
    return subprocess.run(FTCFMU + list(args), cwd=cwd, capture_output=True, text=True, timeout=1800,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})


def _max_diff(a: np.ndarray, b: np.ndarray) -> float:
    assert a.dtype.names == b.dtype.names and len(a) == len(b)
    return max(float(np.max(np.abs(a[n] - b[n]))) for n in a.dtype.names)


# --------------------------------------------------------------------------- the built FMUs
@pytest.mark.parametrize("model", ["VtolPlant", "UioBank", "PimController"])
def test_fmi3_fmu_is_valid_and_declares_what_the_fmi2_fmu_declares(built_fmus, built_fmus3, model):
    fmu3 = built_fmus3[model]
    assert validate_fmu(str(fmu3)) == []
    md2, md3 = read_model_description(str(built_fmus[model])), read_model_description(str(fmu3))
    assert (md2.fmiVersion, md3.fmiVersion) == ("2.0", "3.0")
    assert md3.coSimulation is not None and md3.modelExchange is None
    with zipfile.ZipFile(fmu3) as z:
        assert f"binaries/x86_64-linux/{model}.so" in z.namelist()
    (time_var,) = [v for v in md3.modelVariables if v.causality == "independent"]
    assert (time_var.name, time_var.type) == ("time", "Float64")
    # every FMI 2.0 variable, same name, causality, variability, unit, start; Real <-> Float64
    kind = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean"}
    v3 = {v.name: v for v in md3.modelVariables if v.causality != "independent"}
    assert list(v3) == [v.name for v in md2.modelVariables]
    for v in md2.modelVariables:
        w = v3[v.name]
        assert (kind[v.type], v.causality, v.variability, v.unit) == (w.type, w.causality, w.variability, w.unit), v.name
        if v.type == "Real" and v.start is not None:  # FMI 3.0 start: 16 digits (pythonfmu3's format)
            assert float(w.start) == pytest.approx(float(v.start), rel=1e-15, abs=0), v.name
        else:
            assert str(w.start).lower() == str(v.start).lower(), v.name
    # direct feedthrough: same inputs per output (FMI 2.0 by index, FMI 3.0 by value reference)
    deps2 = {u.variable.name: None if u.dependencies is None else sorted(d.name for d in u.dependencies)
             for u in md2.outputs}
    deps3 = {u.variable.name: None if u.dependencies is None else sorted(d.name for d in u.dependencies)
             for u in md3.outputs}
    assert deps3 == deps2
    assert any(d == [] for d in deps2.values())  # the check is not vacuous: some outputs declare none


# --------------------------------------------------------------------------- the master
def test_case_study_fmi3_reproduces_fmi2(built_fmus, built_fmus3, tmp_path):
    """``ftcfmu run --fmi-version 3`` against ``ftcfmu run``: every CSV column and summary number to 1e-12."""
    dirs = {}
    for version, fmus in (("2", built_fmus), ("3", built_fmus3)):
        out = tmp_path / f"out{version}"
        p = _cli("run", "--fmi-version", version, "--out", str(out),
                 "--fmu-dir", str(next(iter(fmus.values())).parent), cwd=tmp_path)
        assert p.returncode == 0, p.stderr
        assert "building" not in p.stdout  # the session's FMUs were used, not rebuilt
        dirs[version] = out
    csvs = sorted(q.name for q in dirs["2"].glob("*.csv"))
    assert len(csvs) >= 5 and csvs == sorted(q.name for q in dirs["3"].glob("*.csv"))
    for name in csvs:
        with open(dirs["2"] / name) as f2, open(dirs["3"] / name) as f3:
            r2, r3 = list(csv.reader(f2)), list(csv.reader(f3))
        assert r2[0] == r3[0], name
        a, b = np.array(r2[1:], dtype=float), np.array(r3[1:], dtype=float)
        assert a.shape == b.shape and a.shape[0] == 7001, name
        assert float(np.max(np.abs(a - b))) <= TOL, name

    def numbers(x, path=""):
        if isinstance(x, dict):
            for k, v in x.items():
                yield from numbers(v, f"{path}.{k}")
        elif isinstance(x, list):
            for i, v in enumerate(x):
                yield from numbers(v, f"{path}[{i}]")
        elif isinstance(x, (int, float)) and not isinstance(x, bool):
            yield path, float(x)

    s2 = dict(numbers(json.loads((dirs["2"] / "summary.json").read_text())))
    s3 = dict(numbers(json.loads((dirs["3"] / "summary.json").read_text())))
    assert s2.keys() == s3.keys() and len(s2) > 10
    for k in s2:
        assert abs(s2[k] - s3[k]) <= TOL * max(1.0, abs(s2[k])), k


@pytest.mark.parametrize("fmi3_parts", [("plant",), ("uio", "ctrl")])
@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_mixed_fmi2_fmi3_system_equals_the_fmi2_system(built_fmus, built_fmus3, fmi3_parts, algorithm):
    sc = Scenario(stop=3.0)
    names = {"plant": "VtolPlant", "uio": "UioBank", "ctrl": "PimController"}
    base = scenario_system(sc, "accommodated", next(iter(built_fmus.values())).parent, threshold=1e-6)
    mixed = base
    for part in fmi3_parts:
        mixed = mixed.with_component(part, fmu=built_fmus3[names[part]])
    versions = {c.name: read_model_description(str(c.fmu)).fmiVersion for c in mixed.components}
    assert sorted(versions.values()) == sorted(["3.0"] * len(fmi3_parts) + ["2.0"] * (3 - len(fmi3_parts)))
    ref, res = run(base, algorithm=algorithm), run(mixed, algorithm=algorithm)
    assert len(res) == 3001 and _max_diff(ref, res) <= TOL
    assert float(np.max(np.abs(res["uio.gamma_hat[2]"]))) > 0.5  # the fault was estimated: not a trivial run


def test_export_ssp_of_fmi3_and_mixed_systems_runs_the_same(built_fmus, built_fmus3, tmp_path):
    sc = Scenario(stop=1.0)
    fmi2 = scenario_system(sc, "accommodated", next(iter(built_fmus.values())).parent, threshold=1e-6)
    ref = run(fmi2)
    fmi3 = scenario_system(sc, "accommodated", next(iter(built_fmus3.values())).parent, threshold=1e-6)
    mixed = fmi2.with_component("plant", fmu=built_fmus3["VtolPlant"])
    for label, system in (("fmi3", fmi3), ("mixed", mixed)):
        ssp = export_ssp(system, tmp_path / f"{label}.ssp")
        with zipfile.ZipFile(ssp) as z:
            inside = [n for n in z.namelist() if n.endswith(".fmu")]
            versions = sorted(read_model_description(z.open(n)).fmiVersion for n in inside)
        assert versions == (["3.0"] * 3 if label == "fmi3" else ["2.0", "2.0", "3.0"])
        assert _max_diff(ref, run(System.load(ssp))) <= TOL, label


def test_fmi3_fmu_state_round_trip_is_bit_identical(built_fmus3, tmp_path):
    """fmi3Get/SetFMUState and fmi3(De)SerializeFMUState under fmpy's FMU3Slave directly (no master)."""
    from fmpy.fmi3 import FMU3Slave

    fmu = built_fmus3["VtolPlant"]
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    out = [vr[f"y[{i}]"] for i in range(1, 5)] + [vr[f"x[{i}]"] for i in range(1, 5)]
    unzip = fmpy.extract(str(fmu), str(tmp_path / "unzipped"))
    s = FMU3Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier="VtolPlant", instanceName="p")
    s.instantiate()
    try:
        s.setFloat64([vr["noise_std[1]"], vr["noise_std[3]"]], [1e-2, 1e-3])  # the rng is part of the state
        s.enterInitializationMode(startTime=0.0)
        s.exitInitializationMode()
        h = 1e-3

        def steps(k0, n):
            rows = []
            for k in range(k0, k0 + n):
                s.setFloat64([vr["u[1]"], vr["u[2]"]], [np.sin(k * h), 0.3])
                s.doStep(currentCommunicationPoint=k * h, communicationStepSize=h)
                rows.append(s.getFloat64(out))
            return np.array(rows)

        steps(0, 2100)  # past the fault onset (2 s)
        state = s.getFMUState()
        blob = s.serializeFMUState(state)
        first = steps(2100, 300)
        s.setFMUState(state)
        again = steps(2100, 300)
        s.setFMUState(s.deserializeFMUState(blob))
        third = steps(2100, 300)
        assert np.array_equal(first, again) and np.array_equal(first, third)
        assert float(np.ptp(first[:, 0])) > 0  # the outputs move
        s.freeFMUState(state)
    finally:
        s.terminate()
        s.freeInstance()


def test_fmi3_bad_parameter_fails_with_the_variable_named(built_fmus3):
    sc = Scenario(stop=0.1)
    system = scenario_system(sc, "faulty", next(iter(built_fmus3.values())).parent, threshold=1e-6)
    system = system.with_parameters({"plant": {"fault_gamma[2]": 1.5}})
    with pytest.raises(SimulationError) as e:
        run(system)
    assert e.value.component == "plant"
    assert any("fault_gamma[2]" in m for m in e.value.messages), e.value.messages


# --------------------------------------------------------------------------- unsupported FMUs
def _rewrite(src: Path, dest: Path, *, md=None, drop=(), add=None) -> Path:
    """Copy of ``src`` with its modelDescription changed by ``md(text)``, entries dropped or added."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dest, "w") as zout:
        for i in zin.infolist():
            if any(i.filename.startswith(d) for d in drop):
                continue
            data = zin.read(i.filename)
            if i.filename == "modelDescription.xml" and md is not None:
                data = md(data.decode()).encode()
            zout.writestr(i.filename, data)
        for name, data in (add or {}).items():
            zout.writestr(name, data)
    return dest


def _check_with_plant(built_fmus, fmu: Path) -> str:
    system = scenario_system(Scenario(stop=0.1), "faulty", next(iter(built_fmus.values())).parent,
                             threshold=1e-6).with_component("plant", fmu=fmu)
    with pytest.raises(SystemFileError) as e:
        check_system(system)
    return str(e.value)


def test_unsupported_fmi_version_is_named(built_fmus, tmp_path):
    bad = _rewrite(built_fmus["VtolPlant"], tmp_path / "v1.fmu",
                   md=lambda t: t.replace('fmiVersion="2.0"', 'fmiVersion="1.0"'))
    msg = _check_with_plant(built_fmus, bad)
    assert 'fmiVersion="1.0"' in msg and "FMI 1.0" in msg and "plant" in msg


def test_model_exchange_only_fmu_is_named(built_fmus, built_fmus3, tmp_path):
    bad = _rewrite(built_fmus3["VtolPlant"], tmp_path / "me.fmu",
                   md=lambda t: t.replace("<CoSimulation", "<ModelExchange"))
    assert read_model_description(str(bad)).coSimulation is None
    msg = _check_with_plant(built_fmus, bad)
    assert "FMI 3.0 model-exchange FMU only" in msg


@pytest.mark.parametrize("version", ["2", "3"])
def test_missing_platform_binary_is_named(built_fmus, built_fmus3, tmp_path, version):
    src = (built_fmus if version == "2" else built_fmus3)["VtolPlant"]
    platform = fmpy.platform if version == "2" else fmpy.platform_tuple
    bad = _rewrite(src, tmp_path / "nobin.fmu", drop=(f"binaries/{platform}/",))
    msg = _check_with_plant(built_fmus, bad)
    assert f"no binary for this platform (binaries/{platform}/VtolPlant.so missing; binaries for: " in msg
    assert ("win64" if version == "2" else "x86_64-windows") in msg


def test_pythonfmu_fmu_needing_a_missing_package_is_named_by_package(tmp_path, built_fmus):
    """A pythonfmu FMU built elsewhere with ``resources/requirements.txt`` (pythonfmu's project file)."""
    req = tmp_path / "requirements.txt"
    req.write_text("# from another project\nnumpy>=1.20\nftcfmu-no-such-package==1.0  # needed at runtime\n"
                   "scipy\n")
    dest = tmp_path / "built"
    subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f", str(FIXTURES / "ftcfix_ramp.py"),
                    "-d", str(dest), str(req)], check=True, capture_output=True, text=True)
    fmu = dest / "ftcfix_ramp.fmu"
    with zipfile.ZipFile(fmu) as z:
        assert "resources/requirements.txt" in z.namelist()
    system = System.from_dict({"components": {"ramp": {"fmu": str(fmu)}},
                               "experiment": {"start": 0.0, "stop": 0.1, "step": 0.01}})
    with pytest.raises(SystemFileError) as e:
        check_system(system)
    msg = str(e.value)
    assert "ftcfmu-no-such-package" in msg and "requirements.txt" in msg
    assert "numpy" not in msg and "scipy" not in msg  # installed ones are not listed
    # without the missing package the same FMU passes the checks
    ok = _rewrite(fmu, tmp_path / "ok.fmu", drop=("resources/requirements.txt",),
                  add={"resources/requirements.txt": "numpy>=1.20\nscipy\n"})
    check_system(system.with_component("ramp", fmu=ok))


def test_cli_build_fmi_version_3(tmp_path):
    p = _cli("build", "--fmi-version", "3", "--out", str(tmp_path / "b"), cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    for name in ("VtolPlant", "UioBank", "PimController"):
        assert read_model_description(str(tmp_path / "b" / f"{name}.fmu")).fmiVersion == "3.0"
    p = _cli("run", "--system", str(tmp_path / "none.toml"), "--fmi-version", "3", cwd=tmp_path)
    assert p.returncode == 2 and "--fmi-version" in p.stderr and "Traceback" not in p.stderr


def test_fmi3_step_failure_names_the_fmi3_call(built_fmus, built_fmus3):
    """A failed step of an FMI 3.0 instance is reported as its own call, fmi3DoStep (not fmi2DoStep).

    The real fmi3DoStep runs; a call hook turns its status into fmi3Error (3) from t = 0.5 on.
    """
    base = scenario_system(Scenario(stop=1.0), "accommodated", next(iter(built_fmus.values())).parent,
                           threshold=1e-6)
    mixed = base.with_component("plant", fmu=built_fmus3["VtolPlant"])

    def hook(name, fn):
        if name != "fmi3DoStep":
            return fn
        return lambda c, t, h, nsp: fn(c, t, h, nsp) or (3 if t >= 0.5 else 0)

    with pytest.raises(SimulationError) as ei:
        Master(mixed).run(hook=hook)
    assert ei.value.component == "plant" and ei.value.call == "fmi3DoStep"
    assert ei.value.time == pytest.approx(0.5, abs=1e-12)


@pytest.mark.parametrize("name, feedthrough", [("VtolPlant", None), ("PimController", "u[1]")])
def test_fmi3_hot_path_python_calls(built_fmus3, tmp_path, name, feedthrough):
    """The FMI 3.0 wrapper's I/O buffer (ftcfmu_io.h, as in FMI 2.0): the Python functions entered
    from C (``sys.setprofile``) are none for fmi3SetFloat64 of inputs or fmi3GetFloat64 of fresh
    outputs, one ``_ftcfmu_step`` per fmi3DoStep, one refresh for a feedthrough output read after an
    input was set; a batch with ``time`` (not in the buffer) goes through the slave's get_float64."""
    from fmpy.fmi3 import FMU3Slave

    fmu = built_fmus3[name]
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    ins = [v.name for v in md.modelVariables if v.causality == "input"]
    outs = [v.name for v in md.modelVariables if v.causality == "output" and v.type == "Float64"]
    entered: list[str] = []

    def prof(frame, event, arg):
        inside = lambda code: f"{os.sep}resources{os.sep}" in code.co_filename  # noqa: E731
        if event == "call" and inside(frame.f_code) and (frame.f_back is None or not inside(frame.f_back.f_code)):
            entered.append(frame.f_code.co_name)

    def during(fn, *args):
        entered.clear()
        sys.setprofile(prof)
        try:
            value = fn(*args)
        finally:
            sys.setprofile(None)
        return list(entered), value

    unzip = fmpy.extract(str(fmu), str(tmp_path / "unzipped"))
    s = FMU3Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=name, instanceName=name)
    s.instantiate()
    try:
        s.enterInitializationMode(startTime=0.0)
        s.exitInitializationMode()
        get = lambda names: s.getFloat64([vr[n] for n in names])  # noqa: E731
        put = lambda k: s.setFloat64([vr[n] for n in ins], [0.01 * (i + k) for i in range(len(ins))])  # noqa: E731
        get(outs)
        for k in range(3):
            assert during(put, k)[0] == []
            if feedthrough is not None:
                assert during(get, [feedthrough])[0] == ["_ftcfmu_refresh"]
            assert during(s.doStep, k * 1e-3, 1e-3)[0] == ["_ftcfmu_step"]
            assert during(get, outs + ins)[0] == []
        calls, values = during(get, ["time"] + outs[:1])
        assert calls == ["get_float64"] and values[0] == pytest.approx(3e-3)  # time advanced by the steps
    finally:
        s.terminate()
        s.freeInstance()
