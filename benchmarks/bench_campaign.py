"""Campaign throughput: an N-scenario paper campaign (7 s at h = 1 ms), 1 vs 2 workers, set-up share.

Prints measured numbers (issue 12's targets: 1000 scenarios in <= 3 min with 2
workers; 2 workers >= 1.8x faster than 1; set-up <= 5 % of a scenario)::

    python benchmarks/bench_campaign.py --scenarios 1000 --ratio-scenarios 40

The campaign is a random design (Latin hypercube) over actuator, magnitude,
onset, ramp, noise and seed; the ratio runs the same ``--ratio-scenarios``
scenarios with 1 and with 2 workers.  The set-up share is measured on one
scenario in this process: ``Master`` construction + FMU unpack/instantiate/
initialise/terminate/free (``run`` minus its stepping loop) over ``run``.
"""
from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
import tomllib
from pathlib import Path

from ftcfmu.orchestration.campaign_run import run_campaign
from ftcfmu.orchestration.campaign_spec import parse_spec
from ftcfmu.orchestration.case_study import ensure_fmus

SPEC = """\
[base]
stop = {stop}
[factors]
actuator = [1, 2, [1, 2]]
magnitude = {{from = 0.2, to = 0.9, num = 2}}
onset = {{from = 1.5, to = {onset_to}, num = 2}}
ramp = [0.0, 0.5]
noise_std = [0.0, 1e-3]
seed = {{seeds = 50}}
[design]
kind = "random"
samples = {n}
seed = 1
"""


def campaign(n: int, workers: int, fmu_dir: Path, stop: float) -> float:
    spec = parse_spec(tomllib.loads(SPEC.format(n=n, stop=stop, onset_to=min(4.0, 0.8 * stop))), "bench")
    out = Path(tempfile.mkdtemp(prefix="bench_campaign_"))
    try:
        t = time.perf_counter()
        s = run_campaign(spec, out, fmu_dir, workers=workers, quiet=True)
        wall = time.perf_counter() - t
        assert s["failed"] == 0, s["failed"]
        return wall
    finally:
        shutil.rmtree(out, ignore_errors=True)


def setup_share(fmu_dir: Path, stop: float, repeats: int = 3) -> tuple[float, float]:
    from ftcfmu.orchestration.master import Master
    from ftcfmu.orchestration.scenario import Scenario, scenario_system

    best = None
    for _ in range(repeats):
        t = time.perf_counter()
        m = Master(scenario_system(Scenario(stop=stop), "accommodated", fmu_dir))
        m.run()
        total = time.perf_counter() - t
        loop = m.stats.wall
        if best is None or total < best[0]:
            best = (total, loop)
    total, loop = best
    return total, (total - loop) / total


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", type=int, default=1000)
    ap.add_argument("--ratio-scenarios", type=int, default=40)
    ap.add_argument("--stop", type=float, default=7.0)
    ap.add_argument("--fmu-dir", default="fmus")
    args = ap.parse_args()
    fmu_dir = Path(args.fmu_dir)
    ensure_fmus(fmu_dir)
    print(f"cores: {os.cpu_count()}, load average: {os.getloadavg()[0]:.2f}")
    total, share = setup_share(fmu_dir, args.stop)
    print(f"one scenario ({args.stop} s at 1 ms): {total:.3f} s, set-up share {100 * share:.1f} %")
    if args.ratio_scenarios:
        w1 = campaign(args.ratio_scenarios, 1, fmu_dir, args.stop)
        w2 = campaign(args.ratio_scenarios, 2, fmu_dir, args.stop)
        print(f"{args.ratio_scenarios} scenarios: 1 worker {w1:.1f} s, 2 workers {w2:.1f} s, speed-up {w1 / w2:.2f}x")
    if args.scenarios:
        w = campaign(args.scenarios, 2, fmu_dir, args.stop)
        print(f"{args.scenarios} scenarios, 2 workers: {w:.1f} s ({args.scenarios / w:.2f} scenarios/s)")


if __name__ == "__main__":
    main()
