"""Fixed-step co-simulation master for FMI 2.0 co-simulation FMUs (fmpy).

Step semantics
--------------
Communication points are ``t_k = t0 + k*h`` for ``k = 0..N`` (integer
counter, never accumulated).  Every FMU is instantiated, ``setupExperiment``
is called, parameters/start values are set, all FMUs enter initialization
mode, each connection (in file order) copies its output's current value to
its input, and all FMUs exit initialization mode.

*Gauss-Seidel* (``"gauss-seidel"``, sampled-data semantics): at each
communication point ``t_k`` the FMUs are visited in the order of
:func:`~ftcfmu.orchestration.checks.gauss_seidel_order` (a topological order of the
*direct-feedthrough* graph: a connection counts only when it ends at an input
that some output of its FMU depends on).  Each sets its connected inputs from
the latest values and, if it has feedthrough outputs, reads them again, so
that an observer output ``xhat(w_k, y_k)`` and a controller output ``u_k =
G e - K xhat_k`` are those of the same instant ``t_k``.  Inputs whose source
comes later in the order (the loop-breaking ones, e.g. the plant's ``u``)
are set once more; then row ``k`` is recorded and every FMU steps from
``t_k`` with inputs that all belong to ``t_k``.  After the steps all outputs
are read.  This is the semantics of a sampled-data control loop, and of
:func:`ftcfmu.components.closed_loop.simulate_closed_loop`.

*Jacobi* (``"jacobi"``): at macro step ``k`` every FMU sets its inputs from
the outputs read after the previous steps, then every FMU steps, then all
outputs are read (no re-read after setting inputs: a feedthrough output
lags one step).  This is libcosim's fixed-step algorithm.

Recorded rows: row ``k`` (time ``t_k``).  Gauss-Seidel: the values after the
resolution at ``t_k`` (inputs = those held over the step starting at
``t_k``).  Jacobi: each FMU's outputs read after the ``doStep`` of step
``k-1`` (row 0 after initialization) and, for inputs, the value held during
the step that ended at ``t_k``.  Either way there are ``N+1`` rows.

Hot path: per FMU and step exactly one ``fmi2SetReal`` (if it has connected
inputs), one ``fmi2DoStep`` and one ``fmi2GetReal``, called on the raw ctypes
functions with value-reference arrays built once; ``fmi2GetReal`` writes
straight into one preallocated numpy vector.

Errors: an FMI call returning discard/error/fatal stops the run with
:class:`SimulationError` (time, FMU, call, the FMU's log messages, and the
rows recorded so far, which are also on disk).
"""

from __future__ import annotations

import ctypes
import logging
import shutil
import time as _time
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np
from fmpy import extract
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)

from .checks import CheckedSystem, check_system
from .results import CsvWriter, to_structured
from .system import System, load_system, split_ref

__all__ = ["Master", "RunStats", "SimulationError", "run"]

log = logging.getLogger(__name__)

_STATUS = ["OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING"]
_calloc = ctypes.CDLL(None).calloc
_calloc.restype = ctypes.c_void_p
_calloc.argtypes = [ctypes.c_size_t, ctypes.c_size_t]
_free = ctypes.CDLL(None).free
_free.argtypes = [ctypes.c_void_p]


class SimulationError(RuntimeError):
    """An FMU failed during the run.

    Attributes
    ----------
    time : float
        Communication point at which the failing call started.
    component : str
        Instance name of the failing FMU.
    call : str
        FMI function that failed.
    messages : list of str
        The FMU's last log messages.
    partial : numpy.ndarray
        Structured array of the rows recorded before the failure.
    csv : Path or None
        The result file holding the same rows.
    """

    def __init__(self, time: float, component: str, call: str, status: str,
                 messages: Sequence[str], partial: np.ndarray | None, csv: Path | None):
        self.time, self.component, self.call, self.status = time, component, call, status
        self.messages = list(messages)
        self.partial = partial
        self.csv = csv
        log_text = ("; FMU log: " + " | ".join(self.messages[-10:])) if self.messages else ""
        super().__init__(f"t={time:.9g}: FMU '{component}': {call} returned {status}{log_text}")


@dataclass(frozen=True)
class RunStats:
    """Timing of the last run (``fmu_time`` only with ``timed=True``)."""

    n_steps: int
    wall: float
    fmu_time: float | None

    @property
    def per_step(self) -> float:
        return self.wall / max(self.n_steps, 1)


class _Slave:
    """One instantiated FMU with its precomputed hot-path arguments."""

    def __init__(self, name: str, fmu: FMU2Slave):
        self.name = name
        self.fmu = fmu
        self.messages: deque[str] = deque(maxlen=200)
        self.instantiated = False
        self.fatal = False  # returned fmi2Fatal: FMI 2.0 allows no further call, not even freeInstance

        def logger(env, instance, status, category, message):
            text = message.decode("utf-8", "replace") if message else ""
            label = _STATUS[status] if 0 <= status < len(_STATUS) else str(status)
            self.messages.append(f"[{label}] {text}")
            if status >= 1:
                log.debug("%s: [%s] %s", name, label, text)

        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(logger)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(_calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(_free)
        try:
            from fmpy.logging import addLoggerProxy
            addLoggerProxy(ctypes.byref(cb))  # formats the printf-style varargs natively
        except Exception:  # pragma: no cover - logging proxy missing on this platform
            pass
        self._keep = (logger, cb)
        self.callbacks = cb


def _vr_array(vrs: Sequence[int]):
    return (ctypes.c_uint * len(vrs))(*vrs)


class Master:
    """Run a checked system with fmpy (see the module docstring for semantics).

    Parameters
    ----------
    system : System or path
        A loaded system, a ``.toml`` system file or an ``.ssp``.
    algorithm : {"gauss-seidel", "jacobi"}, optional
        Overrides ``system.experiment.algorithm``.
    fmu_logging : bool
        ``loggingOn`` passed to ``fmi2Instantiate``; messages are collected
        (not printed) and attached to :class:`SimulationError`.
    """

    def __init__(self, system: System | str | Path, algorithm: str | None = None,
                 fmu_logging: bool = True):
        system = system if isinstance(system, System) else load_system(system)  # runtime: System only
        if algorithm is not None:
            system = system.with_experiment(algorithm=algorithm)
        self.checked: CheckedSystem = check_system(system)
        self.system = system
        self.fmu_logging = fmu_logging
        self.stats: RunStats | None = None

    @property
    def columns(self) -> tuple[str, ...]:
        """Result column names after ``time``."""
        return self.checked.record

    # ------------------------------------------------------------------
    def run(self, out_csv: str | Path | None = None, flush_every: int = 100,
            timed: bool = False) -> np.ndarray:
        """Simulate and return a structured array (``time`` + :attr:`columns`).

        Parameters
        ----------
        out_csv : path, optional
            CSV written incrementally (flushed every ``flush_every`` rows and on error).
        timed : bool
            Also measure the time spent inside the FMI calls (slower; for benchmarks).

        Raises
        ------
        SimulationError
            An FMU call failed; ``partial`` holds the rows recorded so far.
        """
        chk = self.checked
        exp = self.system.experiment
        t0, h, n = exp.start, exp.step, exp.n_steps
        unzipdirs: dict[Path, str] = {}
        slaves: list[_Slave] = []
        writer = CsvWriter(out_csv, chk.record, flush_every) if out_csv is not None else None
        rows = np.zeros((n + 1, 1 + len(chk.record)))
        done = 0  # rows complete
        try:
            for c in chk.components:
                key = c.fmu.resolve()
                if key not in unzipdirs:
                    unzipdirs[key] = extract(str(key))
                fmu = FMU2Slave(guid=c.md.guid, unzipDirectory=unzipdirs[key],
                                modelIdentifier=c.md.coSimulation.modelIdentifier, instanceName=c.name)
                slaves.append(_Slave(c.name, fmu))
            vec, rec_idx, plan = self._layout(slaves)
            ctx = _Context(slaves, rows, writer, chk.record)
            ctx.time = t0
            self._initialize(slaves, ctx, t0, exp.stop)
            for s, (out_vr, n_out, out_ptr, *_rest) in zip(slaves, plan):
                ctx.call(s, "fmi2GetReal", s.get_real(s.c, out_vr, n_out, out_ptr))
            for s, (*_o, n_in, in_vr, in_ptr, in_view, src_idx) in zip(slaves, plan):
                if n_in:
                    np.take(vec, src_idx, out=in_view)
            rows[0, 0] = t0
            np.take(vec, rec_idx, out=rows[0, 1:])
            done = 1
            ctx.done = 1
            start = _time.perf_counter()
            if timed:
                fmu_time = self._loop_timed(ctx, vec, rec_idx, plan, t0, h, n)
            else:
                fmu_time = None
                self._loop(ctx, vec, rec_idx, plan, t0, h, n)
            wall = _time.perf_counter() - start
            done = n + 1
            self.stats = RunStats(n, wall, fmu_time)
            if writer:
                writer.write_upto(rows, done, force=True)
            for s in slaves:
                ctx.time = t0 + n * h
                ctx.call(s, "fmi2Terminate", s.terminate(s.c))
        except _StepFailed as e:
            done = e.done
            if writer:
                writer.write_upto(rows, done, force=True)
            partial = to_structured(rows[:done].copy(), chk.record)
            raise SimulationError(e.time, e.slave.name, e.call, e.status, list(e.slave.messages),
                                  partial, Path(out_csv) if out_csv else None) from None
        finally:
            if writer:
                writer.close()
            for s in slaves:
                if s.instantiated and not s.fatal:
                    try:
                        s.fmu.freeInstance()
                    except Exception:  # pragma: no cover
                        log.warning("freeInstance failed for %s", s.name)
            for d in unzipdirs.values():
                shutil.rmtree(d, ignore_errors=True)
        return to_structured(rows, chk.record)

    # ------------------------------------------------------------------
    def _initialize(self, slaves: list[_Slave], ctx: "_Context", t0: float, stop: float) -> None:
        chk = self.checked
        for s, c in zip(slaves, chk.components):
            try:
                s.fmu.instantiate(callbacks=s.callbacks, loggingOn=self.fmu_logging)
            except Exception as e:
                raise _StepFailed(t0, s, "fmi2Instantiate", f"failure ({e})", 0) from None
            s.instantiated = True
            s.c = s.fmu.component
            f = s.fmu._functions
            s.set_real, s.get_real, s.do_step = f["fmi2SetReal"], f["fmi2GetReal"], f["fmi2DoStep"]
            s.terminate = f["fmi2Terminate"]
            ctx.guard(s, "fmi2SetupExperiment", lambda: s.fmu.setupExperiment(startTime=t0, stopTime=stop))
            for v, value in c.starts:
                setter = {"Real": s.fmu.setReal, "Integer": s.fmu.setInteger,
                          "Enumeration": s.fmu.setInteger, "Boolean": s.fmu.setBoolean,
                          "String": s.fmu.setString}[v.type]
                if v.type == "String":
                    value = value.encode("utf-8")
                ctx.guard(s, f"fmi2Set{v.type} ({v.name})", lambda: setter([v.valueReference], [value]))
        for s in slaves:
            ctx.guard(s, "fmi2EnterInitializationMode", s.fmu.enterInitializationMode)
        by_name = {s.name: (s, c) for s, c in zip(slaves, chk.components)}
        for conn in self.system.connections:
            (ss, sc), (ds, dc) = by_name[conn.src], by_name[conn.dst]
            svr = sc.variables[conn.src_var].valueReference
            dvr = dc.variables[conn.dst_var].valueReference
            value = ctx.guard(ss, "fmi2GetReal", lambda: ss.fmu.getReal([svr]))
            ctx.guard(ds, "fmi2SetReal", lambda: ds.fmu.setReal([dvr], value))
        for s in slaves:
            ctx.guard(s, "fmi2ExitInitializationMode", s.fmu.exitInitializationMode)

    def _layout(self, slaves: list[_Slave]):
        """Build the value vector ``[outputs read | inputs set]`` and per-FMU call arguments."""
        chk = self.checked
        conns = self.system.connections
        connected = {(c.dst, c.dst_var) for c in conns}
        wanted = {split_ref(r) for r in chk.record}
        reads: list[list] = []
        for c in chk.components:
            names = [v.name for v in c.md.modelVariables
                     if v.type == "Real" and (v.causality == "output" or
                                               ((c.name, v.name) in wanted and (c.name, v.name) not in connected))]
            reads.append(names)
        pos: dict[tuple[str, str], int] = {}
        k = 0
        for c, names in zip(chk.components, reads):
            for nm in names:
                pos[(c.name, nm)] = k
                k += 1
        n_read = k
        ins: list[list] = []
        for c in chk.components:
            lst = [(cn.dst_var, (cn.src, cn.src_var)) for cn in conns if cn.dst == c.name]
            ins.append(lst)
            for nm, _src in lst:
                pos[(c.name, nm)] = k
                k += 1
        vec = np.zeros(max(k, 1))
        base = vec.ctypes.data
        dptr = ctypes.POINTER(ctypes.c_double)
        plan = []
        self._vec = vec  # keep alive: raw pointers into it are held by the plan
        for s, c, names, lst in zip(slaves, chk.components, reads, ins):
            o0 = pos[(c.name, names[0])] if names else 0
            out_vr = _vr_array([c.variables[nm].valueReference for nm in names])
            out_ptr = ctypes.cast(base + 8 * o0, dptr)
            i0 = pos[(c.name, lst[0][0])] if lst else n_read
            in_vr = _vr_array([c.variables[nm].valueReference for nm, _ in lst])
            in_ptr = ctypes.cast(base + 8 * i0, dptr)
            in_view = vec[i0:i0 + len(lst)]
            src_idx = np.array([pos[src] for _, src in lst], dtype=np.intp)
            plan.append((out_vr, len(names), out_ptr, len(lst), in_vr, in_ptr, in_view, src_idx))
        rec_idx = np.array([pos[split_ref(r)] for r in chk.record], dtype=np.intp)
        return vec, rec_idx, plan

    def _loop(self, ctx, vec, rec_idx, plan, t0, h, n):
        if self.system.experiment.algorithm != "jacobi":
            return self._loop_gs(ctx, vec, rec_idx, plan, t0, h, n)
        return self._loop_jacobi(ctx, vec, rec_idx, plan, t0, h, n)

    def _loop_jacobi(self, ctx, vec, rec_idx, plan, t0, h, n):
        """Jacobi: set all inputs from the last outputs, step all, read all (rows 1..n)."""
        rows, writer, take = ctx.rows, ctx.writer, np.take
        items = [(s.c, s.set_real, s.do_step, s.get_real, *p, s) for s, p in zip(ctx.slaves, plan)]
        with_in = [it for it in items if it[7]]
        fail = ctx.fail
        rec = rows[:, 1:]
        flush = writer.flush_every if writer is not None else 0
        for k in range(n):
            t = t0 + k * h
            for c, set_real, _d, _g, _ov, _no, _op, n_in, in_vr, in_ptr, in_view, src_idx, s in with_in:
                take(vec, src_idx, out=in_view)
                if set_real(c, in_vr, n_in, in_ptr) > 1:
                    fail(s, "fmi2SetReal", t, k)
            for c, _s, do_step, _g, *_r, s in items:
                st = do_step(c, t, h, 1)
                if st > 1:
                    fail(s, "fmi2DoStep", t, k, st)
            for c, _s, _d, get_real, out_vr, n_out, out_ptr, *_r, s in items:
                if get_real(c, out_vr, n_out, out_ptr) > 1:
                    fail(s, "fmi2GetReal", t, k)
            rec[k + 1] = vec[rec_idx]
            rows[k + 1, 0] = t0 + (k + 1) * h
            if flush and (k + 2) % flush == 0:
                writer.write_upto(rows, k + 2)

    def _loop_gs(self, ctx, vec, rec_idx, plan, t0, h, n):
        """Gauss-Seidel with feedthrough resolution at each communication point (rows 0..n)."""
        rows, writer, take = ctx.rows, ctx.writer, np.take
        order = list(self.checked.order)
        pos = {i: j for j, i in enumerate(order)}
        chk = self.checked
        comp_of = {c.name: i for i, c in enumerate(chk.components)}
        items, late = [], []
        for i in order:
            s = ctx.slaves[i]
            c = chk.components[i]
            ft = c.feedthrough_inputs
            has_ft = ft is None or bool(ft)
            it = (s.c, s.set_real, s.do_step, s.get_real, *plan[i], s, has_ft)
            items.append(it)
            srcs = [comp_of[cn.src] for cn in self.system.connections if cn.dst == c.name]
            if any(pos[j] >= pos[i] for j in srcs):
                late.append(it)
        fail = ctx.fail
        rec = rows[:, 1:]
        flush = writer.flush_every if writer is not None else 0
        for k in range(n + 1):
            t = t0 + k * h
            for c, set_real, _d, get_real, out_vr, n_out, out_ptr, n_in, in_vr, in_ptr, in_view, src_idx, s, ft in items:
                if n_in:
                    take(vec, src_idx, out=in_view)
                    if set_real(c, in_vr, n_in, in_ptr) > 1:
                        fail(s, "fmi2SetReal", t, k - 1)
                if ft and get_real(c, out_vr, n_out, out_ptr) > 1:
                    fail(s, "fmi2GetReal", t, k - 1)
            for c, set_real, _d, _g, _ov, _no, _op, n_in, in_vr, in_ptr, in_view, src_idx, s, _f in late:
                take(vec, src_idx, out=in_view)
                if set_real(c, in_vr, n_in, in_ptr) > 1:
                    fail(s, "fmi2SetReal", t, k - 1)
            rec[k] = vec[rec_idx]
            rows[k, 0] = t
            if flush and (k + 1) % flush == 0:
                writer.write_upto(rows, k + 1)
            if k == n:
                break
            for c, _s, do_step, *_r, s, _f in items:
                st = do_step(c, t, h, 1)
                if st > 1:
                    fail(s, "fmi2DoStep", t, k, st)
            for c, _s, _d, get_real, out_vr, n_out, out_ptr, *_r, s, _f in items:
                if get_real(c, out_vr, n_out, out_ptr) > 1:
                    fail(s, "fmi2GetReal", t, k)

    def _loop_timed(self, ctx, vec, rec_idx, plan, t0, h, n) -> float:
        """Same as :meth:`_loop`, timing every FMI call; returns the FMU time in seconds."""
        pc = _time.perf_counter
        total = [0.0]
        slaves = ctx.slaves
        saved = [(s.set_real, s.do_step, s.get_real) for s in slaves]

        def timed(f):
            def g(*a):
                t = pc()
                r = f(*a)
                total[0] += pc() - t
                return r
            return g

        for s in slaves:
            s.set_real, s.do_step, s.get_real = timed(s.set_real), timed(s.do_step), timed(s.get_real)
        try:
            self._loop(ctx, vec, rec_idx, plan, t0, h, n)
        finally:
            for s, (a, b, c) in zip(slaves, saved):
                s.set_real, s.do_step, s.get_real = a, b, c
        return total[0]


class _StepFailed(Exception):
    def __init__(self, time: float, slave: _Slave, call: str, status: str, done: int):
        self.time, self.slave, self.call, self.status, self.done = time, slave, call, status, done


class _Context:
    def __init__(self, slaves, rows, writer, record):
        self.slaves, self.rows, self.writer, self.record = slaves, rows, writer, record
        self.time = 0.0
        self.done = 0

    def fail(self, slave: _Slave, call: str, t: float, k: int, status: int | None = None):
        label = _STATUS[status] if status is not None and 0 <= status < len(_STATUS) else "error"
        slave.fatal = slave.fatal or status == 4
        raise _StepFailed(t, slave, call, label.lower(), k + 1)

    def call(self, slave: _Slave, call: str, status: int):
        slave.fatal = slave.fatal or status == 4
        if status > 1:
            raise _StepFailed(self.time, slave, call, _STATUS[status].lower() if status < 6 else str(status),
                              self.done)

    def guard(self, slave: _Slave, call: str, fn) -> Any:
        try:
            return fn()
        except FMICallException as e:
            slave.fatal = slave.fatal or getattr(e, "status", None) == 4
            raise _StepFailed(self.time, slave, call, str(e), self.done) from None


def run(system: System | str | Path, algorithm: str | None = None, out_dir: str | Path | None = None,
        *, csv_name: str = "results.csv", flush_every: int = 100, fmu_logging: bool = True) -> np.ndarray:
    """Check and simulate a system.

    Parameters
    ----------
    system : System or path
        In-memory :class:`~ftcfmu.orchestration.system.System`, ``.toml`` system file or ``.ssp``.
    algorithm : {"gauss-seidel", "jacobi"}, optional
        Overrides the system's experiment algorithm.
    out_dir : path, optional
        If given, ``out_dir/csv_name`` is written incrementally.

    Returns
    -------
    numpy.ndarray
        Structured array, field ``time`` then one ``"component.variable"`` field per
        recorded variable, ``N+1`` rows (see module docstring for semantics).

    Raises
    ------
    SystemFileError
        The system is invalid (raised before any FMU is instantiated).
    SimulationError
        An FMU failed; ``.partial`` holds the rows recorded up to the failure.
    """
    master = Master(system, algorithm=algorithm, fmu_logging=fmu_logging)
    out_csv = Path(out_dir) / csv_name if out_dir is not None else None
    return master.run(out_csv=out_csv, flush_every=flush_every)
