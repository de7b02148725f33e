"""Benchmark the co-simulation master (a script, not a test).

Prints, for a system: wall time per macro step of our master (untimed run),
the FMUs' own time per step (every fmi2SetReal/DoStep/GetReal call timed in a
second run), the master overhead ``wall - fmu`` and its ratio to the FMU time
(target < 25 %), and libcosimpy's wall time per step on the exported .ssp.

    python benchmarks/bench_master.py --system SYSTEM.toml [--algorithm jacobi] [--repeat 5]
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
from ftcfmu.orchestration.ssp import export_ssp, run_ssp_libcosim  # noqa: E402
from ftcfmu.orchestration.system import load_system  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--system", required=True, help="system file (.toml) or .ssp")
    ap.add_argument("--algorithm", choices=["gauss-seidel", "jacobi"])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--no-libcosim", action="store_true")
    ap.add_argument("--core", action="store_true",
                    help="also time the paper scenario in-process on the core library (no FMI)")
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    m = Master(load_system(args.system), algorithm=args.algorithm)
    exp = m.system.experiment
    n = exp.n_steps
    walls, fmus = [], []
    for _ in range(args.repeat):
        m.run()
        walls.append(m.stats.wall)
        m.run(timed=True)
        fmus.append(m.stats.fmu_time)
    wall, fmu = min(walls) / n, min(fmus) / n
    over = wall - fmu
    print(f"system {m.system.name}: {len(m.checked.components)} FMUs, {n} steps, "
          f"{exp.algorithm}, {len(m.columns)} recorded variables")
    print(f"master wall / step      : {wall * 1e6:9.2f} us")
    print(f"FMU calls / step        : {fmu * 1e6:9.2f} us")
    print(f"master overhead / step  : {over * 1e6:9.2f} us  ({100 * over / fmu:.1f} % of FMU time, target < 25 %)")
    if not args.no_libcosim:
        with tempfile.TemporaryDirectory() as d:
            ssp = export_ssp(m.system, Path(d) / "bench.ssp")
            names = list(m.columns)
            best = float("inf")
            for _ in range(max(1, args.repeat // 2)):
                t = time.perf_counter()
                run_ssp_libcosim(ssp, exp.stop - exp.start, exp.step, names)
                best = min(best, time.perf_counter() - t)
        print(f"libcosimpy wall / step  : {best / n * 1e6:9.2f} us  (incl. load and per-step "
              f"last-value reads of {len(names)} variables from Python)")
        print(f"libcosimpy / our master : {best / n / wall:9.2f} x  (target >= 3)")
    if args.core:
        from ftcfmu.components.closed_loop import paper_closed_loop

        best = float("inf")
        for _ in range(max(1, args.repeat // 2)):
            t = time.perf_counter()
            paper_closed_loop(7.0, h=1e-3)
            best = min(best, time.perf_counter() - t)
        core = best / 7000
        print(f"core loop, no FMI / step: {core * 1e6:9.2f} us  (paper scenario; our master is "
              f"{wall / core:.2f} x that)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
