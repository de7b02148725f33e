"""The paper's case study (section 4) run by the three FMUs under our master.

``ftcfmu run`` builds the FMUs when missing or stale, runs five variants of
the VTOL scenario (nominal, disturbed, faulty, accommodated with the online
activation test, accommodated with the paper's oracle test), writes one CSV
per variant, the paper's figures 3-8 as PNG, ``summary.json``, the system
file used, and prints a table of the numbers.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Sequence

import numpy as np

from ftcfmu.components import paper
from ftcfmu.components.closed_loop import settling_time
from ftcfmu.components.diagnosis import CALIBRATION_FACTOR, ESTIMATOR_CODES, SAMPLED_ESTIMATORS, DiagnoserConfig
from ftcfmu.components.diagnosis import calibrate_threshold as threshold_from_run
from ftcfmu.components.lti import ModelError
from ftcfmu.components.pim import ACTIVATION_CODES, ActivationConfig
from ftcfmu.components.plant import ActuatorFault

from .system import Component, Connection, Experiment, System

__all__ = ["Scenario", "default_system", "scenario_system", "run_case_study", "summarize", "main",
           "ScenarioError", "VARIANTS"]

N_X, N_Y, N_U = 4, 4, 2
VARIANTS = ("nominal", "disturbed", "faulty", "accommodated", "accommodated_oracle")
FMU_NAMES = {"plant": "VtolPlant.fmu", "uio": "UioBank.fmu", "ctrl": "PimController.fmu"}


class ScenarioError(ValueError):
    """A scenario option is invalid (raised before any FMU runs)."""


@dataclass(frozen=True)
class Scenario:
    """Settings of the paper scenario; defaults are the paper's (section 4)."""

    actuators: tuple[int, ...] = (2,)  # 1-based faulty actuators
    magnitude: tuple[float, ...] = (paper.FAULT_MAGNITUDE,)
    onset: float = paper.FAULT_ONSET
    ramp: float = 0.0
    disturbance: bool = True
    disturbance_onset: float = paper.DISTURBANCE_ONSET
    noise_std: float = 0.0
    seed: int = 0
    start: float = 0.0
    stop: float = paper.STOP
    step: float = paper.H
    estimator: str = "discrete"
    activation: str = "settled"
    delta_th: float = ActivationConfig.delta_th
    delta_settle: float = ActivationConfig.delta_settle
    window: float = ActivationConfig.window
    threshold: float | None = None  # None: the core's noise-free default (1e-6), calibrated with noise
    hold_time: float = DiagnoserConfig.hold_time
    residual_tau: float = DiagnoserConfig.residual_tau
    tau_gamma: float = DiagnoserConfig.tau_gamma
    calibration_factor: float = CALIBRATION_FACTOR
    algorithm: str = "gauss-seidel"

    def validate(self) -> None:
        """Raise :class:`ScenarioError` with a one-line reason."""
        if not self.actuators:
            raise ScenarioError("at least one faulty actuator is needed (--actuator)")
        for a in self.actuators:
            if a not in range(1, N_U + 1):
                raise ScenarioError(f"unknown actuator {a}: the VTOL has actuators 1..{N_U}")
        if len(set(self.actuators)) != len(self.actuators):
            raise ScenarioError(f"actuator listed twice: {list(self.actuators)}")
        if len(self.magnitude) not in (1, len(self.actuators)):
            raise ScenarioError(f"{len(self.magnitude)} magnitudes for {len(self.actuators)} actuators")
        mags = self.magnitude * len(self.actuators) if len(self.magnitude) == 1 else self.magnitude
        for a, g in zip(self.actuators, mags):
            try:  # the core's fault model owns the rule gamma in [0, 1)
                ActuatorFault(a - 1, g, 0.0)
            except ModelError as exc:
                raise ScenarioError(str(exc)) from None
        finite = dict(onset=self.onset, ramp=self.ramp, start=self.start, stop=self.stop, step=self.step,
                      noise_std=self.noise_std, disturbance_onset=self.disturbance_onset)
        for k, v in finite.items():
            if not math.isfinite(v):
                raise ScenarioError(f"{k} = {v} must be finite")
        problem = Experiment(stop=self.stop, step=self.step, start=self.start, algorithm=self.algorithm).problem()
        if problem:
            raise ScenarioError(problem)
        if self.ramp < 0:
            raise ScenarioError(f"ramp = {self.ramp} must be >= 0")
        if self.noise_std < 0:
            raise ScenarioError(f"noise std = {self.noise_std} must be >= 0")
        if self.estimator not in SAMPLED_ESTIMATORS:
            raise ScenarioError(f"estimator {self.estimator!r} must be one of {sorted(SAMPLED_ESTIMATORS)}")
        if self.activation not in ACTIVATION_CODES:
            raise ScenarioError(f"activation {self.activation!r} must be one of {sorted(ACTIVATION_CODES)}")
        for k in ("delta_th", "delta_settle", "window", "hold_time", "residual_tau", "tau_gamma"):
            if not (getattr(self, k) >= 0):
                raise ScenarioError(f"{k} = {getattr(self, k)} must be >= 0")
        if self.threshold is not None and not (self.threshold >= 0):
            raise ScenarioError(f"threshold = {self.threshold} must be >= 0")

    @property
    def gammas(self) -> np.ndarray:
        """Final loss per actuator (0 for healthy ones)."""
        g = np.zeros(N_U)
        mags = self.magnitude * len(self.actuators) if len(self.magnitude) == 1 else self.magnitude
        for a, m in zip(self.actuators, mags):
            g[a - 1] = m
        return g


def _vec(name: str, n: int) -> list[str]:
    return [f"{name}[{i + 1}]" for i in range(n)]


CONNECTIONS = (
    [f"plant.y[{i}] -> uio.y[{i}]" for i in range(1, N_Y + 1)]
    + [f"uio.x_hat[{i}] -> ctrl.x_hat[{i}]" for i in range(1, N_X + 1)]
    + [f"uio.gamma_hat[{j}] -> ctrl.gamma_hat[{j}]" for j in range(1, N_U + 1)]
    + [f"uio.alarm[{j}] -> ctrl.alarm[{j}]" for j in range(1, N_U + 1)]
    + [f"plant.gamma[{j}] -> ctrl.gamma_true[{j}]" for j in range(1, N_U + 1)]
    + [f"ctrl.u[{j}] -> plant.u[{j}]" for j in range(1, N_U + 1)]
    + [f"ctrl.u[{j}] -> uio.u[{j}]" for j in range(1, N_U + 1)]
)


def default_system(fmu_dir: str | Path = "fmus") -> System:
    """The integrated architecture (fig. 1) with the paper's defaults baked in the FMUs.

    The three FMUs carry the VTOL matrices and the paper's settings as start
    values, so the system file sets only what a scenario changes; a shared
    value that a scenario changes (``h``) is set in every FMU by
    :func:`scenario_system`.
    """
    d = Path(fmu_dir)
    comps = tuple(Component(n, d / f) for n, f in FMU_NAMES.items())
    conns = tuple(Connection.parse(c) for c in CONNECTIONS)
    return System(comps, conns, Experiment(stop=paper.STOP, step=paper.H), name="vtol_ftc")


def scenario_system(sc: Scenario, variant: str, fmu_dir: str | Path = "fmus",
                    threshold: float = 1e-6) -> System:
    """The system of one run variant (see :data:`VARIANTS`)."""
    g = sc.gammas if variant in ("faulty", "accommodated", "accommodated_oracle") else np.zeros(N_U)
    dist = sc.disturbance and variant != "nominal"
    act = {"accommodated": sc.activation, "accommodated_oracle": "oracle"}.get(variant, "never")
    plant = {**{f"fault_gamma[{j + 1}]": float(g[j]) for j in range(N_U)},
             **{f"fault_onset[{j + 1}]": sc.onset for j in range(N_U)},
             **{f"fault_ramp[{j + 1}]": sc.ramp for j in range(N_U)},
             "dist_enabled": bool(dist), "dist_onset": sc.disturbance_onset,
             **{f"noise_std[{i + 1}]": sc.noise_std for i in range(N_Y)}, "noise_seed": int(sc.seed)}
    uio = {"h": sc.step, **{f"threshold[{j + 1}]": float(threshold) for j in range(N_U)},
           "hold_time": sc.hold_time, "residual_tau": sc.residual_tau, "tau_gamma": sc.tau_gamma,
           "estimator": ESTIMATOR_CODES[sc.estimator]}
    ctrl = {"h": sc.step, "activation_test": ACTIVATION_CODES[act], "delta_th": sc.delta_th,
            "delta_settle": sc.delta_settle, "window": sc.window}
    system = default_system(fmu_dir).with_parameters({"plant": plant, "uio": uio, "ctrl": ctrl})
    return system.with_experiment(start=sc.start, stop=sc.stop, step=sc.step, algorithm=sc.algorithm)


def write_system_toml(system: System, path: Path) -> Path:
    """Write ``system`` as a human-editable system file (FMU paths relative to it)."""
    import os

    from .ssp import _fmt

    exp = system.experiment
    lines = [f'name = "{system.name}"', "connections = ["]
    lines += [f'    "{c}",' for c in system.connections]
    lines += ["]"]
    if system.record is not None:
        lines += ["record = [" + ", ".join(f'"{r}"' for r in system.record) + "]"]
    lines += ["", "[experiment]", f"start = {exp.start!r}", f"stop = {exp.stop!r}", f"step = {exp.step!r}",
              f'algorithm = "{exp.algorithm}"']
    if exp.order is not None:
        lines += ["order = [" + ", ".join(f'"{n}"' for n in exp.order) + "]"]
    for c in system.components:
        rel = os.path.relpath(Path(c.fmu).resolve(), path.parent.resolve())
        lines += ["", f"[components.{c.name}]", f'fmu = "{rel}"', f"[components.{c.name}.parameters]"]
        lines += [f'"{k}" = {_fmt(v)}' for k, v in c.parameters.items()]
    path.write_text("\n".join(lines) + "\n")
    return path


# --------------------------------------------------------------------------- runs
def ensure_fmus(fmu_dir: Path) -> None:
    """Build the three FMUs into ``fmu_dir`` if missing or stale."""
    from ftcfmu.fmus.build import build_all, is_stale

    if is_stale(fmu_dir):
        print(f"building FMUs into {fmu_dir}/ ...", flush=True)
        build_all(fmu_dir)


def calibrate_threshold(sc: Scenario, fmu_dir: Path, out: Path) -> float:
    """Residual threshold from a fault-free, disturbed run with noise (another seed).

    ``calibration_factor`` times the largest residual norm of any bank
    observer after the first 0.1 s (observer start-up).
    """
    from .master import run

    cal = replace(sc, seed=sc.seed + 1000)
    system = scenario_system(cal, "disturbed", fmu_dir, threshold=1e9)
    res = run(system, out_dir=out, csv_name="calibration.csv")
    norms = np.column_stack([res[f"uio.r_norm[{j + 1}]"] for j in range(N_U)])
    return threshold_from_run(res["time"], norms, factor=sc.calibration_factor)


def run_case_study(sc: Scenario, out: Path, fmu_dir: Path = Path("fmus")) -> dict:
    """Run every variant, write CSVs, figures and ``summary.json``; return the summary."""
    from .master import run

    sc.validate()
    out.mkdir(parents=True, exist_ok=True)
    ensure_fmus(fmu_dir)
    if sc.threshold is not None:
        thr = sc.threshold
    elif sc.noise_std > 0:
        thr = calibrate_threshold(sc, fmu_dir, out)
    else:
        thr = float(DiagnoserConfig.threshold)
    results = {}
    for v in VARIANTS:
        system = scenario_system(sc, v, fmu_dir, threshold=thr)
        if v == "accommodated":
            write_system_toml(system, out / "system.toml")
        results[v] = run(system, out_dir=out, csv_name=f"{v}.csv")
    summary = summarize(results, sc, thr)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    from .figures import make_figures

    make_figures(results, sc, thr, out)
    return summary


# ------------------------------------------------------------------------ metrics
def _cols(res: np.ndarray, name: str, n: int) -> np.ndarray:
    return np.column_stack([res[c] for c in _vec(name, n)])


def _nan_none(x: float) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def summarize(results: dict[str, np.ndarray], sc: Scenario, threshold: float) -> dict:
    """The numbers of ``summary.json`` (see the README for their definitions)."""
    acc, dis, ora = results["accommodated"], results["disturbed"], results["accommodated_oracle"]
    t = acc["time"]
    det = float(acc["uio.detection_time"][-1])
    det = det if det >= 0 else float("nan")
    iso = int(round(float(acc["uio.isolated"][-1])))
    g_true = sc.gammas
    gh = _cols(acc, "uio.gamma_hat", N_U)
    faulty = [a - 1 for a in sc.actuators if g_true[a - 1] > 0]
    # settling of gamma-hat into the 1 % band of the true (final) value, for each faulty actuator
    after = t >= sc.onset + sc.ramp
    settle = [settling_time(t[after], gh[after, j] - g_true[j], 0.01 * g_true[j]) for j in faulty]
    settle2 = [settling_time(t[after], gh[after, j] - g_true[j], 0.02 * g_true[j]) for j in faulty]
    act = float(acc["ctrl.activation_time"][-1])
    act = act if act >= 0 else float("nan")
    act_o = float(ora["ctrl.activation_time"][-1])
    act_o = act_o if act_o >= 0 else float("nan")
    healthy = [j for j in range(N_U) if g_true[j] == 0]
    post = t >= sc.onset
    max_healthy = max((float(np.max(acc[f"uio.r_norm[{j + 1}]"][post])) for j in healthy), default=None)
    x_acc, x_dis = _cols(acc, "plant.x", N_X), _cols(dis, "plant.x", N_X)
    y_acc, y_dis = _cols(acc, "plant.y", N_Y), _cols(dis, "plant.y", N_Y)
    x_fau = _cols(results["faulty"], "plant.x", N_X)
    win = t >= (act if math.isfinite(act) else t[-1])
    rms = float(np.sqrt(np.mean((y_acc[win] - y_dis[win]) ** 2))) if win.any() else float("nan")
    return {
        "detection_time_s": _nan_none(det),
        "detection_delay_s": _nan_none(det - sc.onset),
        "isolated_actuator": iso,
        "gamma_true": g_true.tolist(),
        "gamma_hat_final": gh[-1].tolist(),
        "gamma_settling_time_s": _nan_none(max(settle)) if settle else None,
        "gamma_settling_after_fault_s": _nan_none(max(settle) - sc.onset) if settle else None,
        "gamma_settling_2pct_after_fault_s": _nan_none(max(settle2) - sc.onset) if settle2 else None,
        "activation_time_s": _nan_none(act),
        "activation_time_oracle_s": _nan_none(act_o),
        "max_residual_healthy": max_healthy,
        "tracking_error_final": float(np.max(np.abs(x_acc[-1] - x_dis[-1]))),
        "tracking_error_final_unaccommodated": float(np.max(np.abs(x_fau[-1] - x_dis[-1]))),
        "tracking_error_rms": _nan_none(rms),
        "threshold": threshold,
        "settings": {**asdict(sc), "actuators": list(sc.actuators), "magnitude": list(sc.magnitude)},
    }


def format_table(summary: dict) -> str:
    """The summary as an aligned two-column table."""
    rows = [(k, v) for k, v in summary.items() if k != "settings"]
    width = max(len(k) for k, _ in rows)

    def fmt(v):
        if isinstance(v, float):
            return f"{v:.6g}"
        if isinstance(v, list):
            return "[" + ", ".join(fmt(x) for x in v) + "]"
        return str(v)
    return "\n".join(f"{k:<{width}}  {fmt(v)}" for k, v in rows)


# ----------------------------------------------------------------------------- CLI
class _OneLineParser(argparse.ArgumentParser):
    """Argument errors as one line (``ftcfmu run: error: ...``) and exit status 2."""

    def error(self, message: str):
        print(f"{self.prog}: error: {message}", file=sys.stderr)
        raise SystemExit(2)


def _parser() -> argparse.ArgumentParser:
    d = Scenario()
    ap = _OneLineParser(prog="ftcfmu run", description="Run the paper's case study (section 4).")
    ap.add_argument("--out", default="out", help="output directory (default: out/)")
    ap.add_argument("--fmu-dir", default="fmus", help="where the FMUs are built (default: fmus/)")
    ap.add_argument("--actuator", type=int, action="append", help="faulty actuator, 1-based (repeatable; default 2)")
    ap.add_argument("--magnitude", type=float, action="append", help="loss gamma in [0, 1) (per --actuator; default 0.7)")
    ap.add_argument("--onset", type=float, default=d.onset, help="fault onset t_f (s)")
    ap.add_argument("--ramp", type=float, default=d.ramp, help="incipient fault ramp time (s); 0 = abrupt")
    ap.add_argument("--no-disturbance", action="store_true", help="switch the unknown input of eq. 29 off")
    ap.add_argument("--noise-std", type=float, default=d.noise_std, help="measurement noise std on every output")
    ap.add_argument("--seed", type=int, default=d.seed, help="noise seed")
    ap.add_argument("--stop", type=float, default=d.stop)
    ap.add_argument("--step", type=float, default=d.step, help="communication step h (s)")
    ap.add_argument("--estimator", default=d.estimator, help="fault estimator: discrete | filtered")
    ap.add_argument("--activation", default=d.activation, help="settled | oracle | immediate | never")
    ap.add_argument("--delta-th", type=float, default=d.delta_th, help="oracle threshold on |gamma - gamma_hat|")
    ap.add_argument("--delta-settle", type=float, default=None,
                    help="settled test: max spread of gamma_hat (default 1e-3; 0.02 with noise)")
    ap.add_argument("--window", type=float, default=d.window, help="settled test: window (s)")
    ap.add_argument("--threshold", type=float, default=None, help="residual threshold (default: 1e-6, or calibrated with noise)")
    ap.add_argument("--hold-time", type=float, default=d.hold_time, help="residual must stay above threshold this long (s)")
    ap.add_argument("--residual-tau", type=float, default=None,
                    help="residual low-pass time constant (s) (default 0; 0.01 with noise)")
    ap.add_argument("--tau-gamma", type=float, default=None,
                    help="gamma least-squares window time constant (s) (default 0.1; 0.2 with noise)")
    ap.add_argument("--algorithm", default=d.algorithm, choices=("gauss-seidel", "jacobi"))
    return ap


NOISY_DEFAULTS = {"residual_tau": 0.01, "tau_gamma": 0.2, "delta_settle": 0.02}


def scenario_from_args(args: argparse.Namespace) -> Scenario:
    """Options to a Scenario; with noise, unset filter options take :data:`NOISY_DEFAULTS`."""
    d = Scenario()
    for k, v in NOISY_DEFAULTS.items():
        if getattr(args, k) is None:
            setattr(args, k, v if args.noise_std > 0 else getattr(d, k))
    acts = tuple(args.actuator or (2,))
    mags = tuple(args.magnitude or (paper.FAULT_MAGNITUDE,))
    return Scenario(actuators=acts, magnitude=mags, onset=args.onset, ramp=args.ramp,
                    disturbance=not args.no_disturbance, noise_std=args.noise_std, seed=args.seed,
                    stop=args.stop, step=args.step, estimator=args.estimator, activation=args.activation,
                    delta_th=args.delta_th, delta_settle=args.delta_settle, window=args.window,
                    threshold=args.threshold, hold_time=args.hold_time, residual_tau=args.residual_tau,
                    tau_gamma=args.tau_gamma, algorithm=args.algorithm)


def main(argv: Sequence[str] | None = None) -> int:
    """``ftcfmu run`` without ``--system``: the case study.  Returns the exit status."""
    args = _parser().parse_args(argv)
    sc = scenario_from_args(args)
    try:
        sc.validate()
    except ScenarioError as e:
        print(f"ftcfmu run: error: {e}", file=sys.stderr)
        return 2
    out = Path(args.out)
    summary = run_case_study(sc, out, Path(args.fmu_dir))
    print(format_table(summary))
    print(f"\nresults in {out}/: {', '.join(v + '.csv' for v in VARIANTS)}, fig3..fig8 PNG, summary.json")
    return 0
