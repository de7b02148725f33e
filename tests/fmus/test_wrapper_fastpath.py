"""ftcfmu's wrapper hot path: inputs and outputs through the I/O buffer in C, one Python call per step.

Two facts are checked:

* the values are those of pythonfmu's stock binary, which calls the slave's
  ``set_real``/``do_step``/``get_real`` for every FMI call: the same FMUs built with
  ``FTCFMU_WRAPPER=stock`` and driven by the same access patterns
  (``wrapper_driver.py``: stale reads, mixed batches, FMU state save and restore)
  read the same values, bit for bit;
* the Python calls that actually happen (``sys.setprofile``): none for
  ``fmi2SetReal`` of inputs or ``fmi2GetReal`` of outputs that are fresh, one
  (``_ftcfmu_step``) per ``fmi2DoStep``, one refresh when a feedthrough output is
  read after an input changed, the slave's own ``get_real`` for a batch with a
  parameter.
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from ftcfmu.fmus.build import build_all, read_build_info

DRIVER = Path(__file__).with_name("wrapper_driver.py")


@pytest.fixture(scope="module")
def stock_fmus(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("stock_fmus")
    old = os.environ.get("FTCFMU_WRAPPER")
    os.environ["FTCFMU_WRAPPER"] = "stock"
    try:
        build_all(out)
    finally:
        if old is None:
            del os.environ["FTCFMU_WRAPPER"]
        else:
            os.environ["FTCFMU_WRAPPER"] = old
    return out


def _drive(fmu_dir: Path, out: Path) -> np.ndarray:
    # a child per binary: the stock one must not run in this process (exit crash, issue 16)
    subprocess.run([sys.executable, str(DRIVER), str(fmu_dir), str(out)], check=True, timeout=600,
                   capture_output=True)
    return np.load(out)


def test_values_equal_stock_binary(built_fmus, stock_fmus, tmp_path):
    ours_dir = next(iter(built_fmus.values())).parent
    assert read_build_info(ours_dir / "UioBank.fmu")["wrapper"].startswith("ftcfmu wrapper")
    assert read_build_info(stock_fmus / "UioBank.fmu")["wrapper"].startswith("pythonfmu: ")
    ours = _drive(ours_dir, tmp_path / "ours.npy")
    stock = _drive(stock_fmus, tmp_path / "stock.npy")
    assert ours.shape == stock.shape and ours.size > 30_000
    assert np.array_equal(ours, stock)  # bit-identical: same slave code, only the protocol differs
    assert np.isfinite(ours).all()


class _Calls:
    """Python functions of an FMU (code under some unpacked ``resources/``) entered from outside it (from C).

    The FMU's modules are imported once per process, possibly from another test's
    unpacked copy: any ``resources/`` folder counts.
    """

    names: list[str] = []

    @staticmethod
    def _inside(code) -> bool:
        return f"{os.sep}resources{os.sep}" in code.co_filename

    def __call__(self, frame, event, arg):
        if event == "call" and self._inside(frame.f_code):
            if frame.f_back is None or not self._inside(frame.f_back.f_code):
                self.names.append(frame.f_code.co_name)

    def during(self, fn, *args) -> list[str]:
        self.names = []
        sys.setprofile(self)
        try:
            fn(*args)
        finally:
            sys.setprofile(None)
        return self.names


@pytest.mark.parametrize("name, feedthrough", [("VtolPlant", None), ("UioBank", "x_hat[1]"),
                                               ("PimController", "u[1]")])
def test_python_calls_per_fmi_call(built_fmus, tmp_path, name, feedthrough):
    d = extract(str(built_fmus[name]), unzipdir=str(tmp_path / name))
    md = read_model_description(d)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    ins = [v.name for v in md.modelVariables if v.causality == "input"]
    outs = [v.name for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
    deps = {o.variable.name: o.dependencies for o in md.outputs}
    plain = [n for n in outs if deps[n] == []]  # no direct feedthrough
    param = next(v.name for v in md.modelVariables if v.causality == "parameter" and v.type == "Real")
    s = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName=name)
    s.instantiate(loggingOn=False)
    try:
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        s.exitInitializationMode()
        calls = _Calls()
        get = lambda names: s.getReal([vr[n] for n in names])  # noqa: E731
        put = lambda: s.setReal([vr[n] for n in ins], [0.01 * (i + 1) for i in range(len(ins))])  # noqa: E731
        assert len(calls.during(get, outs)) <= 1  # after initialisation: at most one refresh
        assert calls.during(get, outs) == []  # fresh now
        for k in range(3):
            assert calls.during(put) == []
            assert calls.during(get, plain) == []  # an input change leaves these fresh
            if feedthrough is not None:
                assert calls.during(get, [feedthrough]) == ["_ftcfmu_refresh"]
                assert calls.during(get, outs) == []
            assert calls.during(s.doStep, k * 1e-3, 1e-3) == ["_ftcfmu_step"]
            assert calls.during(get, outs + ins) == []  # the step refreshed the outputs
        assert calls.during(get, [outs[0], param]) == ["get_real"]  # not all in the buffer: Python
    finally:
        s.terminate()
        s.freeInstance()
