"""Cost of the non-Real FMI types in the master's loop (a script, not a test).

Three instances of the native C fixture ``tests/fixtures/ftcfix_types.c`` in a chain
a -> b -> c, Gauss-Seidel, h = 0.1 s: (1) Real connections only, three Reals recorded;
(2) a connection of every type (Real, Integer, Boolean, String, Enumeration, and an
Integer -> Real widening), every output recorded (30 columns, 6 of them Strings), no
rows kept; (3) the same writing the CSV.  Prints the CPU time per macro step of the
whole run (best of ``--repeat``; thread CPU time, less sensitive to other processes'
load than wall time) and the difference (2) - (1), i.e. the typed blocks' cost.

    python benchmarks/bench_types.py [--steps 10000] [--repeat 5]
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
from tests.fixtures.build import HERE, build_c_fixture  # noqa: E402

EVERY_TYPE = ["a.count -> b.i_in", "a.odd -> b.b_in", "a.label -> b.s_in", "a.phase -> b.e_in",
              "a.r_count -> b.r_in", "b.i_out -> c.i_in", "b.b_out -> c.b_in", "b.s_out -> c.s_in",
              "b.e_out -> c.e_in", "a.count -> c.r_in"]
REAL_ONLY = ["a.r_count -> b.r_in", "b.r_out -> c.r_in"]


def system(fmu: Path, connections, record, steps: int) -> System:
    data = {"connections": connections, "experiment": {"stop": steps * 0.1, "step": 0.1},
            "components": {"a": {"fmu": str(fmu), "parameters": {"p_str": 'a,"b"\nc', "p_int": 3}},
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
        fmu = build_c_fixture("ftcfix_types", Path(tmp), (HERE / "ftcfix_types.xml").read_text())
        real = cpu_per_step(system(fmu, REAL_ONLY, ["a.r_count", "b.r_out", "c.r_out"], args.steps),
                            args.repeat, None)
        typed = cpu_per_step(system(fmu, EVERY_TYPE, None, args.steps), args.repeat, None)
        typed_csv = cpu_per_step(system(fmu, EVERY_TYPE, None, args.steps), args.repeat, Path(tmp) / "r.csv")
    print(f"3 C FMUs, {args.steps} steps, CPU per macro step, best of {args.repeat}:")
    print(f"  Real connections only (3 recorded)         : {real * 1e6:8.2f} us")
    print(f"  every type (30 recorded, 6 Strings)        : {typed * 1e6:8.2f} us  "
          f"(+{(typed - real) * 1e6:.2f} us: 18 typed gets and 6 typed sets per step)")
    print(f"  every type, writing the CSV                : {typed_csv * 1e6:8.2f} us  "
          f"(+{(typed_csv - typed) * 1e6:.2f} us per row for the typed CSV)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
