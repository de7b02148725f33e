"""Command line interface ``ftcfmu``.

Subcommands::

    ftcfmu run --system FILE [--algorithm gauss-seidel|jacobi] [--out DIR] [--step S] [--stop T]
    ftcfmu run [case-study options]        # no --system: orchestration.case_study.main(rest)
    ftcfmu build [--out DIR]               # fmus.build.build_all(out_dir)
    ftcfmu export-ssp [--system FILE] [--out FILE]
    ftcfmu export-container [--system FILE] [--out FILE] [--algorithm ...]

Known errors (invalid system, failed simulation, missing file) print one line
on stderr and exit with status 2 (system) or 1 (simulation).
"""

from __future__ import annotations

import argparse
import importlib
import sys
import warnings
from pathlib import Path
from typing import Sequence

from .system import ALGORITHMS, SystemFileError

__all__ = ["main"]


def _default_system():
    mod = importlib.import_module("ftcfmu.orchestration.case_study")
    return mod.default_system()


def _load(path: str | None, step: float | None = None, stop: float | None = None):
    from .system import load_system
    if path is None:
        return _default_system()
    p = Path(path)
    if p.suffix.lower() == ".ssp" and (step is not None or stop is not None):
        from .ssp import load_ssp
        return load_ssp(p, step=step, stop=stop)
    system = load_system(p)
    changes = {k: v for k, v in (("step", step), ("stop", stop)) if v is not None}
    return system.with_experiment(**changes) if changes else system


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="ftcfmu", description="ftcfmu co-simulation tools")
    sub = ap.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="run a system file / .ssp, or the case study without --system")
    r.add_argument("--system", help="system file (.toml) or .ssp")
    r.add_argument("--algorithm", choices=ALGORITHMS)
    r.add_argument("--out", default="out", help="output directory (default: out/)")
    r.add_argument("--step", type=float, help="override the communication step")
    r.add_argument("--stop", type=float, help="override the stop time")
    b = sub.add_parser("build", help="build the project FMUs")
    b.add_argument("--out", default=None, help="output directory")
    e = sub.add_parser("export-ssp", help="export a system as SSP 1.0")
    e.add_argument("--system", help="system file (default: the case-study system)")
    e.add_argument("--out", default="out/system.ssp")
    c = sub.add_parser("export-container", help="pack a system into one FMU")
    c.add_argument("--system", help="system file (default: the case-study system)")
    c.add_argument("--out", default="out/system.fmu")
    c.add_argument("--algorithm", choices=ALGORITHMS)
    return ap


def _main(argv: Sequence[str] | None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ap = _parser()
    if argv[:1] == ["run"] and not any(a == "--system" or a.startswith("--system=") for a in argv):
        mod = importlib.import_module("ftcfmu.orchestration.case_study")
        return int(mod.main(argv[1:]) or 0)
    args = ap.parse_args(argv)
    if args.command == "run":
        from .master import run
        system = _load(args.system, args.step, args.stop)
        out = Path(args.out)
        res = run(system, algorithm=args.algorithm, out_dir=out)
        print(f"{len(res)} rows, {len(res.dtype.names) - 1} variables -> {out / 'results.csv'}")
    elif args.command == "build":
        mod = importlib.import_module("ftcfmu.fmus.build")
        result = mod.build_all(args.out) if args.out is not None else mod.build_all()
        if result is not None:
            print(result)
    elif args.command == "export-ssp":
        from .ssp import export_ssp
        print(export_ssp(_load(args.system), args.out))
    elif args.command == "export-container":
        from .container import export_container
        print(export_container(_load(args.system), args.out, algorithm=args.algorithm))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``ftcfmu``; returns the exit status."""
    with warnings.catch_warnings():
        warnings.simplefilter("default")
        warnings.showwarning = lambda m, *a, **k: print(f"ftcfmu: warning: {m}", file=sys.stderr)
        return _guarded(argv)


def _guarded(argv: Sequence[str] | None) -> int:
    from .master import SimulationError

    try:
        return _main(argv)
    except SystemFileError as e:
        print(f"ftcfmu: error: {e}", file=sys.stderr)
        return 2
    except SimulationError as e:
        print(f"ftcfmu: simulation failed: {e}", file=sys.stderr)
        return 1
    except (FileNotFoundError, ModuleNotFoundError) as e:
        print(f"ftcfmu: error: {e}", file=sys.stderr)
        return 2


def entry() -> None:  # pragma: no cover - console script
    """Console entry point: exit with the status of :func:`main`.

    (The former ``os._exit`` dodge of pythonfmu 0.7.0's exit crash is gone: the
    FMUs now carry ftcfmu's own wrapper, which never finalizes Python.)
    """
    sys.exit(main())


if __name__ == "__main__":  # pragma: no cover
    entry()
