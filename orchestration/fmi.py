"""The one adapter between the master and fmpy (FMI 2.0 co-simulation).

Everything the master needs from fmpy goes through this module: unpacking an FMU,
instantiating it with callbacks of its own, the raw ctypes functions of the hot path
(fmpy's private ``_functions`` are read here and nowhere else), and the one function
that turns an FMI status into an error, :meth:`Instance.check`.

Log messages.  fmpy's native logger proxy (which formats the printf-style varargs that
ctypes cannot receive) keeps a *single* static Python target, the last one registered.
Every instance therefore registers the same module-level dispatcher, and its callbacks
struct carries the instance's own key as ``componentEnvironment``, which FMI 2.0 passes
back with every message: each message lands in its own instance's buffer whatever the
instantiation order.
"""

from __future__ import annotations

import ctypes
import itertools
import logging
import shutil
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

from fmpy import extract
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)

__all__ = ["CALL_TYPE", "C_TYPE", "STATUS", "CallHook", "FmiCallError", "Functions", "Instance", "remove_unpacked",
           "unpack"]

log = logging.getLogger(__name__)

#: FMI 2.0 status codes by value (fmi2OK = 0 ... fmi2Pending = 5).
STATUS = ("ok", "warning", "discard", "error", "fatal", "pending")
_WARNING, _FATAL = 1, 4

#: FMI 2.0 variable type -> the type of its fmi2Get/fmi2Set call (an Enumeration travels as an Integer)
CALL_TYPE = {"Real": "Real", "Integer": "Integer", "Enumeration": "Integer", "Boolean": "Boolean",
             "String": "String"}
#: call type -> its C element type (fmi2Boolean is a C int in FMI 2.0; a String a char pointer)
C_TYPE = {"Real": ctypes.c_double, "Integer": ctypes.c_int, "Boolean": ctypes.c_int, "String": ctypes.c_char_p}

_libc = ctypes.CDLL(None)
_calloc = _libc.calloc
_calloc.restype = ctypes.c_void_p
_calloc.argtypes = [ctypes.c_size_t, ctypes.c_size_t]
_free = _libc.free
_free.argtypes = [ctypes.c_void_p]
# C functions as callbacks: no Python on the FMU's allocation path
_ALLOCATE = fmi2CallbackAllocateMemoryTYPE(_calloc)
_FREE = fmi2CallbackFreeMemoryTYPE(_free)

#: componentEnvironment key -> message buffer of the instance it was given to
_buffers: dict[int, deque[str]] = {}
#: instance name -> buffer, for an FMU that does not pass componentEnvironment back
_by_name: dict[bytes, deque[str]] = {}
_keys = itertools.count(1)


def _status_name(status: int) -> str:
    return STATUS[status] if 0 <= status < len(STATUS) else f"illegal status {status}"


@fmi2CallbackLoggerTYPE
def _dispatch(env, instance_name, status, category, message):
    text = message.decode("utf-8", "replace") if message else ""
    line = f"[{_status_name(status).upper()}] {text}".replace("\n", " ")
    buf = _buffers.get(env or 0)
    if buf is None and instance_name:
        buf = _by_name.get(instance_name)
    if buf is not None:
        buf.append(line)
    if status >= _WARNING or buf is None:
        name = instance_name.decode("utf-8", "replace") if instance_name else "?"
        log.debug("%s: %s", name, line)


try:
    from fmpy.logging import addLoggerProxy as _add_proxy
except Exception:  # pragma: no cover - no native proxy for this platform: messages unformatted
    _add_proxy = None


class FmiCallError(Exception):
    """An FMI call returned discard, error, fatal or pending (or raised inside fmpy).

    Attributes
    ----------
    instance : Instance
    call : str
        FMI function (with the variable for single set calls).
    status : str
        Status name, or fmpy's reason when the call never returned a status.
    """

    def __init__(self, instance: "Instance", call: str, status: str):
        super().__init__(f"{instance.name}: {call} returned {status}")
        self.instance, self.call, self.status = instance, call, status


@dataclass(frozen=True)
class Functions:
    """The raw ctypes functions of the hot path, bound to one instance.

    Call as ``set_real(component, vr_array, n, double_ptr)``, ``do_step(component, t,
    h, 1)``, ``get_real(component, vr_array, n, double_ptr)``; each returns the status
    as an ``int``, to be passed to :meth:`Instance.check` when non-zero.  ``get`` and
    ``set`` hold the same raw functions of every call type of :data:`CALL_TYPE`
    (``get["Integer"]`` is ``fmi2GetInteger``, with a :data:`C_TYPE` array).
    """

    component: int
    set_real: Callable[..., int]
    get_real: Callable[..., int]
    do_step: Callable[..., int]
    get: Mapping[str, Callable[..., int]] = field(default_factory=dict)
    set: Mapping[str, Callable[..., int]] = field(default_factory=dict)


#: ``hook(call_name, function) -> function`` wraps each hot-path function (e.g. timing).
CallHook = Callable[[str, Callable[..., int]], Callable[..., int]]


def unpack(fmu: Path) -> Path:
    """Extract ``fmu`` into a fresh temporary folder (the caller removes it)."""
    return Path(extract(str(fmu)))


class Instance:
    """One FMI 2.0 co-simulation instance over fmpy's :class:`~fmpy.fmi2.FMU2Slave`.

    Parameters
    ----------
    name : str
        Instance name (the component).
    guid, model_identifier : str
        From the model description.
    unzip_dir : Path
        Folder the FMU was unpacked into (see :func:`unpack`).
    """

    def __init__(self, name: str, guid: str, model_identifier: str, unzip_dir: Path):
        self.name = name
        self.messages: deque[str] = deque(maxlen=200)
        self.instantiated = False
        self.fatal = False  # returned fmi2Fatal: FMI 2.0 allows no further call, not even freeInstance
        self._key = next(_keys)
        try:
            self._slave = FMU2Slave(guid=guid, unzipDirectory=str(unzip_dir),
                                    modelIdentifier=model_identifier, instanceName=name)
        except Exception as e:  # no binary for this platform, missing FMI function, ...
            raise FmiCallError(self, "loading the shared library", f"failure ({e})") from None
        cb = fmi2CallbackFunctions()
        cb.logger = _dispatch
        cb.allocateMemory = _ALLOCATE
        cb.freeMemory = _FREE
        cb.componentEnvironment = self._key
        if _add_proxy is not None:
            _add_proxy(ctypes.byref(cb))  # the proxy formats the varargs, then calls _dispatch
        self._callbacks = cb

    # -- the one status check -----------------------------------------------------
    def check(self, call: str, status: int) -> None:
        """Raise :class:`FmiCallError` unless ``status`` is ok or warning; remember fatal."""
        if status == _FATAL:
            self.fatal = True
        if status > _WARNING or status < 0:
            raise FmiCallError(self, call, _status_name(status))

    def call(self, call: str, fn: Callable[..., Any], *args: Any) -> Any:
        """Call one of fmpy's checked methods, reporting its failure through :meth:`check`."""
        try:
            return fn(*args)
        except FMICallException as e:
            self.check(call, e.status)
            raise  # pragma: no cover - fmpy raises only for statuses above warning
        except FmiCallError:
            raise
        except Exception as e:  # fmpy's bare Exception (e.g. instantiate returned NULL)
            raise FmiCallError(self, call, f"failure ({e})") from None

    # -- lifecycle ------------------------------------------------------------------
    def instantiate(self, logging_on: bool) -> None:
        _buffers[self._key] = _by_name[self.name.encode("utf-8")] = self.messages
        self.call("fmi2Instantiate", self._slave.instantiate, False, self._callbacks, logging_on)
        self.instantiated = True

    def setup_experiment(self, start: float, stop: float) -> None:
        self.call("fmi2SetupExperiment", lambda: self._slave.setupExperiment(startTime=start, stopTime=stop))

    def set_start(self, vtype: str, name: str, vr: int, value: Any) -> None:
        """Set one parameter or start value of FMI type ``vtype``."""
        self.set(vtype, [vr], [value], f" ({name})")

    def enter_initialization_mode(self) -> None:
        self.call("fmi2EnterInitializationMode", self._slave.enterInitializationMode)

    def exit_initialization_mode(self) -> None:
        self.call("fmi2ExitInitializationMode", self._slave.exitInitializationMode)

    def get(self, vtype: str, vrs: Sequence[int]) -> list:
        """Values of FMI type ``vtype`` in one checked call (float, int, bool, or bytes for a String)."""
        ct = CALL_TYPE[vtype]
        n = len(vrs)
        buf = (C_TYPE[ct] * n)()
        self.call(f"fmi2Get{ct}", getattr(self._slave, f"fmi2Get{ct}"), self._slave.component,
                  (ctypes.c_uint * n)(*vrs), n, buf)
        if ct == "String":
            return [v if v is not None else b"" for v in buf]  # copied: the FMU's pointers die at its next call
        return [bool(v) for v in buf] if ct == "Boolean" else list(buf)

    def set(self, vtype: str, vrs: Sequence[int], values: Sequence[Any], what: str = "") -> None:
        """Set values of FMI type ``vtype`` in one checked call (a String as str or bytes, passed unchanged)."""
        ct = CALL_TYPE[vtype]
        n = len(vrs)
        if ct == "String":
            values = [v.encode("utf-8") if isinstance(v, str) else v for v in values]
        self.call(f"fmi2Set{ct}{what}", getattr(self._slave, f"fmi2Set{ct}"), self._slave.component,
                  (ctypes.c_uint * n)(*vrs), n, (C_TYPE[ct] * n)(*values))

    def get_reals(self, vrs: Sequence[int]) -> list[float]:
        return self.get("Real", vrs)

    def set_reals(self, vrs: Sequence[int], values: Sequence[float]) -> None:
        self.set("Real", vrs, values)

    def terminate(self) -> None:
        self.call("fmi2Terminate", self._slave.terminate)

    def reset(self) -> None:
        """``fmi2Reset``: back to "instantiated" (for reuse by :mod:`~ftcfmu.orchestration.session`)."""
        self.call("fmi2Reset", self._slave.reset)

    def functions(self, hook: CallHook | None = None) -> Functions:
        """The hot-path functions, each passed through ``hook`` once if given."""
        f = self._slave._functions  # the only read of fmpy's private table
        names = ("fmi2SetReal", "fmi2GetReal", "fmi2DoStep")
        typed = [f"fmi2{op}{ct}" for ct in ("Integer", "Boolean", "String") for op in ("Get", "Set")]
        raw = {n: f[n] for n in names + tuple(typed)}
        if hook is not None:
            raw = {n: hook(n, fn) for n, fn in raw.items()}
        return Functions(self._slave.component, *(raw[n] for n in names),
                         get={ct: raw[f"fmi2Get{ct}"] for ct in ("Real", "Integer", "Boolean", "String")},
                         set={ct: raw[f"fmi2Set{ct}"] for ct in ("Real", "Integer", "Boolean", "String")})

    def free(self) -> None:
        """Free the instance and unload its library (skipped after fmi2Fatal, as FMI 2.0 requires)."""
        try:
            if self.instantiated and not self.fatal:
                try:
                    self._slave.freeInstance()
                except Exception:  # pragma: no cover
                    log.warning("fmi2FreeInstance failed for %s", self.name)
        finally:
            self.instantiated = False
            _buffers.pop(self._key, None)
            if _by_name.get(self.name.encode("utf-8")) is self.messages:
                del _by_name[self.name.encode("utf-8")]


def remove_unpacked(folders: Sequence[Path]) -> None:
    """Remove unpacked FMU folders (best effort: never masks the run's own error)."""
    for d in folders:
        shutil.rmtree(d, ignore_errors=True)
