"""Fault injection by the master: faults on connections and outputs, for FMUs that know nothing of faults.

A fault changes the value the master carries from a source output to a
destination input, between reading the source and setting the destination,
at every communication point ``t_k = t0 + k*h`` (both algorithms and the
initialization exchange).  The source's own recorded output stays the true
value; every faulted destination input is recorded with the faulted value.

System file
-----------
.. code-block:: toml

    [[faults]]                          # after the top-level keys, like every table
    name = "s1"                         # optional; default "f<i>" (1-based position); unique
    variable = "plant.y[1]"             # an output: every connection leaving it ...
    # connection = "ctrl.u[2] -> plant.u[2]"   # ... or exactly one connection
    kind = "bias"
    value = 0.05
    onset = 3.0                         # s, start <= onset < stop
    end = 5.0                           # s, optional, > onset: active for onset <= t_k < end
    ramp = 0.5                          # s, optional for bias and gain: linear build-up

Kinds (``v`` the true source value at ``t_k``, active for ``onset <= t_k < end``):

==========  ==================  ==========================================================
kind        parameters          value set at the destination while active
==========  ==================  ==========================================================
bias        value [, ramp]      ``v + value * r(t)``
gain        value [, ramp]      ``value * v`` (with a ramp: ``(1 + (value - 1) r(t)) v``)
stuck       --                  ``v`` at the onset point ``t_kon``, held
constant    value               ``value``
drift       rate                ``v + rate * (t_k - onset)``
noise       std, seed           ``v + std * z_j``, ``z_j`` the j-th draw of the fault's own
                                ``numpy.random.default_rng(seed).standard_normal()``, j counting
                                the active communication points (same seed, same bits;
                                independent of every other fault and of the plant noise)
dropout     --                  the last value before the onset (at ``t_kon-1``), held;
                                from ``end`` on the true value again (onset > start)
==========  ==================  ==========================================================

``r(t) = min(1, (t_k - onset) / ramp)`` (1 without a ramp), so a ramped bias starts
from 0 at the onset, like the plant's incipient actuator fault.  The onset point
``t_kon`` is the first communication point with ``t_k >= onset`` (to 1e-9 step,
so an onset on the grid is that point); ``end`` likewise.  In Gauss-Seidel the
recorded row ``k`` holds the input set at ``t_k``; in Jacobi row ``k`` holds
the input set at ``t_{k-1}`` (held over the step that ended at ``t_k``), so a fault
shows one row later there, exactly as the unfaulted values do.  Several faults
on the same input compose in declaration order (each acts on the previous one's
result; a ``variable`` fault and a ``connection`` fault on one of its
connections, for example).  A fault on a ``variable`` acts once per source: the
same noise draw, the same held value, on every connection leaving it.

Campaign addressing
-------------------
Every numeric parameter of a named fault is addressable as
``"faults.<name>.<param>"``, ``<param>`` one of ``onset``, ``end``, ``ramp``,
``value``, ``rate``, ``std``, ``seed`` where the kind has it
(:func:`fault_parameters` lists them, :func:`with_fault_parameters` sets them).
Names are identifiers (letters, digits, ``_``; no dot), so the address is
unambiguous.

SSP
---
SSP 1.0 has no fault element: :func:`ftcfmu.orchestration.formats.write_ssp` writes one
``<ftcfmu:Fault name=... kind=... connection=|variable=... onset=... .../>``
per fault in the ``ftcfmu:Experiment`` element of the ``org.ftcfmu`` annotation
of ``ssd:DefaultExperiment`` (attributes = the TOML keys; an SSC annotation holds
one element, so the faults sit beside ``ftcfmu:Record``), ``read_ssp`` reads them back.  Other
SSP tools skip unknown annotations (libcosim, fmpy's ``simulate_ssp``), i.e.
they run the system without the faults.

Imports: this module uses only :mod:`~ftcfmu.orchestration.errors` and
:mod:`~ftcfmu.orchestration.refs`; :mod:`~ftcfmu.orchestration.system` imports it
(``System.faults``), the checks and the schedule call it.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping

import numpy as np

from .errors import SystemFileError
from .refs import Connection, split_ref

__all__ = ["KINDS", "Fault", "FaultInjector", "parse_faults", "as_faults", "check_faults",
           "make_injector", "fault_parameters", "with_fault_parameters"]

#: kind -> (required parameters, optional parameters), besides onset (required) and end (optional)
KINDS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "bias": (("value",), ("ramp",)),
    "gain": (("value",), ("ramp",)),
    "stuck": ((), ()),
    "constant": (("value",), ()),
    "drift": (("rate",), ()),
    "noise": (("std", "seed"), ()),
    "dropout": ((), ()),
}
_PARAMS = ("value", "rate", "std", "seed", "ramp")
_NUMERIC = ("onset", "end") + _PARAMS
_KEYS = ("name", "kind", "connection", "variable") + _NUMERIC
_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
_EPS = 1e-9  # in steps: an onset/end on the grid is that grid point


@dataclass(frozen=True)
class Fault:
    """One injected fault (see the module docstring for the semantics).

    Attributes
    ----------
    name : str
        Identifier, unique in the system (addresses ``faults.<name>.<param>``).
    kind : str
        One of :data:`KINDS`.
    onset : float
        s; active for ``onset <= t_k < end``.
    connection : str or None
        ``"a.y -> b.u"``: exactly one connection (give this or ``variable``).
    variable : str or None
        ``"a.y"``: every connection leaving this output.
    end : float or None
        s, > onset; None: active until the stop time.
    value, rate, std, seed, ramp : optional
        The kind's parameters (exactly those of :data:`KINDS`).

    Raises
    ------
    SystemFileError
        Invalid on its own (unknown kind, missing or extra parameter, non-finite
        value, negative std or ramp, ``end <= onset``, both or neither target).
    """

    name: str
    kind: str
    onset: float
    connection: str | None = None
    variable: str | None = None
    end: float | None = None
    value: float | None = None
    rate: float | None = None
    std: float | None = None
    seed: int | None = None
    ramp: float | None = None

    def __post_init__(self) -> None:
        err = self._problem()
        if err:
            key, msg = err
            detail = msg if msg.startswith(key + " ") else f"{key}: {msg}"
            e = SystemFileError(f"fault {self.name!r}: {detail}")
            e.detail = detail  # for callers that name the fault their own way
            raise e
        if self.connection is not None:  # normalized spelling, so that equal faults compare equal
            object.__setattr__(self, "connection", str(Connection.parse(self.connection)))

    def _problem(self) -> tuple[str, str] | None:
        if not isinstance(self.name, str) or not _NAME.match(self.name):
            return "name", f"{self.name!r} must be an identifier (letters, digits, '_', no dot)"
        if self.kind not in KINDS:
            return "kind", f"unknown kind {self.kind!r} (expected one of {', '.join(KINDS)})"
        if (self.connection is None) == (self.variable is None):
            return "connection/variable", "give exactly one of 'connection' or 'variable'"
        for key in ("connection", "variable"):
            v = getattr(self, key)
            if v is not None and not isinstance(v, str):
                return key, f"{v!r} must be a string"
        if self.connection is not None:
            try:
                Connection.parse(self.connection)
            except SystemFileError as e:
                return "connection", e.reason
        if self.variable is not None:
            try:
                split_ref(self.variable)
            except SystemFileError as e:
                return "variable", e.reason
        required, optional = KINDS[self.kind]
        for key in _PARAMS:
            given = getattr(self, key) is not None
            if given and key not in required + optional:
                allowed = ", ".join(required + optional) or "none"
                return key, f"is not a parameter of kind {self.kind!r} (its parameters: {allowed})"
            if not given and key in required:
                return key, f"missing (kind {self.kind!r} needs {', '.join(required)})"
        for key in _NUMERIC:
            v = getattr(self, key)
            if v is None:
                if key == "onset":
                    return key, "missing"
                continue
            if key == "seed":
                if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 0:
                    return key, f"{key} = {v!r} must be an integer >= 0"
                continue
            if not isinstance(v, (int, float, np.integer, np.floating)) or isinstance(v, bool):
                return key, f"{key} = {v!r} must be a number"
            if not math.isfinite(v):
                return key, f"{key} = {v!r} must be finite"
        if self.std is not None and self.std < 0:
            return "std", f"std = {self.std!r} must be >= 0"
        if self.ramp is not None and self.ramp < 0:
            return "ramp", f"ramp = {self.ramp!r} must be >= 0"
        if self.end is not None and not self.end > self.onset:
            return "end", f"end = {self.end!r} must be > onset = {self.onset!r}"
        return None

    @property
    def target(self) -> str:
        """The connection or variable it acts on, as written."""
        return self.connection if self.connection is not None else self.variable

    def parameters(self) -> dict[str, float | int]:
        """The numeric parameters this fault has (set or settable), by name."""
        required, optional = KINDS[self.kind]
        keys = ("onset", "end") + required + optional
        return {k: getattr(self, k) for k in keys}

    def as_dict(self) -> dict[str, Any]:
        """The TOML table / SSP attributes (keys with a value only)."""
        return {f.name: getattr(self, f.name) for f in fields(self) if getattr(self, f.name) is not None}


def _label(i: int, name: Any) -> str:
    return f"fault #{i + 1} {name!r}" if name is not None else f"fault #{i + 1}"


def as_faults(entries: Iterable[Fault | Mapping[str, Any]], file: str | Path | None = None) -> tuple[Fault, ...]:
    """Faults from :class:`Fault` objects and/or ``[[faults]]``-like mappings.

    A mapping without ``name`` is named ``f<i>`` (``i`` its 1-based position).

    Raises
    ------
    SystemFileError
        One line naming the file, the fault (position and name) and the key.
    """
    out: list[Fault] = []
    for i, e in enumerate(entries):
        if isinstance(e, Fault):
            f = e
        else:
            if not isinstance(e, Mapping):
                raise SystemFileError(f"{_label(i, None)}: expected a table, got {e!r}", file)
            for key in e:
                if key not in _KEYS:
                    raise SystemFileError(f"{_label(i, e.get('name'))}: unknown key {key!r} "
                                          f"(expected one of {', '.join(_KEYS)})", file)
            if "kind" not in e:
                raise SystemFileError(f"{_label(i, e.get('name'))}: kind: missing", file)
            data = dict(e)
            data.setdefault("name", f"f{i + 1}")
            if "onset" not in data:
                raise SystemFileError(f"{_label(i, data['name'])}: onset: missing", file)
            try:
                f = Fault(**data)
            except SystemFileError as err:
                raise SystemFileError(f"{_label(i, data['name'])}: {err.detail}", file) from None
        if f.name in (g.name for g in out):
            raise SystemFileError(f"{_label(i, f.name)}: name: used twice", file)
        out.append(f)
    return tuple(out)


def parse_faults(value: Any, file: str | Path | None = None) -> tuple[Fault, ...]:
    """The ``[[faults]]`` array of a system mapping (a list of tables, as tomllib reads it and
    ``System.to_dict`` writes it; None: no faults)."""
    if value is None:
        return ()
    if not isinstance(value, (list, tuple)):
        raise SystemFileError("faults must be an array of tables ([[faults]])", file)
    return as_faults(value, file)


# --------------------------------------------------------------------------- checks
def check_faults(system: Any, comps: Mapping[str, Any]) -> None:
    """Check the faults of a ``System`` against it and its FMUs (called by ``check_system``).

    ``comps``: component name -> its ``CheckedComponent`` (``.variables``: name -> fmpy variable).
    Typed loosely: this module sits below ``system`` and ``checks`` (no import cycle).

    Raises
    ------
    SystemFileError
        Not a :class:`Fault`, duplicate name, unknown connection or variable, a
        variable that is not a Real output or has no connection leaving it, onset
        outside ``[start, stop)``, dropout at the start (no value before it).
    """
    where = system.where
    exp = system.experiment
    conns = {str(c) for c in system.connections}
    names: set[str] = set()
    for i, f in enumerate(system.faults):
        if not isinstance(f, Fault):  # e.g. dataclasses.replace(system, faults=[{...}])
            raise SystemFileError(f"{_label(i, None)}: {f!r} is not a Fault (use System.with_faults)", where)
        label = _label(i, f.name)
        if f.name in names:
            raise SystemFileError(f"{label}: name: used twice", where)
        names.add(f.name)
        if f.connection is not None:
            if f.connection not in conns:
                raise SystemFileError(f"{label}: connection: {f.connection!r} is not a connection "
                                      f"of the system", where)
        else:
            cname, vname = split_ref(f.variable, where)
            if cname not in comps or vname not in comps[cname].variables:
                raise SystemFileError(f"{label}: variable: unknown variable {f.variable!r}", where)
            v = comps[cname].variables[vname]
            if v.causality != "output" or v.type != "Real":
                raise SystemFileError(f"{label}: variable: {f.variable!r} must be a Real output "
                                      f"(is {v.type} {v.causality})", where)
            if not any((c.src, c.src_var) == (cname, vname) for c in system.connections):
                raise SystemFileError(f"{label}: variable: no connection leaves {f.variable!r}", where)
        if not exp.start <= f.onset < exp.stop:
            raise SystemFileError(f"{label}: onset: {f.onset!r} is outside the experiment "
                                  f"[{exp.start!r}, {exp.stop!r})", where)
        if f.kind == "dropout" and _first_k(f.onset, exp.start, exp.step) == 0:
            raise SystemFileError(f"{label}: onset: a dropout needs a value before its onset "
                                  f"(onset > start = {exp.start!r})", where)


# --------------------------------------------------------------------------- campaign naming
def fault_parameters(system: Any) -> dict[str, float | int | None]:
    """Every addressable fault parameter, ``{"faults.<name>.<param>": value}`` (None: unset)."""
    return {f"faults.{f.name}.{k}": v for f in system.faults for k, v in f.parameters().items()}


def with_fault_parameters(system: Any, values: Mapping[str, Any]) -> Any:
    """Copy of ``system`` with fault parameters set, e.g. ``{"faults.s1.value": 0.1}``.

    Raises
    ------
    SystemFileError
        Unknown address (fault or parameter), or the changed fault is invalid.
    """
    by_name = {f.name: f for f in system.faults}
    changes: dict[str, dict[str, Any]] = {}
    for key, v in values.items():
        parts = key.split(".")
        if len(parts) != 3 or parts[0] != "faults":
            raise SystemFileError(f"{key!r}: a fault parameter is addressed as 'faults.<name>.<param>'",
                                  system.where)
        _, name, param = parts
        if name not in by_name:
            raise SystemFileError(f"{key!r}: no fault named {name!r} (faults: "
                                  f"{', '.join(by_name) or 'none'})", system.where)
        if param not in by_name[name].parameters():
            raise SystemFileError(f"{key!r}: fault {name!r} (kind {by_name[name].kind}) has no "
                                  f"parameter {param!r} (its parameters: "
                                  f"{', '.join(by_name[name].parameters())})", system.where)
        changes.setdefault(name, {})[param] = v
    try:
        new = tuple(replace(f, **changes[f.name]) if f.name in changes else f for f in system.faults)
    except SystemFileError as e:
        raise SystemFileError(e.reason, system.where) from None
    return replace(system, faults=new)


# --------------------------------------------------------------------------- injection
def _first_k(t: float, t0: float, h: float) -> int:
    """Index of the first communication point ``t0 + k h >= t`` (to ``_EPS`` steps)."""
    return max(0, math.ceil((t - t0) / h - _EPS))


class _Noise:
    """One fault's normal draws: one per communication point, the same for all its inputs."""

    def __init__(self, seed: int):
        self.rng = np.random.default_rng(seed)
        self.k = -1
        self.z = 0.0

    def at(self, k: int) -> float:
        if k != self.k:
            self.k, self.z = k, float(self.rng.standard_normal())
        return self.z


class _Action:
    """One fault on the inputs (vector slots) of one destination component."""

    def __init__(self, f: Fault, slots: list[int], keys: list[tuple[str, str]], t0: float, h: float,
                 noise: _Noise | None):
        self.f, self.kind = f, f.kind
        self.slots = np.array(slots, dtype=np.intp)
        self.keys = keys
        self.held = np.zeros(len(slots))
        self.k_on = _first_k(f.onset, t0, h)
        self.k_end = _first_k(f.end, t0, h) if f.end is not None else math.inf
        self.noise = noise

    def _ramp(self, t: float) -> float:
        r = self.f.ramp
        if not r or t >= self.f.onset + r:
            return 1.0
        return max(0.0, (t - self.f.onset) / r)

    def map(self, v: np.ndarray, k: int, t: float, sel: Any = slice(None)) -> np.ndarray:
        """The faulted values of the true values ``v`` (slots ``sel``) at ``t_k``."""
        f, kind = self.f, self.kind
        if kind == "dropout":
            if k < self.k_on:
                self.held[sel] = v  # the last call at k_on - 1 wins (Gauss-Seidel sets late inputs twice)
                return v
            return self.held[sel] if k < self.k_end else v
        if not self.k_on <= k < self.k_end:
            return v
        if kind == "bias":
            return v + f.value * self._ramp(t)
        if kind == "gain":
            r = self._ramp(t)
            return f.value * v if r == 1.0 else (1.0 + (f.value - 1.0) * r) * v
        if kind == "stuck":
            if k == self.k_on:
                self.held[sel] = v  # overwritten by every set at the onset point: the last one wins
            return self.held[sel]
        if kind == "constant":
            return np.full_like(v, f.value)
        if kind == "drift":
            return v + f.rate * (t - f.onset)
        return v + f.std * self.noise.at(k)  # noise


class FaultInjector:
    """Applies a system's faults to the master's value vector (built per run: it holds state).

    Parameters
    ----------
    actions : mapping
        Destination component name -> its fault actions, in declaration order.
    t0, h : float
        ``t_k = t0 + k*h``.
    """

    def __init__(self, actions: Mapping[str, list[_Action]], t0: float, h: float):
        self._actions = dict(actions)
        self.t0, self.h = t0, h

    def apply(self, vec: np.ndarray, component: str, k: int) -> None:
        """Fault the inputs of ``component`` in ``vec`` just after they were copied from their sources.

        Call once after every copy (a second copy at the same ``k`` recomputes from the new true value).
        """
        acts = self._actions.get(component)
        if not acts:
            return
        t = self.t0 + k * self.h
        for a in acts:
            # outside [onset, end) a fault is the identity, except a dropout's sampling before its onset
            if k >= a.k_end or (k < a.k_on and a.kind != "dropout"):
                continue
            vec[a.slots] = a.map(vec[a.slots], k, t)

    def for_component(self, component: str) -> Callable[[np.ndarray, int], None] | None:
        """``apply`` bound to ``component`` (``f(vec, k)``), or None if no fault reaches its inputs.

        The loops keep None for a fault-free component: no per-step cost there.
        """
        if not self._actions.get(component):
            return None
        return lambda vec, k: self.apply(vec, component, k)

    def apply_one(self, component: str, variable: str, value: float, k: int = 0) -> float:
        """The faulted value of one input at ``t_k`` (the initialization exchange, connection by connection)."""
        t = self.t0 + k * self.h
        v = np.array([float(value)])
        for a in self._actions.get(component, ()):
            if (component, variable) in a.keys:
                j = a.keys.index((component, variable))
                v = a.map(v, k, t, slice(j, j + 1))
        return float(v[0])


def make_injector(system: Any, slot_of: Mapping[tuple[str, str], int]) -> FaultInjector | None:
    """The injector of a (checked) ``System``, or None if it has no faults (a new one per run).

    Parameters
    ----------
    system : System
        Checked with :func:`check_faults` (every target exists).
    slot_of : mapping
        ``(component, input) -> index`` of each connected input in the master's value vector.
    """
    if not system.faults:
        return None
    exp = system.experiment
    actions: dict[str, list[_Action]] = {}
    for f in system.faults:
        if f.connection is not None:
            targets = [c for c in system.connections if str(c) == f.connection]
        else:
            cname, vname = split_ref(f.variable)
            targets = [c for c in system.connections if (c.src, c.src_var) == (cname, vname)]
        noise = _Noise(f.seed) if f.kind == "noise" else None
        by_dst: dict[str, list[tuple[str, str]]] = {}
        for c in targets:
            by_dst.setdefault(c.dst, []).append((c.dst, c.dst_var))
        for dst, keys in by_dst.items():
            actions.setdefault(dst, []).append(
                _Action(f, [slot_of[key] for key in keys], keys, exp.start, exp.step, noise))
    return FaultInjector(actions, exp.start, exp.step)
