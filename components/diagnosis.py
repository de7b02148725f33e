"""Fault detection, isolation and estimation on sampled data (sections 3.1.2-3.2).

:class:`Diagnoser` runs, at each sample ``k`` with measurement ``y_k`` and the
input ``u_k`` applied over ``[t_k, t_k + h)``:

* the bank of dedicated UIOs (one per actuator) and their residual evaluation
  (norm, optional low-pass, threshold, hold time, latched alarm);
* the paper's full UIO (``T = [N D B]``) for ``xhat`` (eq. 21) and the fault
  estimate ``fhat`` (eq. 22) by one of three estimators (``method``):

  - ``'discrete'`` (default): eq. (22) on the exact ZOH model.  The role of
    ``ydot`` is played by the next sample: ``vhat_{k-1} = xbar2hat_k - Abar21
    w_{k-1} - Abar22 xbar2hat_{k-1}``; exact one step after the fault when the
    observer has converged; no derivative needed.
  - ``'filtered'``: the derivative-free filtered form of the continuous eq.
    (22): ``ydot`` becomes ``U2 (y - y_f) / tau`` and ``w``, ``y``, ``u`` are
    filtered by the same ``1 / (tau s + 1)``.
  - ``'ydot'``: the continuous eq. (22) with a measured derivative ``ydot``.

* the loss-of-effectiveness estimate (eq. 24 corrected): ``gamma_i = -f_i /
  u_i`` as an instrumental-variable least-squares ratio over an
  exponentially weighted window that restarts at detection, ``-S(f z) / S(u
  z)``, with the instrument ``z = u_{k-2}`` for the 'discrete' estimator
  (``z = u`` otherwise).  Plain least squares ``-S(f u) / S(u u)`` is biased
  under measurement noise because ``u_{k-1} = G e - K xhat_{k-1}`` and
  ``fhat_{k-1}`` share the noise of ``y_{k-1}`` (measured: 1.5 % bias at
  std 1e-3); the lagged instrument does not.  Held when the window mean of
  ``u z`` is below ``u_min**2`` (a small or sign-changing input), clipped to
  ``[0, gamma_max]`` and reported for isolated actuators only.

All state lives in one flat vector (:meth:`Diagnoser.initial_state`), so that
stepping is a pure function ``(state, y, u) -> (state, outputs)`` and an FMU
state is a copy of that vector.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .lti import LTISystem, ModelError, zoh
from .uio import UIODesign, design_bank, design_full_uio

__all__ = ["DiagnoserConfig", "Diagnoser", "DiagnosisOutputs", "ESTIMATORS", "ESTIMATOR_CODES",
           "CALIBRATION_FACTOR", "calibrate_threshold"]

ESTIMATORS = ("discrete", "filtered", "ydot")
#: Integer code of each estimator (its index): the FMU parameter ``estimator``.
ESTIMATOR_CODES = {name: code for code, name in enumerate(ESTIMATORS)}
#: Estimators that need no measured derivative (the ones an FMU can run on its inputs).
SAMPLED_ESTIMATORS = tuple(m for m in ESTIMATORS if m != "ydot")

CALIBRATION_FACTOR = 2.0  #: threshold = factor x largest fault-free residual norm
CALIBRATION_SKIP = 0.1  #: observer start-up excluded from the calibration (s)


def calibrate_threshold(t: np.ndarray, norms: np.ndarray, *, factor: float = CALIBRATION_FACTOR,
                        skip: float = CALIBRATION_SKIP) -> float:
    """Residual threshold from a fault-free run: ``factor`` x its largest residual norm.

    Parameters
    ----------
    t : (T,) sample times of the run.
    norms : (T,) or (T, p) evaluated residual norms of the bank observers.
    factor : margin over the largest norm (> 0).
    skip : the samples before ``t[0] + skip`` (observer start-up) are ignored.

    Returns
    -------
    float
        One threshold for every bank observer.
    """
    if not (factor > 0 and np.isfinite(factor)):
        raise ModelError(f"calibration factor = {factor} must be finite and > 0")
    t = np.asarray(t, float)
    keep = t >= t[0] + skip
    if not keep.any():
        raise ModelError(f"calibration run of {t[-1] - t[0]} s is shorter than its start-up skip {skip} s")
    return float(factor * np.max(np.asarray(norms, float)[keep]))


@dataclass(frozen=True)
class DiagnoserConfig:
    """Design and evaluation parameters of the UIO bank.

    Parameters
    ----------
    h : sampling period (s).
    bank_poles : continuous-time poles of each bank observer (n - q of them,
        q = l (1 + disturbance_order) + p - 1); None = -20, -25, ...
    full_poles : continuous-time poles of the full observer (n - l - p); None = -20, ...
    threshold : residual-norm thresholds, one per bank observer (or a scalar).
    hold_time : the norm must stay above threshold this long to raise the
        (latched) alarm; 0 raises on the first sample above.
    residual_tau : time constant of the residual low-pass (0 = none).
    method : fault estimator, one of :data:`ESTIMATORS`.
    tau : filter time constant of the 'filtered' estimator (s).
    tau_gamma : window time constant of the gamma least squares (s).
    u_min : guard on |u| for the gamma ratio.
    gamma_max : clip of gamma-hat (< 1).
    """

    h: float = 1e-3
    bank_poles: tuple[float, ...] | None = None
    full_poles: tuple[float, ...] | None = None
    threshold: tuple[float, ...] | float = 1e-6
    hold_time: float = 0.0
    residual_tau: float = 0.0
    method: str = "discrete"
    tau: float = 0.02
    tau_gamma: float = 0.1
    u_min: float = 1e-3
    gamma_max: float = 0.99
    disturbance_order: int = 1

    def __post_init__(self) -> None:
        checks = [
            (self.h > 0 and np.isfinite(self.h), f"h = {self.h} must be > 0"),
            (self.hold_time >= 0, f"hold_time = {self.hold_time} must be >= 0"),
            (self.residual_tau >= 0, f"residual_tau = {self.residual_tau} must be >= 0"),
            (self.method in ESTIMATORS, f"method = {self.method!r} must be one of {ESTIMATORS}"),
            (self.tau > 0 or self.method != "filtered", f"tau = {self.tau} must be > 0 for the filtered estimator"),
            (self.tau_gamma >= 0, f"tau_gamma = {self.tau_gamma} must be >= 0"),
            (self.u_min > 0, f"u_min = {self.u_min} must be > 0"),
            (0 <= self.gamma_max < 1, f"gamma_max = {self.gamma_max} must be in [0, 1)"),
            (np.all(np.asarray(self.threshold, float) >= 0), f"threshold = {self.threshold} must be >= 0"),
            (self.disturbance_order in (0, 1), f"disturbance_order = {self.disturbance_order} must be 0 or 1"),
        ]
        for ok, msg in checks:
            if not ok:
                raise ModelError(msg)


@dataclass(frozen=True)
class DiagnosisOutputs:
    """What one sample of the diagnoser produces."""

    residuals: np.ndarray  # (p, m) residual vectors r_i at t_k
    norms: np.ndarray  # (p,) evaluated (filtered) norms
    alarms: np.ndarray  # (p,) latched alarms 0/1
    isolated: int  # 1-based isolated actuator, 0 = none, -1 = several
    detection_time: float  # first alarm time, nan before
    xhat: np.ndarray  # (n,) eq. 21 at t_k
    fhat: np.ndarray  # (p,) latest fault estimate
    gamma_hat: np.ndarray  # (p,) loss-of-effectiveness estimate (isolated actuators only)


@dataclass
class Diagnoser:
    """UIO bank + full UIO + fault and gamma estimation, stepping on samples."""

    system: LTISystem
    config: DiagnoserConfig = field(default_factory=DiagnoserConfig)

    def __post_init__(self) -> None:
        s, c = self.system, self.config
        self.bank: tuple[UIODesign, ...] = design_bank(s, c.bank_poles, domain="d", h=c.h,
                                                            disturbance_order=c.disturbance_order)
        self.full: UIODesign = design_full_uio(s, c.full_poles, domain="d", h=c.h)
        thr = np.broadcast_to(np.asarray(c.threshold, float), (s.p,)).copy()
        self.threshold = thr
        self._alpha_r = np.exp(-c.h / c.residual_tau) if c.residual_tau > 0 else 0.0
        self._alpha_g = np.exp(-c.h / c.tau_gamma) if c.tau_gamma > 0 else 0.0
        self._hold_steps = int(np.ceil(c.hold_time / c.h - 1e-9))
        if c.method in ("filtered", "ydot"):
            # continuous eq. (22) on the continuous design; observer run with y held
            self.full_c = design_full_uio(s, c.full_poles, domain="c")
            fc = self.full_c
            self._wc_Phi, self._wc_G = zoh(fc.F, fc.G, c.h)
            r = fc.order
            CN = s.C @ fc.N
            U2 = fc.U1[s.l:]
            Ab = fc.Abar
            sc = fc.scale[s.l:, None]  # T holds unit-norm columns: back to units of u
            self._U2 = U2 / sc
            self._G1 = (-U2 @ CN @ fc.F - Ab[r + s.l:, :r] + Ab[r + s.l:, r:] @ fc.U1 @ CN) / sc
            self._G2 = (-U2 @ CN @ fc.G - Ab[r + s.l:, r:] @ fc.U1) / sc
            self._alpha_f = np.exp(-c.h / c.tau) if c.method == "filtered" else 0.0
        self._layout()

    # ----------------------------------------------------------- state vector
    def _layout(self) -> None:
        s = self.system
        sizes = [("w_bank", sum(b.order for b in self.bank)), ("w_full", self.full.order),
                 ("norm_f", s.p), ("above", s.p), ("alarm", s.p), ("t_det", 1), ("k", 1),
                 ("w_prev", self.full.order), ("x2_prev", self.full.q), ("u_prev", s.p), ("u_prev2", s.p), ("have_prev", 1),
                 ("S_fu", s.p), ("S_uu", s.p), ("S_w", s.p), ("fhat", s.p), ("gamma", s.p)]
        if self.config.method in ("filtered", "ydot"):
            sizes += [("w_c", self.full_c.order), ("y_f", s.m), ("w_f", self.full_c.order), ("u_f", s.p)]
        self._slices, i = {}, 0
        for name, size in sizes:
            self._slices[name] = slice(i, i + size)
            i += size
        self.state_size = i

    def view(self, state: np.ndarray, name: str) -> np.ndarray:
        """A named part of a state vector (a view: writes go to ``state``)."""
        return state[self._slices[name]]

    def initial_state(self, w0_bank=None, w0_full=None) -> np.ndarray:
        """State at t0: observers at 0 (or the given values), no alarm, no estimate."""
        st = np.zeros(self.state_size)
        self.view(st, "t_det")[:] = np.nan
        if w0_bank is not None:
            self.view(st, "w_bank")[:] = w0_bank
        if w0_full is not None:
            self.view(st, "w_full")[:] = w0_full
        return st

    # ------------------------------------------------------- instantaneous maps
    def xhat(self, state: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Eq. (21) from the current full-observer state and ``y`` (direct feedthrough)."""
        return self.full.xhat(self.view(state, "w_full"), y)

    def residuals(self, state: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Residual vectors ``r_i = y - C xhat_i`` of the bank, shape (p, m)."""
        wb = self.view(state, "w_bank")
        out, i = [], 0
        for b in self.bank:
            out.append(b.residual(wb[i:i + b.order], y))
            i += b.order
        return np.array(out)

    # ----------------------------------------------------------------- stepping
    def step(self, state: np.ndarray, t: float, y: np.ndarray, u: np.ndarray,
             ydot: np.ndarray | None = None) -> tuple[np.ndarray, DiagnosisOutputs]:
        """Advance one sample: evaluate at ``t_k`` with ``y_k``, update to ``k + 1``.

        Returns the new state and the outputs known after the step (residuals
        and alarms of ``t_k``, the latest ``fhat`` and ``gamma_hat``).
        """
        s, c = self.system, self.config
        y = np.asarray(y, float)
        u = np.asarray(u, float)
        st = state.copy()
        V = lambda name: self.view(st, name)  # noqa: E731
        # --- residual evaluation at t_k (bank)
        res = self.residuals(state, y)
        wf = V("w_full")
        x2 = self.full.xbar2(wf, y)
        xh = self.full.xhat(wf, y, x2)
        raw = np.linalg.norm(res, axis=1)
        nf = V("norm_f")
        nf[:] = self._alpha_r * nf + (1.0 - self._alpha_r) * raw
        above = V("above")
        above[:] = np.where(nf > self.threshold, above + 1, 0)
        alarm = V("alarm")
        newly = (alarm == 0) & (above > self._hold_steps)
        alarm[newly] = 1.0
        if newly.any() and np.isnan(V("t_det")[0]):
            V("t_det")[0] = t
            V("S_fu")[:] = 0.0  # gamma estimation window restarts at detection
            V("S_uu")[:] = 0.0
            V("S_w")[:] = 0.0
        # --- fault estimate (eq. 22)
        fhat, u_ref, z = None, None, None
        if c.method == "discrete":
            if V("have_prev")[0] >= 2:
                z = V("u_prev2").copy()  # instrument: uncorrelated with the noise in fhat_{k-1}
            if V("have_prev")[0]:
                r = self.full.order
                Ab = self.full.Abar
                v = (x2 - Ab[r:, :r] @ V("w_prev") - Ab[r:, r:] @ V("x2_prev")) / self.full.scale
                u_ref = V("u_prev").copy()
                fhat = v[s.l:] - u_ref
            V("w_prev")[:] = wf
            V("x2_prev")[:] = x2
            V("u_prev2")[:] = V("u_prev")
            V("u_prev")[:] = u
            V("have_prev")[0] = min(V("have_prev")[0] + 1.0, 2.0)
        else:
            wc = V("w_c")
            if c.method == "ydot":
                if ydot is None:
                    raise ModelError("the 'ydot' estimator needs the measured derivative ydot")
                fhat = self._U2 @ np.asarray(ydot, float) + self._G1 @ wc + self._G2 @ y - u
                u_ref = u
            else:
                a = self._alpha_f
                yf, wfl, uf = V("y_f"), V("w_f"), V("u_f")
                if V("have_prev")[0] == 0:
                    yf[:], wfl[:], uf[:] = y, wc, u
                    V("have_prev")[0] = 1.0
                fhat = self._U2 @ (y - yf) / c.tau + self._G1 @ wfl + self._G2 @ yf - uf
                u_ref = uf.copy()
                yf[:] = a * yf + (1 - a) * y
                wfl[:] = a * wfl + (1 - a) * wc
                uf[:] = a * uf + (1 - a) * u
            wc[:] = self._wc_Phi @ wc + self._wc_G @ y
        # --- gamma estimate (eq. 24 corrected, windowed least squares)
        if fhat is not None:
            V("fhat")[:] = fhat
            z = u_ref if z is None else z
            if not np.isnan(V("t_det")[0]):
                ag = self._alpha_g
                Sfu, Suu = V("S_fu"), V("S_uu")
                Sfu[:] = ag * Sfu + fhat * z
                Suu[:] = ag * Suu + u_ref * z
                W = V("S_w")
                W[:] = ag * W + 1.0
                ok = Suu > W * c.u_min ** 2  # mean of u^2 over the window
                g = V("gamma")
                g[ok] = np.clip(-Sfu[ok] / Suu[ok], 0.0, c.gamma_max)
        # --- observer updates to k + 1
        wb, i = V("w_bank"), 0
        for b in self.bank:
            wb[i:i + b.order] = b.step(wb[i:i + b.order], y, u[b.known_idx])
            i += b.order
        wf[:] = self.full.step(wf, y, np.zeros(0))
        V("k")[0] += 1
        return st, self.outputs(st, res, xh)

    def outputs(self, st: np.ndarray, res: np.ndarray, xh: np.ndarray) -> DiagnosisOutputs:
        """Outputs of a state after a step (``res`` and ``xh`` are those of t_k)."""
        alarm = self.view(st, "alarm").copy()
        idx = np.flatnonzero(alarm)
        isolated = 0 if idx.size == 0 else (int(idx[0]) + 1 if idx.size == 1 else -1)
        gamma = np.where(alarm > 0, self.view(st, "gamma"), 0.0)
        return DiagnosisOutputs(res, self.view(st, "norm_f").copy(), alarm, isolated,
                                float(self.view(st, "t_det")[0]), xh,
                                self.view(st, "fhat").copy(), gamma)
