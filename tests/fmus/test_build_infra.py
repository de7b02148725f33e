"""Tests of the FMU build infrastructure (fmus/build.py, fmus/fmi_support.py) on a toy slave."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.fmi2 import FMU2Slave
from fmpy.validation import validate_fmu

from ftcfmu.fmus.build import (FmuBuildError, build_all, build_fmu, is_stale, read_build_info,
                        rewrite_imports)

TOY_DIR = Path(__file__).parent / "toy"
TOY_SCRIPT = TOY_DIR / "ftctoy_gain.py"
TOY_CORE = TOY_DIR / "ftctoy_core"
FMUTOOL = Path(sys.executable).parent / "fmutool"

sys.path.insert(0, str(TOY_DIR))  # the toy slave is importable directly, like fmus/ scripts
from ftctoy_gain import FtcToyGain  # noqa: E402

DT = 0.1
N = 20


def _build_toy(out_dir: Path, toy_dir: Path = TOY_DIR) -> Path:
    return build_fmu(toy_dir / "ftctoy_gain.py", out_dir, core_package=toy_dir / "ftctoy_core")


@pytest.fixture(scope="module")
def toy_fmu(tmp_path_factory) -> Path:
    return _build_toy(tmp_path_factory.mktemp("toy"))


def _u(k: int) -> np.ndarray:
    return np.array([np.sin(0.3 * k) + 0.1, 0.5 * np.cos(0.7 * k)])


def _reference(params: dict[str, float], n: int = N) -> tuple[np.ndarray, np.ndarray]:
    """Run the slave class directly in Python: (y after each step, n_steps)."""
    s = FtcToyGain(instance_name="ref")
    for name, value in params.items():
        s.set_real([next(v.value_reference for v in s.vars.values() if v.name == name)], [value])
    s.exit_initialization_mode()
    ys, ks = [], []
    for k in range(n):
        s.u[:] = _u(k)
        s.do_step(k * DT, DT)
        ys.append(s.y.copy())
        ks.append(s.n_steps)
    return np.array(ys), np.array(ks)


def _vrs(fmu: Path) -> dict[str, int]:
    return {v.name: v.valueReference for v in read_model_description(str(fmu)).modelVariables}


def _slave(fmu: Path, instance_name: str = "toy", start: dict[str, float] | None = None) -> FMU2Slave:
    md = read_model_description(str(fmu))
    s = FMU2Slave(guid=md.guid, unzipDirectory=_extract(fmu),
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName=instance_name)
    s.instantiate(loggingOn=True)
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    vr = _vrs(fmu)
    for name, value in (start or {}).items():
        s.setReal([vr[name]], [value])
    s.exitInitializationMode()
    return s


def _extract(fmu: Path) -> str:
    from fmpy import extract
    return extract(str(fmu))


def _run(s: FMU2Slave, vr: dict[str, int], k0: int, k1: int) -> np.ndarray:
    out = []
    for k in range(k0, k1):
        s.setReal([vr["u[1]"], vr["u[2]"]], list(_u(k)))
        s.doStep(currentCommunicationPoint=k * DT, communicationStepSize=DT)
        out.append(s.getReal([vr["y[1]"], vr["y[2]"]]) + [float(s.getInteger([vr["n_steps"]])[0])])
    return np.array(out)


# --------------------------------------------------------------------------- #
def test_rewrite_imports_forms():
    src = ("from components.uio import Bank\nfrom components import plant\n"
           "import components.util as cu\nimport components\n"
           "from ftcfmu.fmus.fmi_support import real\nfrom ftcfmu.fmus import fmi_support\n"
           "import ftcfmu.fmus.fmi_support as fs\nimport numpy as np\n")
    out = rewrite_imports(src, core_name="components", vendored="ftcfmu_core_x")
    assert out.splitlines() == [
        "from ftcfmu_core_x.uio import Bank", "from ftcfmu_core_x import plant",
        "import ftcfmu_core_x.util as cu", "import ftcfmu_core_x as components",
        "from ftcfmu_core_x.fmi_support import real", "from ftcfmu_core_x import fmi_support",
        "import ftcfmu_core_x.fmi_support as fs", "import numpy as np"]
    with pytest.raises(FmuBuildError, match=r"s\.py:2: import of 'orchestration"):
        rewrite_imports("import numpy\nfrom orchestration import cli\n", core_name="components",
                        vendored="v", filename="s.py")
    with pytest.raises(FmuBuildError, match="s.py:1"):
        rewrite_imports("import ftcfmu.fmus.fmi_support\n", core_name="components", vendored="v",
                        filename="s.py")


def test_fmu_validates_and_model_description(toy_fmu):
    assert validate_fmu(str(toy_fmu)) == []
    md = read_model_description(str(toy_fmu))
    v = {x.name: x for x in md.modelVariables}
    assert v["y[1]"].unit == "m/s" and v["K[2,1]"].unit == "1" and v["a"].unit == "1"
    assert {u.name for u in md.unitDefinitions} == {"1", "m/s"}
    mps = next(u for u in md.unitDefinitions if u.name == "m/s").baseUnit
    assert (mps.m, mps.s) == (1, -1)
    deps = {o.variable.name: [d.name for d in o.dependencies] for o in md.outputs}
    assert deps["y[1]"] == [] and deps["n_steps"] == [] and deps["e"] == ["u[1]", "u[2]"]
    assert {u.variable.name for u in md.initialUnknowns} == {
        "y[1]", "y[2]", "e", "n_steps", "saturated"}
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate
    info = read_build_info(toy_fmu)
    assert info["source_hash"] in md.generationTool
    assert info["vendored_package"].startswith("ftcfmu_core_")
    assert info["module"].startswith("ftctoy_gain_")
    with zipfile.ZipFile(toy_fmu) as z:
        names = set(z.namelist())
    assert f"resources/{info['vendored_package']}/dynamics.py" in names
    assert f"resources/{info['vendored_package']}/fmi_support.py" in names
    assert f"resources/{info['module']}.py" in names
    assert f"binaries/linux64/{md.coSimulation.modelIdentifier}.so" in names


def test_fmutool_check(toy_fmu):
    proc = subprocess.run([str(FMUTOOL), "-input", str(toy_fmu), "-check"],
                          capture_output=True, text=True, timeout=120)
    text = proc.stdout + proc.stderr
    assert proc.returncode == 0, text
    assert "No semantic error" in text, text
    assert not [ln for ln in text.splitlines() if "ERROR" in ln.upper().split("|")[0]], text


def test_simulate_matches_slave_logic(toy_fmu):
    params = {"a": 0.8, "K[2,1]": 0.3}
    t = np.arange(N + 1) * DT
    u = np.array([_u(k) for k in range(N + 1)])
    sig = np.array(list(zip(t, u[:, 0], u[:, 1])),
                   dtype=[("time", float), ("u[1]", float), ("u[2]", float)])
    res = simulate_fmu(str(toy_fmu), stop_time=N * DT, step_size=DT, output_interval=DT,
                       input=sig, start_values=params, output=["y[1]", "y[2]", "n_steps"])
    y_ref, k_ref = _reference(params)
    np.testing.assert_allclose(np.c_[res["y[1]"][1:], res["y[2]"][1:]], y_ref, rtol=0,
                               atol=1e-12)
    np.testing.assert_array_equal(res["n_steps"][1:], k_ref)


def test_fmu_state_roundtrip_bit_identical(toy_fmu):
    vr = _vrs(toy_fmu)
    s = _slave(toy_fmu, start={"a": 0.95})
    try:
        _run(s, vr, 0, 7)
        state = s.getFMUstate()
        first = _run(s, vr, 7, 15)
        s.setFMUstate(state)
        again = _run(s, vr, 7, 15)
        assert np.array_equal(first, again)
        # serialize / deserialize into a fresh state object
        blob = s.serializeFMUstate(state)
        s.freeFMUstate(state)
        _run(s, vr, 15, 18)
        state2 = s.deSerializeFMUstate(blob)
        s.setFMUstate(state2)
        assert np.array_equal(_run(s, vr, 7, 15), first)
        s.freeFMUstate(state2)
        s.terminate()
    finally:
        s.freeInstance()


_BAD_PARAM = r"""
import json, sys, fmpy
msgs = []
def logger(env, name, status, category, message):
    msgs.append([status, message.decode()])
err = None
try:
    fmpy.simulate_fmu(sys.argv[1], stop_time=0.3, output_interval=0.1,
                      start_values={"a": 2.0}, debug_logging=True, logger=logger)
except Exception as exc:
    err = str(exc)
print(json.dumps({"error": err, "messages": msgs}))
"""


def test_bad_parameter_fails_with_logged_condition(toy_fmu):
    # own process: pythonfmu reports Python exceptions as fmi2Fatal, after which
    # further FMU use in the same process is unsafe
    proc = subprocess.run([sys.executable, "-c", _BAD_PARAM, str(toy_fmu)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["error"] and "fmi2ExitInitializationMode" in out["error"]
    errors = [m for st, m in out["messages"] if st == 3]
    assert any("parameter a must satisfy |a| < 1 (got a=2.0)" in m for m in errors), out


def test_two_versions_side_by_side(toy_fmu, tmp_path):
    v2_dir = tmp_path / "toy_v2"
    shutil.copytree(TOY_DIR, v2_dir, ignore=shutil.ignore_patterns("__pycache__"))
    util = v2_dir / "ftctoy_core" / "util.py"
    util.write_text(util.read_text().replace("SCALE = 1.0", "SCALE = 2.0"))
    fmu2 = _build_toy(tmp_path / "out", v2_dir)
    i1, i2 = read_build_info(toy_fmu), read_build_info(fmu2)
    assert i1["vendored_package"] != i2["vendored_package"] and i1["module"] != i2["module"]

    vr = _vrs(toy_fmu)
    s1, s2 = _slave(toy_fmu, "v1"), _slave(fmu2, "v2")
    try:
        r1, r2 = _run(s1, vr, 0, 5), _run(s2, vr, 0, 5)
        assert s1.getReal([vr["scale"]]) == [1.0] and s2.getReal([vr["scale"]]) == [2.0]
        # x+ = a x + dt SCALE K u is linear in SCALE: version 2 is exactly twice version 1
        np.testing.assert_allclose(r2[:, :2], 2.0 * r1[:, :2], rtol=1e-14, atol=0)
        y_ref, _ = _reference({}, 5)
        np.testing.assert_allclose(r1[:, :2], y_ref, rtol=0, atol=1e-12)
        # the vendored code was imported from the extracted FMUs' resources/, not the repo
        for info in (i1, i2):
            for mod in (info["vendored_package"], info["vendored_package"] + ".fmi_support",
                        info["module"]):
                f = Path(sys.modules[mod].__file__)
                assert "resources" in f.parts and TOY_DIR not in f.parents, (mod, f)
    finally:
        s1.freeInstance()
        s2.freeInstance()


def test_libcosim_runs_toy(toy_fmu):
    from libcosim_helpers import step_fmu_in_libcosim
    params = {"a": 0.8, "K[2,1]": 0.3}
    y_free, _ = _reference(params)
    # a flag threshold that the trajectory crosses both ways, so the Boolean output must toggle
    params["x_max"] = float(np.median(np.max(np.abs(y_free), axis=1)))
    u_funcs = {"u[1]": lambda t: _u(int(round(t / DT)))[0],
               "u[2]": lambda t: _u(int(round(t / DT)))[1]}
    rows = step_fmu_in_libcosim(toy_fmu, u_funcs, params, N * DT, DT,
                                ["y[1]", "y[2]", "n_steps", "saturated"])
    y_ref, k_ref = _reference(params)
    np.testing.assert_allclose(rows[:, 0], np.arange(1, N + 1) * DT, rtol=0, atol=1e-12)
    np.testing.assert_allclose(rows[:, 1:3], y_ref, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(rows[:, 3], k_ref)
    flag = np.max(np.abs(y_ref), axis=1) > params["x_max"]   # the flag's definition, from y = x
    assert flag.any() and not flag.all()
    np.testing.assert_array_equal(rows[:, 4], flag.astype(float))


def test_unexpected_exception_is_logged():
    from ftcfmu.fmus.fmi_support import FtcSlave

    class Broken(FtcSlave):
        def do_step(self, current_time, step_size):
            raise ZeroDivisionError("boom")

    b = Broken(instance_name="b")
    with pytest.raises(ZeroDivisionError):
        b.do_step(0.0, 0.1)
    assert [(m.status, m.msg) for m in b.log_queue] == [
        (3, "b: do_step raised ZeroDivisionError: boom")]
    # the wrapper's step calls the slave's own do_step: the same single message, outputs stale
    b.log_queue.clear()
    b._flags[0] = 0
    with pytest.raises(ZeroDivisionError):
        b._ftcfmu_step(0.0, 0.1)
    assert [(m.status, m.msg) for m in b.log_queue] == [
        (3, "b: do_step raised ZeroDivisionError: boom")]
    assert b._flags[0] == FtcSlave.STALE_ALL


def test_step_protocols_leave_the_stale_flag_as_the_wrapper_reads_it():
    """pythonfmu's protocol (do_step, then get_real) sees every output stale after a step, so the
    read refreshes; the wrapper's _ftcfmu_step refreshes at once (fresh) or, on a refused step,
    leaves them stale."""
    from ftcfmu.fmus.fmi_support import FtcSlave

    class Counter(FtcSlave):
        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            self.refreshes = 0

        def refresh_outputs(self):
            self.refreshes += 1

        def do_step(self, current_time, step_size):
            return step_size > 0

    c = Counter(instance_name="c")
    c._flags[0] = 0
    assert c.do_step(0.0, 0.1) and c._flags[0] == FtcSlave.STALE_ALL and c.refreshes == 0
    assert c._ftcfmu_step(0.0, 0.1) and c._flags[0] == 0 and c.refreshes == 1
    assert not c._ftcfmu_step(0.0, -0.1) and c._flags[0] == FtcSlave.STALE_ALL and c.refreshes == 1


def test_wrapper_step_refreshes_with_the_latest_override():
    """_ftcfmu_step refreshes with refresh_after_step where a class overrides it at least as late as
    refresh_outputs: a subclass that overrides only refresh_outputs is refreshed by its own method."""
    from ftcfmu.fmus.fmi_support import FtcSlave

    class Held(FtcSlave):
        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            self.calls = []

        def refresh_outputs(self):
            self.calls.append("outputs")

        def refresh_after_step(self):
            self.calls.append("after_step")

        def do_step(self, current_time, step_size):
            return True

    class Same(Held):
        pass

    class Own(Held):
        def refresh_outputs(self):
            self.calls.append("own outputs")

    for cls, expected in ((Held, "after_step"), (Same, "after_step"), (Own, "own outputs")):
        c = cls(instance_name="c")
        assert c._ftcfmu_step(0.0, 0.1) and c.calls == [expected], cls.__name__


def test_is_stale_and_build_all(tmp_path):
    toy = tmp_path / "toy"
    shutil.copytree(TOY_DIR, toy, ignore=shutil.ignore_patterns("__pycache__"))
    kw = dict(scripts=[str(toy / "ftctoy_gain.py")], core_package=toy / "ftctoy_core")
    out = tmp_path / "out"
    assert is_stale(out, **kw)  # nothing built yet
    _build_toy(out, toy)
    assert not is_stale(out, **kw)
    util = toy / "ftctoy_core" / "util.py"
    later = util.stat().st_mtime + 100
    os.utime(util, (later, later))  # touched, content unchanged: still up to date
    assert not is_stale(out, **kw)
    util.write_text(util.read_text() + "\n# changed\n")
    assert is_stale(out, **kw)
    with pytest.raises(FmuBuildError, match="missing FMU slave script.*nope_missing.py"):
        build_all(tmp_path, scripts=["nope_missing.py"])


# --------------------------------------------------------------------------- #
# the Linux binary: ftcfmu's wrapper, or pythonfmu's stock one
# --------------------------------------------------------------------------- #
def _linux_binary(fmu: Path) -> bytes:
    with zipfile.ZipFile(fmu) as z:
        ident = read_model_description(str(fmu)).coSimulation.modelIdentifier
        return z.read(f"binaries/linux64/{ident}.so")


def _stock_binary() -> bytes:
    import pythonfmu
    return (Path(pythonfmu.__file__).parent / "resources" / "binaries" / "linux64"
            / "libpythonfmu-export.so").read_bytes()


def test_wrapper_replaces_stock_binary_and_records_python(toy_fmu):
    from ftcfmu.fmus.build import compile_wrapper
    lib, _ = compile_wrapper()
    assert lib is not None  # this machine has cc (Debian gcc)
    assert _linux_binary(toy_fmu) == lib.read_bytes() != _stock_binary()
    with zipfile.ZipFile(toy_fmu) as z:
        rec = dict(ln.split("=", 1) for ln in z.read("resources/ftcfmu_python.txt").decode().splitlines())
    # the building interpreter's own shared libpython and site-packages
    assert Path(rec["libpython"]).is_file() and Path(rec["libpython"]).name.startswith("libpython3")
    assert str(Path(np.__file__).parents[1]) in rec["sitepackages"].split(os.pathsep)
    assert read_build_info(toy_fmu)["wrapper"].startswith("ftcfmu wrapper ")


@pytest.mark.parametrize("env", [{"FTCFMU_WRAPPER": "stock"}, {"CC": "/nonexistent/cc"}])
def test_stock_binary_when_requested_or_no_compiler(tmp_path, monkeypatch, env):
    for k, v in env.items():
        monkeypatch.setenv(k, v)
    fmu = _build_toy(tmp_path)
    assert _linux_binary(fmu) == _stock_binary()
    info = read_build_info(fmu)
    assert info["wrapper"].startswith("pythonfmu: ")
    assert ("FTCFMU_WRAPPER=stock" if "FTCFMU_WRAPPER" in env else "/nonexistent/cc") in info["wrapper"]
    with zipfile.ZipFile(fmu) as z:
        assert "resources/ftcfmu_python.txt" not in z.namelist()
    assert validate_fmu(str(fmu)) == []
    # not run here: the stock wrapper's unload hook is the exit-crash of issue 16


def test_edit_of_shared_wrapper_header_recompiles_both_wrappers(tmp_path, monkeypatch):
    """The wrappers include ftcfmu_python.h/ftcfmu_slave.h: an edit there is a new cache key for both."""
    from ftcfmu.fmus import build
    src = tmp_path / "wrapper"
    shutil.copytree(Path(build.WRAPPER_SOURCE).parent, src)
    monkeypatch.setenv("FTCFMU_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(build, "WRAPPER_SHARED", tuple(src / p.name for p in build.WRAPPER_SHARED))
    sources = (src / build.WRAPPER_SOURCE.name, src / build.WRAPPER3_SOURCE.name)
    before = [build.compile_wrapper(source=s)[0] for s in sources]
    for header in build.WRAPPER_SHARED:
        with open(src / header.name, "a") as f:
            f.write("\n/* edited */\n")
        after = [build.compile_wrapper(source=s)[0] for s in sources]
        assert all(a is not None and a.is_file() for a in after)
        assert all(a != b for a, b in zip(after, before)), header.name
        before = after
