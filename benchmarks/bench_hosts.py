"""Exit crashes and per-cycle cost of the FMUs in a C host and under fmpy (a script, not a test).

Builds the three FMUs (and the build-infrastructure toy) with ftcfmu's wrapper
and, with ``--stock``, with pythonfmu 0.7.0's stock binary too, then prints:

- crashes (non-zero exit status) in ``--runs`` runs of the C host
  ``tests/hosts/fmi2_host.c`` per FMU (RTLD_LOCAL, no LD_PRELOAD, no
  PYTHONPATH; the stock binary gets LD_PRELOAD + PYTHONPATH, its documented
  recipe) and of the three in the closed loop;
- crashes in ``--runs`` runs of a plain fmpy script that loads the three,
  steps them and exits normally (no ``os._exit``);
- crashes in ``--ecos-runs`` runs of the ecos CLI (ecospy's ``ecos simulate``,
  a C++ host, parallel by default) on our exported ``.ssp`` (1 s of the paper
  scenario);
- per-cycle cost of ``fmi2SetReal + fmi2DoStep + fmi2GetReal`` under fmpy with
  batched value references (raw ctypes calls, as the master makes them), best
  of 3 x 3000 cycles, each measurement in its own process, best of
  ``--speed-rounds`` processes.

    python benchmarks/bench_hosts.py [--runs 100] [--ecos-runs 20] [--stock] [--no-crash] [--no-speed]

With ``--fmi-version 3`` it builds the FMI 3.0 variants (ftcfmu's FMI 3.0 wrapper; with
``--stock`` also pythonfmu3's stock binary) and prints the exit crashes in ``--runs`` runs
of the FMI 3.0 C host ``tests/hosts/fmi3_host.c`` per FMU (RTLD_LOCAL, no LD_PRELOAD, no
PYTHONPATH; the stock binary also with LD_PRELOAD + PYTHONPATH) and of a plain fmpy
(FMU3Slave) script loading the three and exiting normally, and of the ecos CLI on their
``.ssp`` (``--ecos-runs``).

    python benchmarks/bench_hosts.py --fmi-version 3 [--runs 100] [--stock]
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests" / "hosts"))

from c_host import compile_host, loop_program, run_c_host, single_program  # noqa: E402

NAMES = ("VtolPlant", "UioBank", "PimController")

_FMPY_EXIT = r"""
import sys
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
slaves = []
for path in sys.argv[1:]:
    md = read_model_description(path)
    s = FMU2Slave(guid=md.guid, unzipDirectory=extract(path),
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName=md.modelName)
    s.instantiate(); s.setupExperiment(startTime=0.0)
    s.enterInitializationMode(); s.exitInitializationMode()
    slaves.append(s)
for k in range(20):
    for s in slaves:
        s.doStep(currentCommunicationPoint=k * 1e-3, communicationStepSize=1e-3)
for s in slaves:
    s.terminate(); s.freeInstance()
"""

_FMPY_CYCLE = r"""
import ctypes, os, sys, time
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
path = sys.argv[1]
md = read_model_description(path)
vr = {v.name: v.valueReference for v in md.modelVariables}
ins = [v.valueReference for v in md.modelVariables if v.causality == "input" and v.type == "Real"]
outs = [v.valueReference for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
s = FMU2Slave(guid=md.guid, unzipDirectory=extract(path),
              modelIdentifier=md.coSimulation.modelIdentifier, instanceName="bench")
s.instantiate(); s.setupExperiment(startTime=0.0)
s.enterInitializationMode(); s.exitInitializationMode()
in_vr = (ctypes.c_uint * len(ins))(*ins); in_v = (ctypes.c_double * len(ins))(*[0.1] * len(ins))
out_vr = (ctypes.c_uint * len(outs))(*outs); out_v = (ctypes.c_double * len(outs))()
c, set_real, do_step, get_real = s.component, s.fmi2SetReal, s.fmi2DoStep, s.fmi2GetReal
ni, no = len(ins), len(outs)
best = cpu = float("inf"); k = 0; h = 1e-3
for _ in range(3):
    t0, c0 = time.perf_counter(), time.thread_time()
    for _ in range(3000):
        set_real(c, in_vr, ni, in_v)
        do_step(c, k * h, h, 1)
        get_real(c, out_vr, no, out_v)
        k += 1
    best = min(best, (time.perf_counter() - t0) / 3000)
    cpu = min(cpu, (time.thread_time() - c0) / 3000)
s.terminate(); s.freeInstance()
print(f"{best * 1e6:.2f} {ni} {no} {cpu * 1e6:.2f}")
sys.stdout.flush()
os._exit(0)  # the stock binary's exit crash must not spoil the timing run
"""


def _build(out: Path, stock: bool) -> dict[str, Path]:
    env = dict(os.environ, FTCFMU_WRAPPER="stock" if stock else "ftcfmu")
    code = ("import sys, json; from pathlib import Path; from ftcfmu.fmus.build import build_all, build_fmu; "
            "out = Path(sys.argv[1]); ps = build_all(out); "
            "toy = Path(sys.argv[2]); ps.append(build_fmu(toy / 'ftctoy_gain.py', out, "
            "core_package=toy / 'ftctoy_core')); print(json.dumps({p.stem: str(p) for p in ps}))")
    proc = subprocess.run([sys.executable, "-c", code, str(out), str(REPO / "tests" / "fmus" / "toy")],
                          env=env, capture_output=True, text=True, check=True)
    import json
    return {k: Path(v) for k, v in json.loads(proc.stdout.strip().splitlines()[-1]).items()}


def _stock_env() -> dict:
    import site
    import sysconfig
    lib = Path(sysconfig.get_config_var("LIBDIR"), sysconfig.get_config_var("INSTSONAME"))
    return {"LD_PRELOAD": str(lib), "PYTHONPATH": os.pathsep.join(site.getsitepackages())}


def _ecos_crashes(fmus: dict[str, Path], work: Path, runs: int, env: dict | None) -> tuple[int, dict]:
    import shutil
    import stat

    import ecospy
    from ftcfmu.orchestration.case_study import Scenario, scenario_system
    from ftcfmu.orchestration.ssp import export_ssp
    work.mkdir()
    exe = work / "ecos"
    shutil.copy(Path(ecospy.__file__).parent / "binaries" / "ecos", exe)
    exe.chmod(exe.stat().st_mode | stat.S_IXUSR)
    system = scenario_system(Scenario(stop=1.0, algorithm="jacobi"), "accommodated", fmus["VtolPlant"].parent)
    ssp = export_ssp(system, work / "vtol.ssp")
    base = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "LD_PRELOAD", "VIRTUAL_ENV")}
    base.update(env or {})
    return _crashes(runs, lambda: subprocess.run(
        [str(exe), "simulate", "--path", ssp.name, "--stopTime", "1", "--stepSize", "0.001", "--noCsv",
         "-l", "err"], cwd=work, env=base, capture_output=True).returncode)


_FMPY3_EXIT = r"""
import sys
from fmpy import extract, read_model_description
from fmpy.fmi3 import FMU3Slave
slaves = []
for path in sys.argv[1:]:
    md = read_model_description(path)
    s = FMU3Slave(guid=md.guid, unzipDirectory=extract(path),
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName=md.modelName)
    s.instantiate()
    s.enterInitializationMode(startTime=0.0); s.exitInitializationMode()
    slaves.append(s)
for k in range(20):
    for s in slaves:
        s.doStep(currentCommunicationPoint=k * 1e-3, communicationStepSize=1e-3)
for s in slaves:
    s.terminate(); s.freeInstance()
"""


def _fmi3(args) -> int:
    """Exit crashes of the FMI 3.0 FMUs in the FMI 3.0 C host and under fmpy (ftcfmu wrapper; --stock too)."""
    import json
    import shutil
    import zipfile

    from fmpy import read_model_description
    cc = shutil.which(os.environ.get("CC") or "cc") or shutil.which("gcc")
    variants = ["ftcfmu"] + (["stock"] if args.stock else [])
    with tempfile.TemporaryDirectory(prefix="bench_hosts3_") as tmp:
        tmp = Path(tmp)
        exe = tmp / "fmi3_host"
        subprocess.run([cc, "-O1", "-std=c11", "-Wall", "-o", str(exe), str(REPO / "tests" / "hosts" / "fmi3_host.c"),
                        "-ldl"], check=True, capture_output=True, text=True)
        code = ("import sys, json; from pathlib import Path; from ftcfmu.fmus.build import build_all; "
                "print(json.dumps({p.stem: str(p) for p in build_all(Path(sys.argv[1]), fmi_version='3')}))")
        base = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "LD_PRELOAD", "VIRTUAL_ENV")}
        print(f"FMI 3.0: crashes (non-zero exit) in {args.runs} runs; exit codes in brackets")
        for v in variants:
            out = subprocess.run([sys.executable, "-c", code, str(tmp / v)], capture_output=True, text=True,
                                 check=True, env=dict(os.environ, FTCFMU_WRAPPER=v)).stdout.strip().splitlines()[-1]
            fmus = {k: Path(p) for k, p in json.loads(out).items()}
            # the stock binary has no libpython in its needed libraries: its recipe is LD_PRELOAD + PYTHONPATH
            envs = [("no preload", base)] + ([("LD_PRELOAD+PYTHONPATH", {**base, **_stock_env()})]
                                             if v == "stock" else [])
            for name in NAMES:
                md = read_model_description(str(fmus[name]))
                unz = tmp / f"unz_{v}_{name}"
                with zipfile.ZipFile(fmus[name]) as z:
                    z.extractall(unz)
                ins = ",".join(str(x.valueReference) for x in md.modelVariables if x.causality == "input") or "-"
                outs = ",".join(str(x.valueReference) for x in md.modelVariables if x.causality == "output"
                                and x.type == "Float64") or "-"
                cmd = [str(exe), str(unz / "binaries" / "x86_64-linux" / f"{name}.so"), str(unz / "resources") + "/",
                       md.guid, ins, outs, "20", "0.001"]
                for label, env in envs:
                    t0 = time.perf_counter()
                    first = subprocess.run(cmd, env=env, capture_output=True, text=True)
                    n, codes = _crashes(args.runs, lambda: subprocess.run(cmd, env=env, capture_output=True).returncode)
                    why = "" if first.returncode == 0 else f"  first stderr: {first.stderr.strip().splitlines()[-1:]}"
                    print(f"  {v:7s} C host   {name:13s} {label:22s} {n:4d} / {args.runs}  {codes}  "
                          f"({(time.perf_counter() - t0) / max(args.runs, 1):.2f} s/run){why}", flush=True)
            paths = [str(fmus[n]) for n in NAMES]
            n, codes = _crashes(args.runs, lambda: subprocess.run([sys.executable, "-c", _FMPY3_EXIT, *paths],
                                                                 capture_output=True).returncode)
            print(f"  {v:7s} fmpy     three FMUs    {n:4d} / {args.runs}  {codes}", flush=True)
            if args.ecos_runs:
                n, codes = _ecos_crashes(fmus, tmp / f"ecos_{v}", args.ecos_runs,
                                         _stock_env() if v == "stock" else None)
                print(f"  {v:7s} ecos CLI .ssp          {n:4d} / {args.ecos_runs}  {codes}", flush=True)
    return 0


def _crashes(runs: int, run_once) -> tuple[int, dict]:
    codes: dict[int, int] = {}
    for _ in range(runs):
        rc = run_once()
        codes[rc] = codes.get(rc, 0) + 1
    return sum(v for k, v in codes.items() if k != 0), codes


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=100)
    ap.add_argument("--ecos-runs", type=int, default=20)
    ap.add_argument("--speed-rounds", type=int, default=3, help="processes per FMU and variant (best kept)")
    ap.add_argument("--stock", action="store_true", help="also measure pythonfmu's stock binary")
    ap.add_argument("--no-crash", action="store_true")
    ap.add_argument("--no-speed", action="store_true")
    ap.add_argument("--fmi-version", choices=("2", "3"), default="2",
                    help="3: the FMI 3.0 variants' exit crashes (C host, fmpy) instead")
    args = ap.parse_args(argv)
    if args.fmi_version == "3":
        return _fmi3(args)
    variants = ["ftcfmu"] + (["stock"] if args.stock else [])
    with tempfile.TemporaryDirectory(prefix="bench_hosts_") as tmp:
        tmp = Path(tmp)
        exe = compile_host(tmp)
        built = {v: _build(tmp / v, v == "stock") for v in variants}
        if not args.no_crash:
            print(f"crashes (non-zero exit) in {args.runs} runs; exit codes in brackets")
            for v in variants:
                fmus = built[v]
                env = _stock_env() if v == "stock" else None
                cases = [(n, single_program(n, fmus[n], n_steps=20)) for n in NAMES]
                cases.append(("closed loop", loop_program(fmus, n_steps=20)))
                for label, prog in cases if args.runs else []:
                    t0 = time.perf_counter()
                    n, codes = _crashes(args.runs, lambda: run_c_host(exe, prog, tmp, env=env).returncode)
                    print(f"  {v:7s} C host   {label:13s} {n:4d} / {args.runs}  {codes}  "
                          f"({(time.perf_counter() - t0) / args.runs:.2f} s/run)", flush=True)
                paths = [str(fmus[n]) for n in NAMES]
                n, codes = (0, {}) if not args.runs else _crashes(args.runs, lambda: subprocess.run(
                    [sys.executable, "-c", _FMPY_EXIT, *paths], capture_output=True).returncode)
                print(f"  {v:7s} fmpy     three FMUs    {n:4d} / {args.runs}  {codes}", flush=True)
                if args.ecos_runs:
                    n, codes = _ecos_crashes(fmus, tmp / f"ecos_{v}", args.ecos_runs, env)
                    print(f"  {v:7s} ecos CLI .ssp          {n:4d} / {args.ecos_runs}  {codes}", flush=True)
        if not args.no_speed:
            print("per cycle setReal + doStep + getReal under fmpy (best of 3 x 3000), us wall (thread cpu)")
            for name in ("FtcToyGain", *NAMES):
                best = {v: float("inf") for v in variants}
                cpu = dict(best)
                for _ in range(args.speed_rounds):  # variants interleaved: a shared machine's load hits both
                    for v in variants:
                        out = subprocess.run([sys.executable, "-c", _FMPY_CYCLE, str(built[v][name])],
                                             capture_output=True, text=True, check=True).stdout.split()
                        best[v] = min(best[v], float(out[0]))
                        cpu[v] = min(cpu[v], float(out[3]))
                cells = [f"{v} {best[v]:7.2f} (cpu {cpu[v]:6.2f})" for v in variants]
                print(f"  {name:14s} ({out[1]} in, {out[2]} out): " + "   ".join(cells), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
