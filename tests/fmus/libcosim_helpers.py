"""Run a single FMU in libcosim (libcosimpy) for tests.

libcosimpy loads libcosim through ctypes into *this* interpreter, so the
pythonfmu FMU runs in the test's own Python (numpy available, no
LD_PRELOAD needed).
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable, Mapping, Sequence

import numpy as np

from libcosimpy.CosimEnums import CosimVariableType
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
from libcosimpy.CosimManipulator import CosimManipulator
from libcosimpy.CosimObserver import CosimObserver
from libcosimpy.CosimSlave import CosimLocalSlave

InputValue = float | int | bool | Callable[[float], float]

_NS = 1_000_000_000


def _set_initial(execution: CosimExecution, idx: int, vtype: CosimVariableType, vr: int,
                 value: float | int | bool) -> None:
    if vtype == CosimVariableType.REAL:
        ok = execution.real_initial_value(idx, vr, float(value))
    elif vtype == CosimVariableType.INTEGER:
        ok = execution.integer_initial_value(idx, vr, int(value))
    elif vtype == CosimVariableType.BOOLEAN:
        ok = execution.boolean_initial_value(idx, vr, bool(value))
    else:
        raise TypeError(f"unsupported variable type {vtype}")
    if ok is False:
        raise RuntimeError(f"libcosim refused initial value for vr={vr}")


def step_fmu_in_libcosim(
    fmu: Path,
    inputs: Mapping[str, InputValue],
    params: Mapping[str, float | int | bool],
    stop: float,
    step: float,
    outputs: Sequence[str],
    *,
    instance_name: str = "fmu",
    log_level: CosimLogLevel = CosimLogLevel.WARNING,
) -> np.ndarray:
    """Simulate one FMU in libcosim with a fixed step and record outputs.

    Parameters
    ----------
    fmu : Path
        The ``.fmu`` file.
    inputs : mapping
        Real inputs: a constant, or a callable ``t -> value`` evaluated at the
        start of every step (like fmpy's input handling).
    params : mapping
        Parameter (or other start) values, set as initial values.
    stop : float
        Stop time [s]; ``round(stop / step)`` steps are taken.
    step : float
        Step size [s].
    outputs : sequence of str
        Variables to record (Real, Integer or Boolean).
    instance_name : str
        libcosim instance name.
    log_level : CosimLogLevel
        libcosim console log level (its default, debug, is very verbose).

    Returns
    -------
    ndarray, shape (n_steps, 1 + len(outputs))
        Column 0 is the time at the *end* of each step, then the outputs.

    Raises
    ------
    KeyError
        Unknown variable name.
    RuntimeError
        libcosim failed to load, initialise or step the FMU.
    """
    log_output_level(log_level)
    execution = CosimExecution.from_step_size(step_size=int(round(step * _NS)))
    slave = CosimLocalSlave(fmu_path=str(Path(fmu).resolve()), instance_name=instance_name)
    idx = execution.add_local_slave(local_slave=slave)
    if idx < 0:
        raise RuntimeError(f"libcosim could not load {fmu}")
    variables = {v.name.decode(): (v.reference, CosimVariableType(v.type))
                 for v in execution.slave_variables(idx)}

    def lookup(name: str) -> tuple[int, CosimVariableType]:
        try:
            return variables[name]
        except KeyError:
            raise KeyError(f"{Path(fmu).name}: no variable {name!r}") from None

    for name, value in params.items():
        vr, vtype = lookup(name)
        _set_initial(execution, idx, vtype, vr, value)
    dynamic: list[tuple[int, Callable[[float], float]]] = []
    for name, value in inputs.items():
        vr, vtype = lookup(name)
        if callable(value):
            dynamic.append((vr, value))
            _set_initial(execution, idx, vtype, vr, value(0.0))
        else:
            _set_initial(execution, idx, vtype, vr, value)

    manipulator = CosimManipulator.create_override()
    execution.add_manipulator(manipulator=manipulator)
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer=observer)

    out_refs = [lookup(n) for n in outputs]
    n_steps = int(round(stop / step))
    rows = np.empty((n_steps, 1 + len(outputs)))
    for k in range(n_steps):
        t = k * step
        if dynamic and k > 0:  # t = 0 values went in as initial values
            manipulator.slave_real_values(idx, [vr for vr, _ in dynamic],
                                          [float(f(t)) for _, f in dynamic])
        if not execution.step():
            raise RuntimeError(f"libcosim step {k} (t={t}) of {Path(fmu).name} failed")
        rows[k, 0] = (k + 1) * step
        for j, (vr, vtype) in enumerate(out_refs):
            if vtype == CosimVariableType.REAL:
                rows[k, 1 + j] = observer.last_real_values(idx, [vr])[0]
            elif vtype == CosimVariableType.INTEGER:
                rows[k, 1 + j] = observer.last_integer_values(idx, [vr])[0]
            elif vtype == CosimVariableType.BOOLEAN:
                rows[k, 1 + j] = float(observer.last_boolean_values(idx, [vr])[0])
            else:
                raise TypeError(f"{outputs[j]!r}: unsupported type {vtype}")
    execution.stop()
    return rows
