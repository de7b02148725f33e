"""Cost of the FMI 3.0 types in the master's loop (a script, not a test).

Three instances of the native C FMI 3.0 fixture ``tests/fixtures/ftcfix_types3.c`` in a
chain a -> b -> c, Gauss-Seidel, h = 0.1 s: (1) Float64 connections only, three Float64s
recorded (the all-Float64 hot path); (2) a connection of every FMI 3.0 type (14 types,
a -> b and b -> c), every output recorded (84 columns: 18 of them Strings/Binaries, 12
64-bit integers), no rows kept; (3) the same writing the CSV.  Prints the CPU time per
macro step (best of ``--repeat``, thread CPU time) and the differences.

    python benchmarks/bench_types3.py [--steps 10000] [--repeat 5]
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ftcfmu.orchestration.master import Master  # noqa: E402
from ftcfmu.orchestration.system import System  # noqa: E402
from tests.fixtures.ftcfix_types3_build import build_types3  # noqa: E402

TAGS = ["f32", "f64", "i8", "u8", "i16", "u16", "i32", "u32", "i64", "u64", "bool", "str", "bin", "enum"]
EVERY_TYPE = [f"a.pn_{t} -> b.in_{t}" for t in TAGS] + [f"b.out_{t} -> c.in_{t}" for t in TAGS]
FLOAT64_ONLY = ["a.pn_f64 -> b.in_f64", "b.out_f64 -> c.in_f64"]


def system(fmu: Path, connections, record, steps: int) -> System:
    data = {"connections": connections, "experiment": {"stop": steps * 0.1, "step": 0.1},
            "components": {"a": {"fmu": str(fmu), "parameters": {"p_str": 'a,"b"\nc', "p_bin": "00ff"}},
                           "b": {"fmu": str(fmu)}, "c": {"fmu": str(fmu)}}}
    if record is not None:
        data["record"] = record
    return System.from_dict(data)


def cpu_per_step(s: System, repeat: int, csv: Path | None) -> float:
    m = Master(s)
    best = float("inf")
    for _ in range(repeat):
        t = time.thread_time()
        m.run(out_csv=csv, keep_rows=False)
        best = min(best, time.thread_time() - t)
    return best / s.experiment.n_steps


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=10000)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    with tempfile.TemporaryDirectory() as tmp:
        fmu = build_types3(Path(tmp))
        real = cpu_per_step(system(fmu, FLOAT64_ONLY, ["a.pn_f64", "b.out_f64", "c.out_f64"], args.steps),
                            args.repeat, None)
        typed = cpu_per_step(system(fmu, EVERY_TYPE, None, args.steps), args.repeat, None)
        typed_csv = cpu_per_step(system(fmu, EVERY_TYPE, None, args.steps), args.repeat, Path(tmp) / "r.csv")
    print(f"3 C FMI 3.0 FMUs, {args.steps} steps, CPU per macro step, best of {args.repeat}:")
    print(f"  Float64 connections only (3 recorded)      : {real * 1e6:8.2f} us")
    print(f"  every FMI 3.0 type (84 recorded)           : {typed * 1e6:8.2f} us  "
          f"(+{(typed - real) * 1e6:.2f} us for the typed blocks)")
    print(f"  every type, writing the CSV                : {typed_csv * 1e6:8.2f} us  "
          f"(+{(typed_csv - typed) * 1e6:.2f} us per row for the typed CSV)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
