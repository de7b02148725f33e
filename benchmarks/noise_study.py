"""Noise study of the paper scenario (measurement noise std 1e-3 on every output).

Runs the in-process core loop (the same sampled-data semantics as the
co-simulation, checked equal by tests/case) over many seeds:

* 20 fault-free seeds (disturbance on): false alarms with the calibrated threshold;
* 20 faulty seeds (70 % loss on actuator 2 at 2 s): isolation, detection delay,
  |gamma_hat2 - 0.7| at 1.5 s after the fault and its spread.

The threshold is calibrated as in ``ftcfmu run``, by the core's rule
(:func:`ftcfmu.components.diagnosis.calibrate_threshold`) on a fault-free noisy
run with another seed (1000).

Usage: python benchmarks/noise_study.py [--seeds 20] [--residual-tau 0.01] [--tau-gamma 0.2]
"""
from __future__ import annotations

import argparse

import numpy as np

from ftcfmu.components.closed_loop import paper_closed_loop
from ftcfmu.components import paper
from ftcfmu.components.diagnosis import CALIBRATION_FACTOR, DiagnoserConfig, calibrate_threshold


G = paper.FAULT_MAGNITUDE


def run(seed, fault, thr, a, stop):
    cfg = DiagnoserConfig(h=paper.H, threshold=thr, residual_tau=a.residual_tau, hold_time=a.hold_time,
                          tau_gamma=a.tau_gamma)
    return paper_closed_loop(stop, fault=fault, noise_std=a.noise, seed=seed, activation="never", diagnoser=cfg)[0]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--noise", type=float, default=1e-3)
    ap.add_argument("--residual-tau", type=float, default=0.01)
    ap.add_argument("--hold-time", type=float, default=0.0)
    ap.add_argument("--tau-gamma", type=float, default=0.2)
    ap.add_argument("--factor", type=float, default=CALIBRATION_FACTOR)
    a = ap.parse_args()
    cal = run(1000, False, 1e9, a, paper.STOP)
    thr = calibrate_threshold(cal.t, cal.norms, factor=a.factor)
    print(f"noise std {a.noise:g}, residual_tau {a.residual_tau:g} s, hold {a.hold_time:g} s, "
          f"tau_gamma {a.tau_gamma:g} s: calibrated threshold {thr:.4g}")
    false_alarms = sum(run(seed, False, thr, a, paper.STOP).alarms[-1].any() for seed in range(a.seeds))
    print(f"fault-free seeds with a false alarm: {false_alarms}/{a.seeds}")
    iso, delays, err15, errf = [], [], [], []
    for seed in range(a.seeds):
        r = run(seed, True, thr, a, 4.0)
        iso.append(int(r.isolated[-2]))
        delays.append(r.detection_time - paper.FAULT_ONSET)
        k = int(round((paper.FAULT_ONSET + 1.5) / paper.H))
        err15.append(abs(r.gamma_hat[k, 1] - G) / G)
        errf.append(abs(r.gamma_hat[-2, 1] - G) / G)
    iso = np.array(iso)
    print(f"faulty seeds isolated as actuator 2: {np.sum(iso == 2)}/{a.seeds} (others: {iso[iso != 2].tolist()})")
    print(f"detection delay: mean {np.mean(delays) * 1e3:.1f} ms, max {np.max(delays) * 1e3:.1f} ms")
    print(f"|gamma_hat2 - 0.7|/0.7 at 1.5 s after the fault: mean {np.mean(err15):.4f}, "
          f"max {np.max(err15):.4f}, std {np.std(err15):.4f}; within 2 %: {np.sum(np.array(err15) <= 0.02)}/{a.seeds}")
    print(f"... at 2 s after the fault: mean {np.mean(errf):.4f}, max {np.max(errf):.4f}")


if __name__ == "__main__":
    main()
