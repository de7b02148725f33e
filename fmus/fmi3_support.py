"""The pythonfmu 0.7 slave API on top of pythonfmu3's ``Fmi3Slave`` (FMI 3.0 co-simulation).

This module travels *inside* every FMI 3.0 FMU, next to ``fmi_support.py``: for an
FMI 3.0 build (:func:`ftcfmu.fmus.build.build_fmu` with ``fmi_version="3"``) the
build rewrites ``fmi_support.py``'s ``pythonfmu`` imports to this module, so the
shared base :class:`~ftcfmu.fmus.fmi_support.FtcSlave` and the three slave scripts
run unchanged as FMI 3.0 slaves: no copy of any model or declaration code.  It may
import only the standard library and pythonfmu3 (which pythonfmu3 copies into the
FMU's ``resources/``).

The mapping (FMI 2.0 name -> FMI 3.0 name): ``Real`` -> ``Float64``, ``Integer`` ->
``Int32`` (both 32-bit), ``Boolean`` -> ``Boolean``; the causality, variability,
initial and status enumerations have the same member names.  Every variable stays a
scalar named ``x[1]`` ... ``x[n]`` (structured naming, as in the FMI 2.0 FMUs), so a
system file addresses and records the same names for both versions.  FMI 3.0 needs
one ``independent`` variable: ``time`` (value reference 0), the start time after
``setup_experiment`` and ``t + h`` after each successful ``do_step``.
"""

from __future__ import annotations

import functools
from typing import Any, Callable, Sequence

from pythonfmu3 import Fmi3Causality, Fmi3Initial, Fmi3Slave, Fmi3Status, Fmi3Variability
from pythonfmu3.fmi3slave import Fmi3SlaveBase
from pythonfmu3.variables import Boolean, Float64, Int32, ModelVariable, String

__all__ = ["Boolean", "Fmi2Causality", "Fmi2Initial", "Fmi2Slave", "Fmi2Status", "Fmi2Variability",
           "Integer", "Real", "ScalarVariable", "String", "TIME_NAME"]

#: Same member names as pythonfmu's FMI 2.0 enumerations.
Fmi2Causality = Fmi3Causality
Fmi2Initial = Fmi3Initial
Fmi2Status = Fmi3Status
Fmi2Variability = Fmi3Variability
Real = Float64
Integer = Int32
ScalarVariable = ModelVariable

#: Name of the FMI 3.0 independent variable.
TIME_NAME = "time"


def _setup_adapter(fn: Callable[..., Any]) -> Callable[..., Any]:
    """``setup_experiment(start_time, stop_time, tolerance)`` called with pythonfmu3's one argument."""

    @functools.wraps(fn)
    def setup_experiment(self: Any, start_time: float, stop_time: float | None = None,
                         tolerance: float | None = None) -> Any:
        self._ftcfmu_time = float(start_time)
        return fn(self, start_time, stop_time, tolerance)

    return setup_experiment


def _step_adapter(fn: Callable[..., Any]) -> Callable[..., Any]:
    """``do_step`` that advances the independent variable after a successful step."""

    @functools.wraps(fn)
    def do_step(self: Any, current_time: float, step_size: float) -> Any:
        ok = fn(self, current_time, step_size)
        if ok:
            self._ftcfmu_time = current_time + step_size
        return ok

    return do_step


class Fmi2Slave(Fmi3Slave):
    """An ``Fmi3Slave`` that a pythonfmu 0.7 (FMI 2.0) slave class runs on unchanged.

    The FMI 3.0 wrapper calls ``get_float64``/``set_float64``/``get_int32``/...; they
    dispatch to the FMI 2.0 names ``get_real``/``set_real``/``get_integer``/..., which a
    subclass may override (``FtcSlave``'s I/O buffer does) and whose defaults here are
    pythonfmu3's per-variable implementations.
    """

    _ftcfmu_time = 0.0

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        for name, adapter in (("setup_experiment", _setup_adapter), ("do_step", _step_adapter)):
            fn = cls.__dict__.get(name)
            if fn is not None and not getattr(fn, "_ftcfmu_fmi3", False):
                wrapped = adapter(fn)
                wrapped._ftcfmu_fmi3 = True
                setattr(cls, name, wrapped)

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.register_variable(Float64(TIME_NAME, causality=Fmi3Causality.independent,
                                       variability=Fmi3Variability.continuous,
                                       description="simulation time",
                                       getter=lambda: self._ftcfmu_time), nested=False)

    def setup_experiment(self, start_time: float, stop_time: float | None = None,
                         tolerance: float | None = None) -> None:
        self._ftcfmu_time = float(start_time)

    # FMI 2.0 names: pythonfmu3's per-variable implementations (never self.get_float64: a loop)
    def get_real(self, vrs: Sequence[int]) -> list[float]:
        return Fmi3SlaveBase.get_float64(self, vrs)

    def set_real(self, vrs: Sequence[int], values: Sequence[float]) -> None:
        Fmi3SlaveBase.set_float64(self, vrs, values)

    def get_integer(self, vrs: Sequence[int]) -> list[int]:
        return Fmi3SlaveBase.get_int32(self, vrs)

    def set_integer(self, vrs: Sequence[int], values: Sequence[int]) -> None:
        Fmi3SlaveBase.set_int32(self, vrs, values)

    # FMI 3.0 names: what the wrapper calls, dispatched to the (overridable) FMI 2.0 names
    def get_float64(self, vrs: Sequence[int]) -> list[float]:
        return self.get_real(vrs)

    def set_float64(self, vrs: Sequence[int], values: Sequence[float]) -> None:
        self.set_real(vrs, values)

    def get_int32(self, vrs: Sequence[int]) -> list[int]:
        return self.get_integer(vrs)

    def set_int32(self, vrs: Sequence[int], values: Sequence[int]) -> None:
        self.set_integer(vrs, values)
