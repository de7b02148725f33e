"""Compare the three fault estimators of the Diagnoser on the paper scenario.

VTOL, eq. (29) disturbance from 1 s, 70 % loss on actuator 2 at 2 s, h = 1 ms,
stop 4 s, activation 'never' (the loop is the nominal eq. (28) controller for
every method, so only the estimator differs).  Noise-free, and with noise std
1e-3 on every output over 5 seeds; for the noisy runs the threshold is
calibrated on a fault-free noisy run (another seed) by the core's rule
(:func:`ftcfmu.components.diagnosis.calibrate_threshold`, the one ``ftcfmu run``
uses), residual_tau = 5 ms.

Reported per method and noise level: settling time of gamma_hat2 into the 1 %
band (|gamma_hat2 - 0.7| <= 0.007 for good) and, with noise, the 2 % band,
measured from the fault; final |gamma_hat2 - 0.7|; mean over [3.5, 4] s of
|gamma_hat2 - 0.7|; and the spread (max - min) over seeds.

Note: the 'ydot' method is fed the *exact* noise-free derivative C x' by the
in-process loop (closed_loop.py), so its noisy figures are optimistic.

    python benchmarks/bench_estimators.py
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ftcfmu.components.closed_loop import paper_closed_loop, settling_time  # noqa: E402
from ftcfmu.components import paper  # noqa: E402
from ftcfmu.components.diagnosis import ESTIMATORS, DiagnoserConfig, calibrate_threshold  # noqa: E402

H, STOP, T_F, GAMMA = paper.H, 4.0, paper.FAULT_ONSET, paper.FAULT_MAGNITUDE
NOISE = 1e-3
SEEDS = (1, 2, 3, 4, 5)
CAL_SEED = 1000
RESIDUAL_TAU = 0.005


def run(method: str, noise: float, seed: int, threshold=1e-6, faulty: bool = True, residual_tau: float = 0.0):
    cfg = DiagnoserConfig(h=H, method=method, threshold=threshold, residual_tau=residual_tau, noise_std=noise)
    return paper_closed_loop(STOP, h=H, onset=T_F, fault=faulty, noise_std=noise, seed=seed,
                             activation="never", diagnoser=cfg)[0]


def settling(t, g, band):
    """Time after the fault from which |g - 0.7| <= band for good (nan: never)."""
    return settling_time(t, g - GAMMA, band) - T_F


def metrics(r):
    g = r.gamma_hat[:, 1]
    late = r.t >= STOP - 0.5
    return dict(ts1=settling(r.t, g, 0.01 * GAMMA), ts2=settling(r.t, g, 0.02 * GAMMA),
                final=abs(g[-1] - GAMMA), late=np.abs(g[late] - GAMMA).mean(),
                det=r.detection_time, iso=int(r.isolated[-2]), false_alarm=bool(r.alarms[r.t < T_F].any()))


def fmt(v, spec=".3f"):
    return "  never" if not np.isfinite(v) else format(v, spec)


def main() -> None:
    t0 = time.time()
    # threshold calibration: fault-free, noisy, filtered residual norms
    cal = run("discrete", NOISE, CAL_SEED, threshold=np.inf, faulty=False, residual_tau=RESIDUAL_TAU)
    thr = calibrate_threshold(cal.t[:-1], cal.norms[:-1])  # last row is not stepped
    print(f"calibrated threshold (core rule, noise std {NOISE:g}, residual_tau {RESIDUAL_TAU:g} s): {thr:.4g}")
    summary = {}
    for method in ESTIMATORS:
        m0 = metrics(run(method, 0.0, 0))  # deterministic: one run stands for every seed
        summary[(method, 0.0)] = [m0]
        ms = [metrics(run(method, NOISE, seed, threshold=thr, residual_tau=RESIDUAL_TAU)) for seed in SEEDS]
        summary[(method, NOISE)] = ms
    hdr = (f"{'method':<9} {'noise':>6} {'runs':>4} {'ts 1% [s]':>10} {'spread':>7} {'ts 2% [s]':>10} {'spread':>7} "
           f"{'|g-0.7| end':>12} {'spread':>9} {'mean|g-0.7| 3.5-4s':>19} {'det-2s [ms]':>11} {'iso':>4} {'false':>5}")
    print(hdr)
    print("-" * len(hdr))
    for (method, noise), ms in summary.items():
        a = {k: np.array([m[k] for m in ms], float) for k in ("ts1", "ts2", "final", "late", "det")}

        def med(x, spec=".3f"):
            return fmt(np.median(x) if np.all(np.isfinite(x)) else np.nan, spec)

        def spr(x, spec=".3f"):
            return fmt(np.ptp(x) if np.all(np.isfinite(x)) else np.nan, spec)
        never1 = int(np.sum(~np.isfinite(a["ts1"])))
        ts1 = med(a["ts1"]) if never1 == 0 else f"{never1}/{len(ms)} never"
        print(f"{method:<9} {noise:>6g} {len(ms):>4} {ts1:>10} {spr(a['ts1']):>7} {med(a['ts2']):>10} "
              f"{spr(a['ts2']):>7} {np.median(a['final']):>12.2e} {np.ptp(a['final']):>9.1e} "
              f"{np.median(a['late']):>19.2e} {1e3 * (np.median(a['det']) - T_F):>11.1f} "
              f"{','.join(sorted({str(m['iso']) for m in ms})):>4} {sum(m['false_alarm'] for m in ms):>5}")
    print("(median over seeds; spread = max - min over seeds; ts measured from the fault at 2 s)")

    def score(ms):  # rank: worst-seed 2 % settling (nan = never = inf), then mean late error
        ts = np.array([m["ts2"] for m in ms], float)
        return (np.where(np.isfinite(ts), ts, np.inf).max(), np.mean([m["late"] for m in ms]))
    for noise in (0.0, NOISE):
        best = min(ESTIMATORS, key=lambda mth: score(summary[(mth, noise)]))
        print(f"best method, noise {noise:g}: {best} "
              f"(worst-seed 2 % settling {fmt(score(summary[(best, noise)])[0])} s, "
              f"mean late error {score(summary[(best, noise)])[1]:.2e})")
    print(f"[{time.time() - t0:.1f} s]")


if __name__ == "__main__":
    main()
