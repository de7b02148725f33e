"""Per-FMU cost of one ``setReal + doStep + getReal`` cycle under fmpy (a script, not a test).

Each FMU is driven alone with the inputs the in-process core loop
(:func:`ftcfmu.components.closed_loop.paper_closed_loop`, paper scenario, h = 1 ms)
gives it, in three phases of the scenario:

* ``healthy``: 1..2 s (disturbance on, no fault yet);
* ``faulty``: 3..6 s of the run without accommodation (fault detected, gamma estimated);
* ``accommodated``: 3..6 s of the full architecture (reconfigured gains recomputed on line).

One cycle is one batched ``fmi2SetReal`` of every input, one ``fmi2DoStep`` and one
batched ``fmi2GetReal`` of every Real output, on fmpy's typed ``fmi2*`` functions with
value-reference and value arrays built once.  The figure is the best of 3 repeats of
3000 cycles; a phase shorter than 3000 steps restarts from its FMU state
(``fmi2SetFMUstate``, untimed) whenever it runs out.  A minimal pythonfmu FMU doing one
4x4 numpy step with 2 inputs and 10 outputs (stock ``Fmi2Slave`` accessors) is the
floor: what pythonfmu's wrapper costs per cycle before any model code.

The same table is printed for the three FMUs built with pythonfmu's stock binary
(``FTCFMU_WRAPPER=stock``: three Python calls per cycle, ``set_real``, ``do_step``,
``get_real``) next to ftcfmu's wrapper (inputs and outputs through the slave's I/O
buffer in C, one Python call per cycle: ``_ftcfmu_step``), and for a minimal
``FtcSlave`` (the same 4x4 step as ``Minimal``) built with ftcfmu's wrapper: the
new floor.  ``--no-stock`` skips the stock builds.

A second table times the same cycles on the slave's Python object itself
(``set_real``, ``do_step``, ``get_real`` called directly, no FMI wrapper, no
fmpy): the FMU's own code.  The difference between the two tables is what the
wrapper and fmpy add.  A third table times what ftcfmu's wrapper runs in Python
per cycle: the inputs written into the slave's I/O buffer and one
``_ftcfmu_step(t, h)``; the first table minus this one is fmpy's ctypes calls plus
the wrapper's C (GIL, the call), printed for ``MinimalFtc``.

    python benchmarks/bench_fmus.py [--fmus DIR] [--repeat 3] [--cycles 3000] [--cpu] [--no-stock]

``--fmus`` defaults to a fresh build into a temporary directory.  ``--cpu`` times
with the process's CPU clock instead of the wall clock: steadier on a shared,
loaded machine (the wrapper and the FMUs run in this process, so their work
counts; time spent waiting for a core does not).
"""
from __future__ import annotations

import argparse
import ctypes
import os
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import numpy as np

H = 1e-3

MINIMAL = textwrap.dedent('''
    import numpy as np
    from pythonfmu import Fmi2Causality, Fmi2Slave, Real


    class Minimal(Fmi2Slave):
        """x+ = A x + B u, outputs y = x (4) and 6 more entries of [x, u, x]."""

        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            self.A = np.eye(4) * 0.99
            self.B = np.ones((4, 2)) * 1e-3
            self.x = np.zeros(4)
            self.u = np.zeros(2)
            for k in range(2):
                self.register_variable(Real(f"u[{k + 1}]", causality=Fmi2Causality.input,
                                            getter=lambda k=k: self.u[k],
                                            setter=lambda v, k=k: self.u.__setitem__(k, v)))
            for k in range(10):
                self.register_variable(Real(f"y[{k + 1}]", causality=Fmi2Causality.output,
                                            getter=lambda k=k: self.x[k % 4]))

        def do_step(self, current_time, step_size):
            self.x = self.A @ self.x + self.B @ self.u
            return True
''')


MINIMAL_FTC = textwrap.dedent('''
    import numpy as np
    from ftcfmu.fmus.fmi_support import FtcSlave, real_vector


    class MinimalFtc(FtcSlave):
        """Minimal's model on FtcSlave: x+ = A x + B u, y = 10 entries of [x, x, x] (one I/O buffer)."""

        state_attributes = ("x", "A", "B")

        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            self.A = np.eye(4) * 0.99
            self.B = np.ones((4, 2)) * 1e-3
            self.x = np.zeros(4)
            self.u = np.zeros(2)
            self.y = np.zeros(10)
            real_vector(self, "u", "u", causality="input")
            real_vector(self, "y", "y", causality="output", depends_on=())
            self.bind_buffer()

        def do_step(self, current_time, step_size):
            self.x = self.A @ self.x + self.B @ self.u
            self.y[:] = self.x[np.arange(10) % 4]
            return True
''')


def build_minimal_ftc(out: Path) -> Path:
    """Build the minimal FtcSlave with ftcfmu's build (and wrapper)."""
    from ftcfmu.fmus.build import build_fmu

    src = out / "minimal_ftc_src"
    src.mkdir(parents=True, exist_ok=True)
    (src / "ftcbench_minimal_ftc.py").write_text(MINIMAL_FTC)
    return build_fmu(src / "ftcbench_minimal_ftc.py", out, validate=False)


def build_stock(out: Path) -> dict[str, Path]:
    """The three FMUs with pythonfmu's stock binary (``FTCFMU_WRAPPER=stock``)."""
    from ftcfmu.fmus.build import build_all

    old = os.environ.get("FTCFMU_WRAPPER")
    os.environ["FTCFMU_WRAPPER"] = "stock"
    try:
        return {p.stem: p for p in build_all(out)}
    finally:
        if old is None:
            del os.environ["FTCFMU_WRAPPER"]
        else:
            os.environ["FTCFMU_WRAPPER"] = old


def build_minimal(out: Path) -> Path:
    """Build the floor-reference FMU in a child interpreter (pythonfmu must not run here first)."""
    src = out / "minimal_src"
    src.mkdir(parents=True, exist_ok=True)
    (src / "ftcbench_minimal.py").write_text(MINIMAL)
    subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f", str(src / "ftcbench_minimal.py"),
                    "-d", str(out)], check=True, capture_output=True, cwd=src)
    return out / "Minimal.fmu"


def loop_inputs() -> dict[str, dict[str, np.ndarray]]:
    """Per variant, the core loop's signals named as the FMU inputs see them (row k = t_k)."""
    from ftcfmu.components.closed_loop import paper_closed_loop

    out = {}
    for variant, activation in (("faulty", "never"), ("accommodated", "settled")):
        r, _ = paper_closed_loop(7.0, h=H, activation=activation)
        prev = lambda a: np.vstack([np.zeros((1, a.shape[1])), a[:-1]])  # noqa: E731 diagnoser outputs of k-1
        out[variant] = {"VtolPlant": r.u,
                        "UioBank": np.hstack([r.y, r.u]),
                        "PimController": np.hstack([r.xhat, prev(r.gamma_hat), prev(r.alarms), r.gamma]),
                        "Minimal": r.u, "MinimalFtc": r.u}
    return out


INPUTS = {"VtolPlant": ["u[1]", "u[2]"],
          "UioBank": [f"y[{i}]" for i in range(1, 5)] + ["u[1]", "u[2]"],
          "PimController": ([f"x_hat[{i}]" for i in range(1, 5)] + ["gamma_hat[1]", "gamma_hat[2]"]
                            + ["alarm[1]", "alarm[2]", "gamma_true[1]", "gamma_true[2]"]),
          "Minimal": ["u[1]", "u[2]"], "MinimalFtc": ["u[1]", "u[2]"]}
PHASES = (("healthy", "faulty", 1000, 2000), ("faulty", "faulty", 3000, 6000),
          ("accommodated", "accommodated", 3000, 6000))


class Driven:
    """One instantiated FMU with its batched input/output value-reference arrays."""

    def __init__(self, fmu: Path, unzip: Path, name: str):
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave, fmi2Real, fmi2ValueReference

        d = extract(str(fmu), unzipdir=str(unzip / name))
        md = read_model_description(d)
        vr = {v.name: v.valueReference for v in md.modelVariables}
        outs = [v.valueReference for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
        self.s = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier=md.coSimulation.modelIdentifier,
                           instanceName=name)
        self.s.instantiate(loggingOn=False)
        self.s.setupExperiment(startTime=0.0)
        self.s.enterInitializationMode()
        self.s.exitInitializationMode()
        ins = [vr[n] for n in INPUTS[name]]
        self.n_in, self.n_out = len(ins), len(outs)
        self.in_vr = (fmi2ValueReference * self.n_in)(*ins)
        self.out_vr = (fmi2ValueReference * self.n_out)(*outs)
        self.in_val = (fmi2Real * self.n_in)()
        self.out_val = (fmi2Real * self.n_out)()
        self.can_state = md.coSimulation.canGetAndSetFMUstate

    def cycle(self, row: np.ndarray, k: int) -> None:
        s = self.s
        ctypes.memmove(self.in_val, row.ctypes.data, 8 * self.n_in)
        s.fmi2SetReal(s.component, self.in_vr, self.n_in, self.in_val)
        s.fmi2DoStep(s.component, k * H, H, 1)
        s.fmi2GetReal(s.component, self.out_vr, self.n_out, self.out_val)

    def close(self) -> None:
        self.s.terminate()
        self.s.freeInstance()


CLOCK = time.perf_counter


def time_phase(fmu, u: np.ndarray, k0: int, k1: int, repeat: int, cycles: int) -> float:
    """Best over ``repeat`` of the mean cycle time (s) over ``cycles`` cycles of steps k0..k1."""
    u = np.ascontiguousarray(u, dtype=float)
    for k in range(k0):  # reach the phase (untimed)
        fmu.cycle(u[k], k)
    in_process = isinstance(fmu, (InProcess, InProcessStep))
    if not fmu.can_state:
        state = None
    else:
        state = fmu.s._get_fmu_state() if in_process else fmu.s.getFMUstate()
    best = np.inf
    for _ in range(repeat):
        total, done = 0.0, 0
        while done < cycles:
            if state is not None:
                fmu.s._set_fmu_state(state) if in_process else fmu.s.setFMUstate(state)
            n = min(cycles - done, k1 - k0) if state is not None else cycles  # no state: run on
            t = CLOCK()
            for k in range(k0, k0 + n):
                fmu.cycle(u[k], k)
            total += CLOCK() - t
            done += n
        best = min(best, total / done)
    return best


def _initialised(cls: type, instance_name: str):
    """A slave object of ``cls`` through setup and initialisation (t0 = 0)."""
    s = cls(instance_name=instance_name)
    s.setup_experiment(0.0, None, None)
    s.enter_initialization_mode()
    s.exit_initialization_mode()
    return s


class InProcess:
    """A slave class instantiated in this process and driven through its Python methods."""

    def __init__(self, cls: type, name: str):
        from pythonfmu.enums import Fmi2Causality
        from pythonfmu.variables import Real

        self.s = _initialised(cls, f"{name}_py")
        vr = {v.name: r for r, v in self.s.vars.items()}
        self.in_vr = [vr[n] for n in INPUTS[name]]
        self.out_vr = [r for r, v in self.s.vars.items() if v.causality == Fmi2Causality.output and isinstance(v, Real)]
        self.can_state = hasattr(self.s, "_ftcfmu_registry")

    def cycle(self, row: np.ndarray, k: int) -> None:
        self.s.set_real(self.in_vr, row.tolist())
        self.s.do_step(k * H, H)
        self.s.get_real(self.out_vr)


class InProcessStep:
    """A slave driven as ftcfmu's wrapper drives it: inputs into its I/O buffer, one ``_ftcfmu_step``."""

    def __init__(self, cls: type, name: str):
        self.s = _initialised(cls, f"{name}_step")
        vr = {v.name: r for r, v in self.s.vars.items()}
        self.idx = np.array([self.s._buf_index[vr[n]] for n in INPUTS[name]])
        self.buf, self.step = self.s._buf, self.s._ftcfmu_step
        self.can_state = True

    def cycle(self, row: np.ndarray, k: int) -> None:
        self.buf[self.idx] = row  # what fmi2SetReal does in C
        self.step(k * H, H)  # fmi2DoStep's one Python call; fmi2GetReal then reads the buffer in C


def _fmu_classes() -> dict[str, type]:
    from ftcfmu.fmus.ftcfmu_pim_controller import PimController
    from ftcfmu.fmus.ftcfmu_uio_bank import UioBank
    from ftcfmu.fmus.ftcfmu_vtol_plant import VtolPlant

    return {"VtolPlant": VtolPlant, "UioBank": UioBank, "PimController": PimController}


def _class_of(source: str, name: str) -> type:
    """The class ``name`` that the script ``source`` defines."""
    ns: dict = {}
    exec(compile(source, name.lower(), "exec"), ns)
    return ns[name]


def python_classes() -> dict[str, type]:
    """The three FMUs' slave classes and Minimal (stock accessors), for the object table."""
    return {**_fmu_classes(), "Minimal": _class_of(MINIMAL, "Minimal")}


def ftc_classes() -> dict[str, type]:
    """The FtcSlave classes (the three FMUs and MinimalFtc), for :class:`InProcessStep`."""
    return {**_fmu_classes(), "MinimalFtc": _class_of(MINIMAL_FTC, "MinimalFtc")}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fmus", type=Path, help="directory with the three built FMUs (default: build now)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--cycles", type=int, default=3000)
    ap.add_argument("--cpu", action="store_true", help="time with the process CPU clock (shared machines)")
    ap.add_argument("--no-stock", action="store_true", help="skip the stock-binary rows")
    args = ap.parse_args(argv)
    global CLOCK
    CLOCK = time.process_time if args.cpu else time.perf_counter
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        if args.fmus is None:
            from ftcfmu.fmus.build import build_all

            args.fmus = tmp / "fmus"
            build_all(args.fmus)
        rows = [(n, n, args.fmus / f"{n}.fmu") for n in ("VtolPlant", "UioBank", "PimController")]
        if not args.no_stock:
            stock = build_stock(tmp / "stock")
            rows = [r for n, _, p in rows for r in ((n, n, p), (f"{n} stock", n, stock[n]))]
        rows += [("Minimal stock", "Minimal", build_minimal(tmp / "minimal")),
                 ("MinimalFtc", "MinimalFtc", build_minimal_ftc(tmp / "minimal_ftc"))]
        inputs = loop_inputs()
        print(f"us per setReal + doStep + getReal cycle (best of {args.repeat} x {args.cycles} cycles, "
              f"batched value references, {'CPU' if args.cpu else 'wall'} clock)")
        print(f"{'FMU':<22}" + "".join(f"{p[0]:>14}" for p in PHASES))
        fmpy_cells = {}
        for label, name, path in rows:
            cells = []
            for phase, variant, k0, k1 in PHASES:
                fmu = Driven(path, tmp / "unzip" / label.replace(" ", "_") / phase, name)
                try:
                    cells.append(time_phase(fmu, inputs[variant][name], k0, k1, args.repeat, args.cycles))
                finally:
                    fmu.close()
            fmpy_cells[label] = cells
            print(f"{label:<22}" + "".join(f"{1e6 * c:>14.1f}" for c in cells), flush=True)
        print("(stock: pythonfmu's binary, 3 Python calls per cycle; the others: ftcfmu's wrapper, 1 call.\n"
              " Minimal: one 4x4 numpy step, 2 inputs, 10 outputs: the floor of each protocol)")
        print("\nthe same cycles on the slave's Python object (set_real, do_step, get_real; no wrapper, no fmpy)")
        print(f"{'FMU':<22}" + "".join(f"{p[0]:>14}" for p in PHASES))
        for name, cls in python_classes().items():
            cells = [time_phase(InProcess(cls, name), inputs[variant][name], k0, k1, args.repeat, args.cycles)
                     for _, variant, k0, k1 in PHASES]
            print(f"{name:<22}" + "".join(f"{1e6 * c:>14.1f}" for c in cells), flush=True)
        print("\nwhat ftcfmu's wrapper runs in Python per cycle (inputs into the I/O buffer, one _ftcfmu_step)")
        print(f"{'FMU':<22}" + "".join(f"{p[0]:>14}" for p in PHASES))
        step_cells = {}
        for name, cls in ftc_classes().items():
            step_cells[name] = [time_phase(InProcessStep(cls, name), inputs[variant][name], k0, k1, args.repeat,
                                           args.cycles) for _, variant, k0, k1 in PHASES]
            print(f"{name:<22}" + "".join(f"{1e6 * c:>14.1f}" for c in step_cells[name]), flush=True)
        share = [1e6 * (a - b) for a, b in zip(fmpy_cells["MinimalFtc"], step_cells["MinimalFtc"])]
        print("fmpy + wrapper per cycle (MinimalFtc: first table minus this one): "
              + " / ".join(f"{c:.1f}" for c in share) + " us")
    if not args.no_stock:  # pythonfmu's stock binary can crash at interpreter exit (issue 16): skip it
        sys.stdout.flush()
        os._exit(0)
    return 0


if __name__ == "__main__":
    sys.exit(main())
