"""Fixed-step co-simulation master for FMI 2.0 co-simulation FMUs (fmpy).

Pipeline: a loaded :class:`~ftcfmu.orchestration.system.System` -> :func:`check_system`
-> :func:`~ftcfmu.orchestration.schedule.gauss_seidel_order` and
:func:`~ftcfmu.orchestration.schedule.build_layout` -> the loop of
:mod:`~ftcfmu.orchestration.schedule` -> a :class:`~ftcfmu.orchestration.results.Recorder`.
The step semantics are in :mod:`~ftcfmu.orchestration.schedule`; every FMI call goes
through :mod:`~ftcfmu.orchestration.fmi`.

Initialization: every FMU is instantiated, ``setupExperiment`` is called,
parameters/start values are set, all FMUs enter initialization mode, each connection
(in file order) copies its output's current value to its input (through the injected
faults at ``k = 0``, :mod:`~ftcfmu.orchestration.faults`), and all FMUs exit
initialization mode.  Then there are ``N + 1`` rows ``t_k = t0 + k*h``.

A run always ends clean: the unpacked FMU folders are removed, the instances freed
(except after fmi2Fatal), and ``sys.path`` entries added during the run (pythonfmu FMUs
add their resources folder) removed -- after success, a failure or Ctrl-C.

Errors: an FMI call returning discard/error/fatal stops the run with
:class:`SimulationError` (time, FMU, call, the FMU's own log messages), an output that
turns nan or inf with :class:`NonFiniteError` (FMU, variable, time), SIGINT or SIGTERM
with :class:`RunInterrupted`; each carries the rows recorded so far (also on disk).
"""

from __future__ import annotations

import contextlib
import logging
import signal
import sys
import threading
import time as _time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Iterator, Sequence

import numpy as np

from .checks import CheckedSystem, check_system
from .faults import FaultInjector, make_injector
from .fmi import FmiCallError, Instance
from .results import ArrayRecorder, CsvRecorder, Recorder, Tee
from .schedule import LoopStop, build_layout, build_plans, first_non_finite, gauss_seidel_order, run_loop
from .session import Session
from .system import System

if TYPE_CHECKING:
    from .progress import RunProgress

__all__ = ["CallTimer", "Master", "NonFiniteError", "RunInterrupted", "RunStats", "SimulationError", "run"]

log = logging.getLogger(__name__)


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
    partial : numpy.ndarray or None
        Structured array of the rows recorded before the failure (None when the run
        kept no rows in memory: they are in ``csv``).
    csv : Path or None
        The result file holding the same rows.
    rows : int
        Number of rows recorded.
    """

    def __init__(self, time: float, component: str, call: str, status: str,
                 messages: Sequence[str], partial: np.ndarray | None, csv: Path | None, rows: int = 0):
        self.time, self.component, self.call, self.status = time, component, call, status
        self.messages = list(messages)
        self.partial, self.csv, self.rows = partial, csv, rows
        super().__init__(self._text())

    def _text(self) -> str:
        log_text = ("; FMU log: " + " | ".join(self.messages[-10:])) if self.messages else ""
        return f"t={self.time:.9g}: FMU '{self.component}': {self.call} returned {self.status}{log_text}"


class NonFiniteError(SimulationError):
    """A value read from an FMU is nan or inf (e.g. an unstable model); ``variable`` names it."""

    def __init__(self, time: float, component: str, variable: str, value: float,
                 partial: np.ndarray | None, csv: Path | None, rows: int):
        self.variable, self.value = variable, value
        super().__init__(time, component, "fmi2GetReal", f"{value!r}", [], partial, csv, rows)

    def _text(self) -> str:
        kept = f"; {self.rows} rows kept in {self.csv}" if self.csv else ""
        return f"t={self.time:.9g}: FMU '{self.component}': {self.variable} = {self.value!r} (not finite){kept}"


class RunInterrupted(KeyboardInterrupt):
    """The run was stopped by SIGINT (Ctrl-C) or SIGTERM after the row at ``time``.

    ``signum`` is the signal; the rows are kept as in :class:`SimulationError`.
    """

    def __init__(self, time: float, rows: int, partial: np.ndarray | None, csv: Path | None,
                 signum: int = signal.SIGINT):
        self.time, self.rows, self.partial, self.csv, self.signum = time, rows, partial, csv, int(signum)
        where = f" in {csv}" if csv else ""
        how = "" if signum == signal.SIGINT else f" ({signal.Signals(signum).name})"
        super().__init__(f"interrupted{how} at t = {time:.9g}; {rows} rows kept{where}")


@dataclass(frozen=True)
class RunStats:
    """Timing of the last run (``fmu_time`` only when a :class:`CallTimer` was used)."""

    n_steps: int
    rows: int
    wall: float
    fmu_time: float | None


class CallTimer:
    """Call hook summing the time spent inside the hot-path FMI calls (for benchmarks).

    It passes the arguments through (``ctypes_args``), so it times the very calls of an
    untimed run (:data:`~ftcfmu.orchestration.fmi.CallHook`).
    """

    ctypes_args = True

    def __init__(self) -> None:
        self.total = 0.0

    def __call__(self, name: str, fn: Callable[..., int]) -> Callable[..., int]:
        pc = _time.perf_counter

        def timed(*args):
            t = pc()
            st = fn(*args)
            self.total += pc() - t
            return st
        return timed


_STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


@contextlib.contextmanager
def _stop_flag() -> Iterator[list[int]]:
    """``[0]`` that SIGINT or SIGTERM sets to the signal number for the duration.

    The loop then stops after its current row and the run cleans up; a second signal
    gets the previous handler (Ctrl-C twice raises KeyboardInterrupt at once).
    """
    flag = [0]
    if threading.current_thread() is not threading.main_thread():
        yield flag  # signals are only delivered to the main thread
        return

    def handler(signum, frame):
        flag[0] = signum
        for s, h in previous.items():
            signal.signal(s, h)

    previous = {s: signal.signal(s, handler) for s in _STOP_SIGNALS}
    try:
        yield flag
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


@contextlib.contextmanager
def _sys_path_kept() -> Iterator[None]:
    """Remove the ``sys.path`` entries added inside (pythonfmu FMUs add their resources folder)."""
    before = set(sys.path)
    try:
        yield
    finally:
        sys.path[:] = [p for p in sys.path if p in before]


class Master:
    """Run a checked system with fmpy (semantics: :mod:`ftcfmu.orchestration.schedule`).

    Parameters
    ----------
    system : System
        A loaded system (:func:`~ftcfmu.orchestration.system.load_system` reads files).
    algorithm : {"gauss-seidel", "jacobi"}, optional
        Overrides ``system.experiment.algorithm``.
    fmu_logging : bool
        ``loggingOn`` passed to ``fmi2Instantiate``; messages are collected per FMU
        (not printed) and attached to :class:`SimulationError`.

    Raises
    ------
    SystemFileError
        The system is invalid (see :func:`~ftcfmu.orchestration.checks.check_system`).
    """

    def __init__(self, system: System, algorithm: str | None = None, fmu_logging: bool = True):
        if not isinstance(system, System):
            raise TypeError(f"Master takes a loaded System, not {type(system).__name__} "
                            "(load files with ftcfmu.load_system)")
        if algorithm is not None:
            system = system.with_experiment(algorithm=algorithm)
        self.checked: CheckedSystem = check_system(system)
        #: Gauss-Seidel resolution order (indices into ``checked.components``)
        self.order: tuple[int, ...] = gauss_seidel_order(self.checked)
        #: each component's step in experiment steps (multi-rate; 1 = the experiment's step)
        self.multiples: tuple[int, ...] = system.multiples()
        self.system = system
        self.fmu_logging = fmu_logging
        self.stats: RunStats | None = None

    @property
    def columns(self) -> tuple[str, ...]:
        """Result column names after ``time``."""
        return self.checked.record

    # ------------------------------------------------------------------
    def run(self, out_csv: str | Path | None = None, *, keep_rows: bool = True, flush_every: int = 100,
            timed: bool = False, hook: Callable | None = None,
            progress: "RunProgress | None" = None, session: Session | None = None) -> np.ndarray:
        """Simulate; return the rows kept in memory as a structured array (``time`` + :attr:`columns`).

        Parameters
        ----------
        out_csv : path, optional
            CSV streamed during the run, ``flush_every`` rows per write.
        keep_rows : bool
            Keep every row in memory and return them (memory grows with the run);
            False returns an empty array with the same fields (the rows are in ``out_csv``).
        timed : bool
            Time the FMI calls of the loop (:attr:`stats` ``.fmu_time``) with a :class:`CallTimer`.
        hook : callable, optional
            ``hook(call_name, function) -> function`` applied once to each hot-path FMI function.
        progress : RunProgress, optional
            Told the run's start, every ``progress.every`` steps (from the loop; set by its
            ``start``) and its end (:mod:`~ftcfmu.orchestration.progress`).
        session : Session, optional
            Take the FMU instances from it and give them back reset at the end
            (:mod:`~ftcfmu.orchestration.session`); default: a private one, closed at the end.

        Raises
        ------
        SimulationError
            An FMU call failed, or (:class:`NonFiniteError`) a value turned nan/inf.
        RunInterrupted
            SIGINT or SIGTERM during the run (after the current row).
        """
        chk, exp = self.checked, self.system.experiment
        t0, h, n = exp.start, exp.step, exp.n_steps
        if timed and hook is None:
            hook = CallTimer()
        layout = build_layout(chk, self.order)
        values = np.zeros(max(len(layout.names), 1))  # the plans hold raw pointers into it
        texts = [b""] * len(values)  # the String entries' texts (schedule.TypedIO)
        types = layout.record_types
        # fault injection: a new injector per run (it holds state); None without faults
        faults = make_injector(self.system, {key: i for i, key in enumerate(layout.names)})
        csv = Path(out_csv) if out_csv is not None else None
        memory = ArrayRecorder(chk.record, layout.record_idx, n + 1, types, texts) if keep_rows else None
        recs: list[Recorder] = [memory] if memory is not None else []
        if csv is not None:  # created (truncated) before any FMU runs: never a stale file from another run
            recs.append(CsvRecorder(csv, chk.record, layout.record_idx, flush_every, types, texts))
        recorder = (recs[0] if len(recs) == 1 else Tee(*recs) if recs
                    else Recorder(chk.record, layout.record_idx))  # nothing kept: rows counted
        own = session is None
        if own:
            session = Session()
        instances: list[Instance] = []
        t = t0
        with _stop_flag() as stop, _sys_path_kept():
            try:
                for c in chk.components:
                    instances.append(session.acquire(c.name, c.fmu, c.md))
                self._initialize(instances, t0, exp.stop, faults)
                plans = build_plans(layout, chk, instances, values, hook, texts)
                if stop[0]:
                    raise LoopStop(t0)
                for p in plans:
                    p.instance.check("fmi2GetReal", p.get_real(*p.get_args))
                    if p.typed_get is not None:
                        p.typed_get()
                for p in plans:
                    if p.n_in:
                        p.in_view[:] = values[p.src_idx]
                        if faults is not None:
                            faults.apply(values, p.instance.name, 0)
                    if p.typed_gather is not None:
                        p.typed_gather()
                if exp.algorithm == "jacobi":
                    recorder.record(t0, values)  # row 0: the values after initialization
                    if (bad := first_non_finite(values)) is not None:
                        raise LoopStop(t0, bad_entry=bad)
                start = _time.perf_counter()
                if progress is not None:
                    progress.start(t0, h, n)
                run_loop(layout, plans, values, exp.algorithm, self.order, t0, h, n, recorder, stop, faults,
                         self.multiples, progress.update if progress is not None else None,
                         progress.every if progress is not None else 1)
                wall = _time.perf_counter() - start
                if progress is not None:
                    progress.update(n)  # the last row (the loop ticks only every few hundred)
                t = t0 + n * h
                for inst in instances:
                    inst.terminate()
                recorder.close()
                self.stats = RunStats(n, recorder.rows, wall, hook.total if isinstance(hook, CallTimer) else None)
            except (LoopStop, FmiCallError) as e:
                stopped = e if isinstance(e, LoopStop) else LoopStop(t, error=e)
                raise self._error(stopped, layout, values, recorder, memory, csv, stop[0]) from None
            finally:
                if progress is not None:
                    progress.close()
                recorder.close()
                if own:
                    session.close()  # frees the instances, removes the unpacked folders
                else:
                    session.release(instances)
        return memory.result() if memory is not None else ArrayRecorder(chk.record, layout.record_idx, 0,
                                                                        types, texts).result()

    @staticmethod
    def _error(stop: LoopStop, layout, values, recorder: Recorder, memory, csv, signum: int) -> Exception:
        recorder.flush()
        partial = memory.result() if memory is not None else None
        if stop.error is not None:
            inst = stop.error.instance
            return SimulationError(stop.time, inst.name, stop.error.call, stop.error.status,
                                   list(inst.messages), partial, csv, recorder.rows)
        if stop.bad_entry is not None:
            comp, var = layout.names[stop.bad_entry]
            return NonFiniteError(stop.time, comp, var, float(values[stop.bad_entry]), partial, csv, recorder.rows)
        return RunInterrupted(stop.time, recorder.rows, partial, csv, signum or signal.SIGINT)

    # ------------------------------------------------------------------
    def _initialize(self, instances: list[Instance], t0: float, stop: float,
                    faults: FaultInjector | None = None) -> None:
        chk = self.checked
        for inst, c in zip(instances, chk.components):
            if not inst.instantiated:  # a session's reused instance is reset, not new
                inst.instantiate(self.fmu_logging)
            inst.setup_experiment(t0, stop)
            for v, value in c.starts:
                inst.set_start(v.type, v.name, v.valueReference, value)
        for inst in instances:
            inst.enter_initialization_mode()
        by_name = {c.name: (inst, c) for inst, c in zip(instances, chk.components)}
        for conn in self.system.connections:
            (si, sc), (di, dc) = by_name[conn.src], by_name[conn.dst]
            sv, dv = sc.variables[conn.src_var], dc.variables[conn.dst_var]
            value = si.get(sv.type, [sv.valueReference])  # each type through its own call (checks' rules)
            if dv.type == "Real":
                value = [float(value[0])]  # Real <- Integer widens here
                if faults is not None:
                    value = [faults.apply_one(conn.dst, conn.dst_var, value[0], 0)]
            di.set(dv.type, [dv.valueReference], value)
        for inst in instances:
            inst.exit_initialization_mode()


def run(system: System, algorithm: str | None = None, out_dir: str | Path | None = None,
        *, csv_name: str = "results.csv", keep_rows: bool = True, flush_every: int = 100,
        fmu_logging: bool = True, progress: "RunProgress | None" = None,
        session: Session | None = None) -> np.ndarray:
    """Check and simulate a system.

    Parameters
    ----------
    system : System
        A loaded system (:func:`~ftcfmu.orchestration.system.load_system` reads a
        ``.toml`` system file or an ``.ssp``).
    algorithm : {"gauss-seidel", "jacobi"}, optional
        Overrides the system's experiment algorithm.
    out_dir : path, optional
        If given, ``out_dir/csv_name`` is streamed during the run.
    keep_rows : bool
        Keep every row in memory and return them (default).  With False the memory
        stays bounded whatever the run's length (the CLI does this) and an empty
        array with the same fields is returned.
    progress : RunProgress, optional
        A progress display (:mod:`~ftcfmu.orchestration.progress`; the CLI's bar).
    session : Session, optional
        FMU instances kept across runs (:mod:`~ftcfmu.orchestration.session`); default: a
        private one, closed at the end.

    Returns
    -------
    numpy.ndarray
        Structured array, field ``time`` then one ``"component.variable"`` field per
        recorded variable, ``N+1`` rows (see :mod:`~ftcfmu.orchestration.schedule`).

    Raises
    ------
    SystemFileError
        The system is invalid (raised before any FMU is instantiated).
    SimulationError
        An FMU failed or a value turned non-finite; ``.partial`` holds the rows kept.
    RunInterrupted
        SIGINT (Ctrl-C); the CSV keeps the rows recorded up to then.
    """
    master = Master(system, algorithm=algorithm, fmu_logging=fmu_logging)
    out_csv = Path(out_dir) / csv_name if out_dir is not None else None
    return master.run(out_csv=out_csv, keep_rows=keep_rows, flush_every=flush_every, progress=progress,
                      session=session)
