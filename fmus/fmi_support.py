"""Helpers for declaring pythonfmu slave variables in one line each.

This module travels *inside* every FMU (vendored by :mod:`ftcfmu.fmus.build` under a
unique package name), so it may import only the standard library, numpy and
pythonfmu.

Every declaration helper registers the variable with pythonfmu and records the
metadata pythonfmu cannot express (units, output dependencies, attributes that
hold hidden state) in a plain-dict registry on the instance
(``slave._ftcfmu_registry``).  The build reads that registry and patches
``modelDescription.xml`` accordingly (UnitDefinitions, ``unit=``,
ModelStructure ``Outputs``/``InitialUnknowns``).

Example
-------
>>> class Gain(FtcSlave):                                  # doctest: +SKIP
...     state_attributes = ("x",)
...     def __init__(self, **kwargs):
...         super().__init__(**kwargs)
...         self.u = np.zeros(2); self.y = np.zeros(2); self.K = np.eye(2)
...         self.x = np.zeros(2)
...         real_vector(self, "u", "u", causality="input", unit="m/s")
...         real_vector(self, "y", "y", causality="output", unit="m/s",
...                     depends_on=())              # no direct feedthrough
...         real_matrix(self, "K", "K", unit="1")
"""

from __future__ import annotations

import copy
import functools
import pickle
from typing import Any, Callable, ClassVar, Iterable, Sequence

import numpy as np
from pythonfmu import Fmi2Slave
from pythonfmu.enums import Fmi2Causality, Fmi2Initial, Fmi2Status, Fmi2Variability
from pythonfmu.variables import Boolean, Integer, Real, ScalarVariable

__all__ = [
    "FmuConfigError",
    "FtcSlave",
    "REGISTRY_ATTR",
    "boolean",
    "declare_dependencies",
    "integer",
    "real",
    "real_matrix",
    "real_vector",
    "registry_of",
]

#: Name of the instance attribute holding the metadata registry.
REGISTRY_ATTR = "_ftcfmu_registry"

_CAUSALITY = {c.name: c for c in Fmi2Causality}
_VARIABILITY = {v.name: v for v in Fmi2Variability}
_INITIAL = {i.name: i for i in Fmi2Initial}


class FmuConfigError(ValueError):
    """Invalid slave configuration (parameter values) detected by the slave."""


# --------------------------------------------------------------------------- #
# registry
# --------------------------------------------------------------------------- #
def registry_of(slave: Fmi2Slave) -> dict[str, Any]:
    """Return (creating it if needed) the metadata registry of ``slave``.

    Returns
    -------
    dict
        ``{"units": {name: unit}, "depends_on": {output: [inputs] | None},
        "backing": [array attributes], "array_backed": [variable names]}``
        -- plain JSON-able data.
    """
    reg = slave.__dict__.get(REGISTRY_ATTR)
    if reg is None:
        reg = {"units": {}, "depends_on": {}, "backing": [], "array_backed": []}
        slave.__dict__[REGISTRY_ATTR] = reg
    return reg


def _enum(table: dict[str, Any], value: Any, what: str, name: str) -> Any:
    if value is None or not isinstance(value, str):
        return value
    try:
        return table[value]
    except KeyError:
        raise ValueError(f"variable {name!r}: unknown {what} {value!r}; "
                         f"expected one of {sorted(table)}") from None


def _declare(
    slave: Fmi2Slave,
    cls: type[ScalarVariable],
    name: str,
    *,
    causality: str | Fmi2Causality,
    variability: str | Fmi2Variability | None,
    initial: str | Fmi2Initial | None,
    description: str | None,
    getter: Callable[[], Any] | None,
    setter: Callable[[Any], None] | None,
    start: Any,
    unit: str | None,
    depends_on: Iterable[str] | None,
    discrete_type: bool,
) -> ScalarVariable:
    caus = _enum(_CAUSALITY, causality, "causality", name)
    var = _enum(_VARIABILITY, variability, "variability", name)
    ini = _enum(_INITIAL, initial, "initial", name)
    if var is None:
        if caus in (Fmi2Causality.parameter, Fmi2Causality.calculatedParameter):
            var = Fmi2Variability.fixed
        elif discrete_type:
            var = Fmi2Variability.discrete
    if discrete_type and var == Fmi2Variability.continuous:
        raise ValueError(f"variable {name!r}: Integer/Boolean cannot be continuous")
    if depends_on is not None and caus != Fmi2Causality.output:
        raise ValueError(f"variable {name!r}: depends_on is only meaningful for outputs")
    if getter is None and not hasattr(slave, name):
        raise ValueError(f"variable {name!r}: no getter given and {type(slave).__name__} has no "
                         f"attribute {name!r} (array-style names need getter=/setter=)")
    kwargs: dict[str, Any] = dict(causality=caus, variability=var, initial=ini,
                                  description=description, getter=getter, setter=setter)
    v = cls(name, start=start, **kwargs)
    slave.register_variable(v, nested=False)
    reg = registry_of(slave)
    if unit is not None:
        if cls is not Real:
            raise ValueError(f"variable {name!r}: only Real variables carry a unit")
        reg["units"][name] = unit
    if caus == Fmi2Causality.output:
        reg["depends_on"][name] = None if depends_on is None else list(depends_on)
    return v


def real(
    slave: Fmi2Slave,
    name: str,
    *,
    causality: str | Fmi2Causality = "local",
    variability: str | Fmi2Variability | None = None,
    initial: str | Fmi2Initial | None = None,
    unit: str | None = None,
    description: str | None = None,
    getter: Callable[[], float] | None = None,
    setter: Callable[[float], None] | None = None,
    start: float | None = None,
    depends_on: Iterable[str] | None = None,
) -> Real:
    """Declare one Real variable.

    Parameters
    ----------
    slave : Fmi2Slave
        The slave instance (call from its ``__init__``).
    name : str
        FMI variable name, e.g. ``"y[1]"`` or ``"tau"``.  Without ``getter``
        pythonfmu reads ``getattr(slave, name)``.
    causality : str
        ``"parameter"``, ``"input"``, ``"output"``, ``"local"``, ...
    variability : str, optional
        Defaults to ``"fixed"`` for parameters, FMI default (continuous)
        otherwise.
    initial : str, optional
        FMI ``initial``; leave ``None`` for outputs (=calculated, the build
        lists them in ``InitialUnknowns``).
    unit : str, optional
        Unit name, must be known to :data:`ftcfmu.fmus.build.UNITS` (``"m/s"``,
        ``"rad/s"``, ``"rad"``, ``"s"``, ``"1"``, ...).
    description : str, optional
    getter, setter : callable, optional
        Accessors; required for array-style names.
    start : float, optional
        Explicit start value (else pythonfmu calls the getter at build time
        when a start value is required).
    depends_on : iterable of str, optional
        Outputs only: names of the inputs this output depends on directly.
        ``()`` means no direct feedthrough; ``None`` (default) writes no
        ``dependencies`` attribute, which FMI reads as "depends on all inputs".

    Returns
    -------
    pythonfmu.variables.Real
    """
    return _declare(slave, Real, name, causality=causality, variability=variability,
                    initial=initial, description=description, getter=getter,
                    setter=setter, start=start, unit=unit, depends_on=depends_on,
                    discrete_type=False)


def integer(
    slave: Fmi2Slave,
    name: str,
    *,
    causality: str | Fmi2Causality = "local",
    variability: str | Fmi2Variability | None = None,
    initial: str | Fmi2Initial | None = None,
    description: str | None = None,
    getter: Callable[[], int] | None = None,
    setter: Callable[[int], None] | None = None,
    start: int | None = None,
    depends_on: Iterable[str] | None = None,
) -> Integer:
    """Declare one Integer variable (variability defaults to discrete / fixed).

    See :func:`real` for the parameters.
    """
    return _declare(slave, Integer, name, causality=causality, variability=variability,
                    initial=initial, description=description, getter=getter,
                    setter=setter, start=start, unit=None, depends_on=depends_on,
                    discrete_type=True)


def boolean(
    slave: Fmi2Slave,
    name: str,
    *,
    causality: str | Fmi2Causality = "local",
    variability: str | Fmi2Variability | None = None,
    initial: str | Fmi2Initial | None = None,
    description: str | None = None,
    getter: Callable[[], bool] | None = None,
    setter: Callable[[bool], None] | None = None,
    start: bool | None = None,
    depends_on: Iterable[str] | None = None,
) -> Boolean:
    """Declare one Boolean variable (variability defaults to discrete / fixed).

    See :func:`real` for the parameters.
    """
    return _declare(slave, Boolean, name, causality=causality, variability=variability,
                    initial=initial, description=description, getter=getter,
                    setter=setter, start=start, unit=None, depends_on=depends_on,
                    discrete_type=True)


def _element_description(description: str | Sequence[str] | None, k: int, label: str) -> str | None:
    if description is None:
        return None
    if isinstance(description, str):
        return f"{description} [{label}]"
    return description[k]


def _backing_array(slave: Fmi2Slave, attr: str, ndim: int, name: str) -> np.ndarray:
    arr = getattr(slave, attr, None)
    if not isinstance(arr, np.ndarray) or arr.ndim != ndim or arr.dtype != np.float64:
        raise TypeError(f"variable {name!r}: attribute {attr!r} must be a {ndim}-D float64 "
                        f"numpy array before declaring it (got {type(arr).__name__})")
    reg = registry_of(slave)
    if attr not in reg["backing"]:
        reg["backing"].append(attr)
    return arr


def real_vector(
    slave: Fmi2Slave,
    name: str,
    attr: str | None,
    *,
    causality: str | Fmi2Causality,
    variability: str | Fmi2Variability | None = None,
    initial: str | Fmi2Initial | None = None,
    unit: str | Sequence[str | None] | None = None,
    description: str | Sequence[str] | None = None,
    depends_on: Iterable[str] | None = None,
    getter: Callable[[int], float] | None = None,
    size: int | None = None,
) -> list[Real]:
    """Declare ``name[1] .. name[n]`` backed by the 1-D array ``slave.<attr>``.

    FMI names are 1-based, storage is 0-based: ``name[i]`` is ``attr[i-1]``.
    The attribute is looked up at every access, so it may be re-bound, but
    its length is fixed at declaration time.  Outputs get no setter.

    Parameters
    ----------
    unit : str or sequence of str, optional
        One unit for all elements or one per element (None = no unit).
    description : str or sequence of str, optional
        One string (suffixed by ``[i]``) or one per element.
    depends_on : iterable of str, optional
        Outputs only, applied to every element (see :func:`real`).
    getter : callable, optional
        For an output computed on demand: ``getter(k)`` gives element k
        (0-based); then ``attr`` is None, ``size`` gives the length and
        nothing is stored as state.

    Returns
    -------
    list of pythonfmu.variables.Real
    """
    if getter is None:
        n = _backing_array(slave, attr, 1, name).shape[0]
    elif size is None:
        raise TypeError(f"variable {name!r}: a vector with a getter needs size=")
    else:
        n = size
    is_output = _enum(_CAUSALITY, causality, "causality", name) == Fmi2Causality.output
    deps = None if depends_on is None else list(depends_on)
    out = []
    for k in range(n):
        if getter is None:
            get = (lambda k=k: getattr(slave, attr)[k])
            setter = None if is_output else (lambda v, k=k: getattr(slave, attr).__setitem__(k, v))
            registry_of(slave)["array_backed"].append(f"{name}[{k + 1}]")
        else:
            get, setter = (lambda k=k: getter(k)), None
        unit_k = unit if unit is None or isinstance(unit, str) else unit[k]
        out.append(real(slave, f"{name}[{k + 1}]", causality=causality, variability=variability,
                        initial=initial, unit=unit_k,
                        description=_element_description(description, k, str(k + 1)),
                        getter=get, setter=setter, depends_on=deps))
    return out


def real_matrix(
    slave: Fmi2Slave,
    name: str,
    attr: str,
    *,
    causality: str | Fmi2Causality = "parameter",
    variability: str | Fmi2Variability | None = None,
    initial: str | Fmi2Initial | None = None,
    unit: str | None = None,
    description: str | None = None,
) -> list[Real]:
    """Declare ``name[i,j]`` (1-based, row-major) backed by 2-D ``slave.<attr>``.

    Returns
    -------
    list of pythonfmu.variables.Real
        In row-major order.
    """
    rows, cols = _backing_array(slave, attr, 2, name).shape
    is_output = _enum(_CAUSALITY, causality, "causality", name) == Fmi2Causality.output
    out = []
    for i in range(rows):
        for j in range(cols):
            label = f"{i + 1},{j + 1}"
            getter = (lambda i=i, j=j: getattr(slave, attr)[i, j])
            setter = None if is_output else (
                lambda v, i=i, j=j: getattr(slave, attr).__setitem__((i, j), v))
            registry_of(slave)["array_backed"].append(f"{name}[{label}]")
            out.append(real(slave, f"{name}[{label}]", causality=causality,
                            variability=variability, initial=initial, unit=unit,
                            description=None if description is None else f"{description} [{label}]",
                            getter=getter, setter=setter))
    return out


def declare_dependencies(slave: Fmi2Slave, outputs: Iterable[str], inputs: Iterable[str]) -> None:
    """Set the direct-feedthrough inputs of already declared outputs.

    Parameters
    ----------
    outputs : iterable of str
        Output names (declared before).
    inputs : iterable of str
        Input names they depend on; empty for no direct feedthrough.
    """
    reg = registry_of(slave)
    deps = list(inputs)
    for o in outputs:
        if o not in reg["depends_on"]:
            raise KeyError(f"declare_dependencies: {o!r} is not a declared output")
        reg["depends_on"][o] = list(deps)


# --------------------------------------------------------------------------- #
# base class: state handling and configuration errors
# --------------------------------------------------------------------------- #
class FtcSlave(Fmi2Slave):
    """Fmi2Slave with complete FMU-state handling and clean config errors.

    Subclasses list hidden (unregistered) attributes in ``state_attributes``;
    those plus every array backing a :func:`real_vector`/:func:`real_matrix`
    are deep-copied by ``_get_fmu_state`` and restored by ``_set_fmu_state``.
    Serialization uses pickle, so numpy arrays round-trip bit-identically.
    Build with state support (``fmus.build.build_fmu`` does by default).
    """

    #: Names of hidden attributes that make up the state (numpy arrays, scalars...).
    state_attributes: ClassVar[tuple[str, ...]] = ()

    #: Methods whose exceptions are logged (status error) before pythonfmu sees them.
    _logged_methods: ClassVar[tuple[str, ...]] = (
        "setup_experiment", "enter_initialization_mode", "exit_initialization_mode",
        "do_step", "terminate")

    def __init_subclass__(cls, **kwargs: Any) -> None:
        # pythonfmu 0.7.0 turns a Python exception into fmi2Fatal with the text
        # "unknown error": log the real message through the FMI logger first.
        super().__init_subclass__(**kwargs)
        for name in cls._logged_methods:
            fn = cls.__dict__.get(name)
            if fn is not None and not getattr(fn, "_ftcfmu_wrapped", False):
                setattr(cls, name, _log_exceptions(fn))

    def _state_attribute_names(self) -> list[str]:
        names = list(self.state_attributes)
        for a in registry_of(self)["backing"]:
            if a not in names:
                names.append(a)
        return names

    def _get_fmu_state(self) -> dict[str, Any]:
        """Snapshot of registered scalar variables and state attributes."""
        missing = [a for a in self.state_attributes if not hasattr(self, a)]
        if missing:
            raise AttributeError(f"{type(self).__name__}.state_attributes names missing "
                                 f"attribute(s) {missing}")
        return {
            "vars": {v.name: v.getter() for v in self.vars.values()},
            "attrs": {a: copy.deepcopy(getattr(self, a)) for a in self._state_attribute_names()},
        }

    def _set_fmu_state(self, state: dict[str, Any]) -> None:
        """Restore a snapshot made by :meth:`_get_fmu_state` (it stays reusable)."""
        attrs = state["attrs"]
        for a, value in attrs.items():
            setattr(self, a, copy.deepcopy(value))
        array_backed = set(registry_of(self)["array_backed"])
        for v in self.vars.values():
            if v.setter is not None and v.name not in array_backed and v.name in state["vars"]:
                v.setter(state["vars"][v.name])

    @staticmethod
    def _fmu_state_to_bytes(state: dict[str, Any]) -> bytes:
        return pickle.dumps(state, protocol=pickle.HIGHEST_PROTOCOL)

    @staticmethod
    def _fmu_state_from_bytes(state: bytes) -> dict[str, Any]:
        return pickle.loads(state)

    # -- configuration errors ------------------------------------------------
    def config_error(self, condition: str) -> FmuConfigError:
        """Log ``condition`` with status error and return the exception to raise.

        Usage: ``raise self.config_error("parameter a must satisfy |a| < 1, got 2")``.
        The message is queued for the FMI logger callback (category
        ``logStatusError``) so the importer sees the failing condition even
        though pythonfmu itself reports only a generic failure.
        """
        msg = f"{self.instance_name}: configuration error: {condition}"
        self.log(msg, status=Fmi2Status.error)
        err = FmuConfigError(msg)
        err._ftcfmu_logged = True
        return err

    def require(self, ok: bool, condition: str) -> None:
        """Raise :meth:`config_error` (``condition`` in the message) unless ``ok``."""
        if not ok:
            raise self.config_error(condition)


def _log_exceptions(fn: Callable[..., Any]) -> Callable[..., Any]:
    """Wrap a slave method so that an escaping exception is logged, then re-raised."""

    @functools.wraps(fn)
    def wrapper(self: FtcSlave, *args: Any, **kwargs: Any) -> Any:
        try:
            return fn(self, *args, **kwargs)
        except Exception as exc:
            if not getattr(exc, "_ftcfmu_logged", False):
                self.log(f"{self.instance_name}: {fn.__name__} raised "
                         f"{type(exc).__name__}: {exc}", status=Fmi2Status.error)
                try:
                    exc._ftcfmu_logged = True
                except AttributeError:
                    pass
            raise

    wrapper._ftcfmu_wrapped = True
    return wrapper
