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
from typing import TYPE_CHECKING, Any, Callable, Iterator, Sequence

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

__all__ = ["BranchError", "CallTimer", "Master", "NonFiniteError", "RunInterrupted", "RunStats", "SimulationError", "run"]

log = logging.getLogger(__name__)


class BranchError(ValueError):
    """:meth:`Master.run_branches` cannot branch these systems (one line: what differs or what is missing)."""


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
        return self._run(out_csv=out_csv, keep_rows=keep_rows, flush_every=flush_every, timed=timed, hook=hook,
                         progress=progress, session=session)[0]

    def run_branches(self, k_branch: int, branches: Sequence[System], *,
                     session: Session | None = None) -> list["np.ndarray | SimulationError | None"]:
        """Run ``branches`` (systems that differ from this one in tunable parameters only) from a common prefix.

        This system runs once up to the loop's iteration ``k_branch`` (rows ``0 ..
        k_branch - 1``; the FMUs have stepped to ``t_k_branch``); every FMU's state is
        saved (``fmi2GetFMUstate``), and each branch restores it, sets the parameters in
        which it differs (``fmi2SetReal`` etc. of ``tunable`` parameters, legal between
        steps) and runs on to the stop.  Each branch's rows are those of its own run from
        ``t0`` *provided its differences act only after* ``t_k_branch`` (e.g. a fault whose
        onset is later): the caller's promise, which the master cannot check.

        Returns one entry per branch: its structured array of rows, the
        :class:`SimulationError` that stopped it (the next branch starts from the saved
        state again: FMI allows ``fmi2SetFMUstate`` after ``fmi2Error``), or None if it
        could not run (an FMU returned fmi2Fatal, so no state can be restored).

        Raises
        ------
        BranchError
            A branch differs in more than tunable parameters, an FMU cannot save its state,
            ``k_branch`` is not inside the run, or this system injects faults.
        RunInterrupted
            SIGINT or SIGTERM (the branches not finished are lost).
        """
        n = self.system.experiment.n_steps
        if not 0 < k_branch < n:
            raise BranchError(f"branch step {k_branch} must be in 1..{n - 1}")
        if self.system.faults:
            raise BranchError("a system with injected faults ([[faults]]) cannot branch: the injector holds state")
        for c in self.checked.components:
            if not c.md.coSimulation.canGetAndSetFMUstate:
                raise BranchError(f"component {c.name}: its FMU cannot get and set its state")
        diffs = [self._branch_starts(b) for b in branches]
        return self._run(out_csv=None, keep_rows=True, flush_every=100, timed=False, hook=None, progress=None,
                         session=session, branch=(k_branch, diffs))

    def _branch_starts(self, branch: System) -> list[tuple[int, Any, Any]]:
        """``(component index, variable, value)`` of each start value in which ``branch`` differs."""
        def shape(s: System) -> tuple:
            return (tuple((c.name, c.fmu, c.step) for c in s.components), s.connections, s.experiment,
                    s.record, s.faults)

        if shape(branch) != shape(self.system):
            raise BranchError(f"branch {branch.name}: components, connections, experiment or record differ "
                              "from the prefix system's (only tunable parameters may)")
        out = []
        for i, (a, b) in enumerate(zip(self.checked.components, check_system(branch).components)):
            mine = {v.name: value for v, value in a.starts}
            theirs = {v.name: (v, value) for v, value in b.starts}
            if mine.keys() != theirs.keys():
                name = sorted(mine.keys() ^ theirs.keys())[0]
                raise BranchError(f"branch {branch.name}: {a.name}.{name} is set in one system only")
            for name, (v, value) in theirs.items():
                if value == mine[name]:
                    continue
                if v.causality != "parameter" or v.variability != "tunable":
                    raise BranchError(f"branch {branch.name}: {a.name}.{name} differs and is not a tunable "
                                      f"parameter (causality={v.causality}, variability={v.variability})")
                out.append((i, v, value))
        return out

    def _run(self, *, out_csv, keep_rows, flush_every, timed, hook, progress, session, branch=None) -> list:
        """:meth:`run` (``branch`` None: a one-item list) or :meth:`run_branches` (``(k, starts per branch)``)."""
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
                if branch is None:
                    run_loop(layout, plans, values, exp.algorithm, self.order, t0, h, n, recorder, stop, faults,
                             self.multiples, progress.update if progress is not None else None,
                             progress.every if progress is not None else 1)
                else:
                    results = self._branches(branch, layout, plans, values, texts, memory, instances, stop)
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
        if branch is not None:
            return results
        return [memory.result() if memory is not None else ArrayRecorder(chk.record, layout.record_idx, 0,
                                                                         types, texts).result()]

    def _branches(self, branch, layout, plans, values, texts, memory, instances, stop) -> list:
        """The prefix, the saved states, then each branch (see :meth:`run_branches`)."""
        exp = self.system.experiment
        k_b, diffs = branch

        def loop(part: tuple[int, int | None]) -> None:
            run_loop(layout, plans, values, exp.algorithm, self.order, exp.start, exp.step, exp.n_steps, memory,
                     stop, None, self.multiples, part=part)

        loop((0, k_b))
        saved, saved_texts, rows = values.copy(), list(texts), memory.rows
        states = [inst.get_state() for inst in instances]
        out: list = []
        try:
            for j, starts in enumerate(diffs):
                if any(inst.fatal for inst in instances):
                    out.append(None)
                    continue
                try:
                    if j:
                        for inst, state in zip(instances, states):
                            inst.set_state(state)
                        values[:] = saved
                        texts[:] = saved_texts
                        memory.rewind(rows)
                    for i, v, value in starts:
                        instances[i].set_start(v.type, v.name, v.valueReference, value)
                    loop((k_b, None))
                    out.append(memory.result().copy())
                except (LoopStop, FmiCallError) as e:
                    stopped = e if isinstance(e, LoopStop) else LoopStop(exp.start + k_b * exp.step, error=e)
                    if stop[0]:
                        raise stopped from None
                    out.append(self._error(stopped, layout, values, memory, memory, None, 0))
        finally:
            for inst, state in zip(instances, states):
                if not inst.fatal:  # FMI: no call after fmi2Fatal
                    inst.free_state(state)
        return out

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
