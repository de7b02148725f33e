"""System description for the ftcfmu co-simulation master.

A *system* is a set of FMI 2.0 co-simulation FMUs (components), the
connections between their variables, an experiment and an optional list of
variables to record.  It is written by hand as a TOML file, read with the
standard library ``tomllib``, or built in memory from the frozen dataclasses
below.

System file schema
------------------
.. code-block:: toml

    name = "toy"                      # optional, default: file stem
    connections = [                   # "<component>.<output> -> <component>.<input>"
        "plant.meas_0 -> ctrl.x[1]",
        "ctrl.u[1] -> plant.act_cmd_0",
    ]
    record = ["plant.meas_0", "ctrl.u[1]"]  # optional; default: every Real output

    [experiment]
    start = 0.0                       # s, default 0.0
    stop = 2.0                        # s, required; (stop-start)/step must be an integer
    step = 0.01                       # s, communication step, required
    algorithm = "gauss-seidel"        # or "jacobi", default "gauss-seidel"
    order = ["plant", "ctrl"]         # optional explicit Gauss-Seidel order (all components)

    [components.plant]                # one table per component; the key is its name
    fmu = "fmus/plant.fmu"            # path relative to the system file
    [components.plant.parameters]     # parameters and start values, optional
    "Ad_11" = 1.0
    "x0[1]" = 0.5
    "K" = [[1.0, 2.0]]                # a list expands to "K[1,1]", "K[1,2]" (1-based)

    [components.ctrl]
    fmu = "fmus/ctrl.fmu"

Variable names may contain dots and brackets: the component name is the text
before the first dot.  ``name``, ``connections`` and ``record`` are top-level
keys, so in TOML they must come before the first ``[table]``.

Checks (see :func:`ftcfmu.orchestration.checks.check_system`) run before every
simulation and raise :class:`SystemFileError` naming the file, the component
and the variable.

Python API
----------
``System`` and its parts are frozen dataclasses: derive variants with
:meth:`System.with_parameters`, :meth:`System.with_component`,
:meth:`System.with_experiment` or :func:`dataclasses.replace`.
"""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np

__all__ = [
    "ALGORITHMS",
    "Component",
    "Connection",
    "Experiment",
    "System",
    "SystemFileError",
    "SystemFileWarning",
    "load_system",
]

ALGORITHMS = ("gauss-seidel", "jacobi")

ParamValue = Any  # float | int | bool | str | nested list / ndarray of those


class SystemFileError(Exception):
    """An invalid system: the message names the file, component and variable.

    Parameters
    ----------
    message : str
        What is wrong.
    file, component, variable : str, optional
        Where.  Prefixed to the message as ``file: component.variable: ``.
    """

    def __init__(self, message: str, file: str | Path | None = None,
                 component: str | None = None, variable: str | None = None):
        self.file = str(file) if file is not None else None
        self.component = component
        self.variable = variable
        self.reason = message
        where = []
        if self.file:
            where.append(self.file)
        if component and variable:
            where.append(f"{component}.{variable}")
        elif component:
            where.append(component)
        elif variable:
            where.append(variable)
        super().__init__(": ".join(where + [message]))


class SystemFileWarning(UserWarning):
    """A suspicious but runnable system (unit mismatch, unconnected inputs...)."""


@dataclass(frozen=True)
class Component:
    """One FMU instance.

    Attributes
    ----------
    name : str
        Instance name, unique in the system, no dot.
    fmu : Path
        FMU file (absolute, or relative to the current directory).
    parameters : Mapping[str, ParamValue]
        Parameter and start values by variable name; list values expand to
        indexed names (see module docstring).
    """

    name: str
    fmu: Path
    parameters: Mapping[str, ParamValue] = field(default_factory=dict)

    def with_parameters(self, values: Mapping[str, ParamValue]) -> "Component":
        """Copy with ``values`` merged over the current parameters."""
        return dataclasses.replace(self, parameters={**self.parameters, **values})


@dataclass(frozen=True)
class Connection:
    """A connection from an output to an input."""

    src: str
    src_var: str
    dst: str
    dst_var: str

    @classmethod
    def parse(cls, text: str, file: str | Path | None = None) -> "Connection":
        """Parse ``"a.y[1] -> b.u[1]"``."""
        parts = text.split("->")
        if len(parts) != 2:
            raise SystemFileError(f"connection {text!r} is not of the form 'a.out -> b.in'", file)
        (s, sv), (d, dv) = (_split_ref(p.strip(), file, text) for p in parts)
        return cls(s, sv, d, dv)

    def __str__(self) -> str:
        return f"{self.src}.{self.src_var} -> {self.dst}.{self.dst_var}"


@dataclass(frozen=True)
class Experiment:
    """Fixed-step experiment: ``t_k = start + k*step``, ``k = 0..N``."""

    stop: float
    step: float
    start: float = 0.0
    algorithm: str = "gauss-seidel"
    order: tuple[str, ...] | None = None

    @property
    def n_steps(self) -> int:
        """Number of macro steps N (``(stop-start)/step``, must be an integer)."""
        n = (self.stop - self.start) / self.step
        return int(round(n))

    def problem(self) -> str | None:
        """What is wrong with this experiment, or None (the one place these rules live)."""
        if not (self.step > 0 and self.stop > self.start):
            return (f"experiment needs step > 0 and stop > start "
                    f"(start={self.start}, stop={self.stop}, step={self.step})")
        if abs(self.n_steps * self.step - (self.stop - self.start)) > 1e-9 * max(1.0, abs(self.stop)):
            return f"(stop - start) / step = {(self.stop - self.start) / self.step} is not an integer"
        if self.algorithm not in ALGORITHMS:
            return f"experiment.algorithm = {self.algorithm!r}: expected one of {ALGORITHMS}"
        return None


@dataclass(frozen=True)
class System:
    """A co-simulation system (see the module docstring for the file schema).

    Attributes
    ----------
    components : tuple of Component
        In declaration order (this order breaks ties in the Gauss-Seidel order).
    connections : tuple of Connection
        In declaration order (the order of the initial value propagation).
    experiment : Experiment
    record : tuple of str or None
        ``"component.variable"`` to write; None means every Real output.
    source : Path or None
        The file it was loaded from (for error messages and relative paths).
    name : str
    """

    components: tuple[Component, ...]
    connections: tuple[Connection, ...]
    experiment: Experiment
    record: tuple[str, ...] | None = None
    source: Path | None = None
    name: str = "system"

    # -- access ----------------------------------------------------------
    def component(self, name: str) -> Component:
        """The component called ``name`` (SystemFileError if unknown)."""
        for c in self.components:
            if c.name == name:
                return c
        raise SystemFileError("unknown component", self.source, name)

    @property
    def where(self) -> str:
        """File name used in messages."""
        return str(self.source) if self.source else f"<system {self.name}>"

    # -- variants --------------------------------------------------------
    def with_parameters(self, values: Mapping[str, Mapping[str, ParamValue]]) -> "System":
        """Copy with parameters merged in, e.g. ``{"plant": {"m": 2.0}}``."""
        for name in values:
            self.component(name)
        comps = tuple(c.with_parameters(values[c.name]) if c.name in values else c
                      for c in self.components)
        return dataclasses.replace(self, components=comps)

    def with_component(self, name: str, fmu: str | Path | None = None,
                       parameters: Mapping[str, ParamValue] | None = None) -> "System":
        """Copy with component ``name`` given another FMU and/or parameter set (replaced, not merged)."""
        self.component(name)
        comps = tuple(dataclasses.replace(
            c, fmu=Path(fmu) if fmu is not None else c.fmu,
            parameters=dict(parameters) if parameters is not None else c.parameters)
            if c.name == name else c for c in self.components)
        return dataclasses.replace(self, components=comps)

    def with_experiment(self, **changes: Any) -> "System":
        """Copy with experiment fields changed, e.g. ``algorithm="jacobi"``."""
        return dataclasses.replace(self, experiment=dataclasses.replace(self.experiment, **changes))

    def with_connections(self, connections: Iterable[str | Connection]) -> "System":
        """Copy with the connection list replaced."""
        conns = tuple(c if isinstance(c, Connection) else Connection.parse(c, self.source)
                      for c in connections)
        return dataclasses.replace(self, connections=conns)

    def with_record(self, record: Iterable[str] | None) -> "System":
        """Copy with another record list (None: every Real output)."""
        return dataclasses.replace(self, record=None if record is None else tuple(record))


def _split_ref(ref: str, file: str | Path | None, context: str | None = None) -> tuple[str, str]:
    comp, dot, var = ref.partition(".")
    if not dot or not comp or not var:
        where = f" in {context!r}" if context else ""
        raise SystemFileError(f"{ref!r}{where} is not of the form 'component.variable'", file)
    return comp, var


def split_ref(ref: str, file: str | Path | None = None) -> tuple[str, str]:
    """Split ``"comp.var[1]"`` into ``("comp", "var[1]")``."""
    return _split_ref(ref, file)


def flatten_value(name: str, value: ParamValue) -> dict[str, Any] | None:
    """Expand a list/array value into ``{"name[i,j]": v}`` (1-based); None for a scalar."""
    if isinstance(value, (list, tuple, np.ndarray)):
        arr = np.asarray(value)
        out = {}
        for idx in np.ndindex(arr.shape):
            out[f"{name}[{','.join(str(i + 1) for i in idx)}]"] = arr[idx].item()
        return out
    return None


def _get(table: Mapping[str, Any], key: str, kind: type | tuple, file: Path, where: str,
         default: Any = ..., ) -> Any:
    if key not in table:
        if default is ...:
            raise SystemFileError(f"missing key {key!r} in {where}", file)
        return default
    value = table[key]
    if not isinstance(value, kind) or isinstance(value, bool) and bool not in (kind if isinstance(kind, tuple) else (kind,)):
        raise SystemFileError(f"{where}.{key} = {value!r} has the wrong type", file)
    return value


def system_from_dict(data: Mapping[str, Any], source: Path | None = None,
                     base_dir: Path | None = None) -> System:
    """Build a :class:`System` from the parsed TOML mapping.

    FMU paths are resolved relative to ``base_dir`` (default: the directory of ``source``).
    """
    file = source
    base = base_dir if base_dir is not None else (source.parent if source else Path.cwd())
    known = {"name", "experiment", "components", "connections", "record"}
    for key in data:
        if key not in known:
            raise SystemFileError(f"unknown top-level key {key!r} (expected one of {sorted(known)})", file)
    exp_t = _get(data, "experiment", dict, file, "system")
    for key in exp_t:
        if key not in ("start", "stop", "step", "algorithm", "order"):
            raise SystemFileError(f"unknown key experiment.{key}", file)
    num = (int, float)
    algorithm = _get(exp_t, "algorithm", str, file, "experiment", "gauss-seidel")
    order = _get(exp_t, "order", list, file, "experiment", None)
    exp = Experiment(start=float(_get(exp_t, "start", num, file, "experiment", 0.0)),
                     stop=float(_get(exp_t, "stop", num, file, "experiment")),
                     step=float(_get(exp_t, "step", num, file, "experiment")),
                     algorithm=algorithm, order=tuple(order) if order is not None else None)
    if exp.problem():
        raise SystemFileError(exp.problem(), file)

    comps_t = _get(data, "components", dict, file, "system")
    comps = []
    for name, ct in comps_t.items():
        if "." in name or not name:
            raise SystemFileError("component names must be non-empty and contain no '.'", file, name)
        if not isinstance(ct, dict):
            raise SystemFileError("expected a table", file, name)
        for key in ct:
            if key not in ("fmu", "parameters"):
                raise SystemFileError(f"unknown key {key!r} (expected 'fmu', 'parameters')", file, name)
        fmu = Path(_get(ct, "fmu", str, file, f"components.{name}"))
        params = _get(ct, "parameters", dict, file, f"components.{name}", {})
        comps.append(Component(name=name, fmu=fmu if fmu.is_absolute() else base / fmu,
                               parameters=dict(params)))
    conns = tuple(Connection.parse(c, file) for c in _get(data, "connections", list, file, "system", []))
    record = _get(data, "record", list, file, "system", None)
    name = data.get("name") or (source.stem if source else "system")
    return System(components=tuple(comps), connections=conns, experiment=exp,
                  record=tuple(record) if record is not None else None, source=source, name=name)


def load_system(path: str | Path) -> System:
    """Load a system from a TOML system file or an ``.ssp`` archive.

    Parameters
    ----------
    path : str or Path
        ``*.toml`` system file, or ``*.ssp`` (see :mod:`ftcfmu.orchestration.ssp`).

    Returns
    -------
    System

    Raises
    ------
    SystemFileError
        Unreadable file or schema error (variable-level checks happen in
        :func:`ftcfmu.orchestration.checks.check_system`).
    """
    path = Path(path)
    if not path.is_file():
        raise SystemFileError("system file not found", path)
    if path.suffix.lower() == ".ssp":
        from .ssp import load_ssp
        return load_ssp(path)
    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    except tomllib.TOMLDecodeError as e:
        raise SystemFileError(f"invalid TOML: {e}", path) from None
    return system_from_dict(data, source=path.resolve())


def as_system(system: System | str | Path) -> System:
    """Return ``system`` if it is a System, else load it from a path."""
    return system if isinstance(system, System) else load_system(system)
