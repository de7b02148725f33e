"""UioBank FMU: dedicated UIO bank, full UIO, fault and loss-of-effectiveness estimation.

Thin adapter over :class:`ftcfmu.components.diagnosis.Diagnoser` (all maths in the
core).  At a communication point ``t_k`` with inputs ``y_k`` (measurement) and
``u_k`` (the control applied over ``[t_k, t_k + h)``):

* ``r1``, ``r2`` (bank residual vectors) and ``x_hat`` (eq. 21) are computed
  from the current observer state and the *current* ``y`` input: direct
  feedthrough on ``y``;
* ``do_step`` runs ``Diagnoser.step`` (residual evaluation and alarms of
  ``t_k``, fault estimate, gamma estimate, observer update to ``k + 1``) and
  stores ``r_norm``, ``alarm``, ``isolated``, ``detection_time``, ``f_hat``,
  ``gamma_hat``: these change only in ``do_step`` (no direct feedthrough).

The observers are designed for the sampling period ``h``; a communication step
of another size fails (fmi2Discard) with a message naming both.
"""
from __future__ import annotations

import numpy as np

from ftcfmu.components.diagnosis import Diagnoser, DiagnoserConfig
from ftcfmu.components.lti import LTISystem, ModelError, vtol_system
from ftcfmu.components.uio import UIOExistenceError
from pythonfmu.enums import Fmi2Status

# Every FMU vendors the same core under the same name: import all of it now, so that an FMU
# loaded later in this interpreter never needs a module from an extraction dir the importer
# may have deleted since (fmpy.simulate_fmu removes it).
from ftcfmu.fmus.fmi_support import FtcSlave, integer, real, real_matrix, real_vector

_VTOL = vtol_system()
N, P, M, L = _VTOL.n, _VTOL.p, _VTOL.m, _VTOL.l

STATE_UNITS = ("m/s", "m/s", "rad/s", "rad")
STATE_DESC = ("horizontal velocity", "vertical velocity", "pitch rate", "pitch angle")
OUTPUT_UNITS = ("m/s", "m/s", "rad/s", None)
Y_DESC = ("measured horizontal velocity", "measured vertical velocity", "measured pitch rate",
          "measured x[2] + x[3] + x[4] (mixes m/s, rad/s and rad, so no unit)")
ESTIMATORS = ("discrete", "filtered")


class UioBank(FtcSlave):
    """Bank of dedicated UIOs + the paper's full UIO: detection, isolation, estimation."""

    author = "ftcfmu"
    description = ("Fault diagnosis of the VTOL plant: bank of dedicated unknown input observers "
                   "(one per actuator), full UIO state estimate (eq. 21), fault estimate (eq. 22) "
                   "and loss-of-effectiveness estimate (eq. 24)")
    state_attributes = ("dstate", "isolated", "detection_time")

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        s = _VTOL
        self.A, self.B, self.C, self.D = (np.array(M_, dtype=float) for M_ in (s.A, s.B, s.C, s.D))
        self.h = 1e-3
        self.bank_poles = np.array([-20.0, -25.0])
        self.full_poles = np.array([-20.0])
        self.threshold = np.full(P, 1e-6)
        self.hold_time = 0.0
        self.residual_tau = 0.0
        self.estimator = 0
        self.tau = 0.02
        self.tau_gamma = 0.1
        self.u_min = 1e-3
        self.gamma_max = 0.99
        self.disturbance_order = 1
        self.y = np.zeros(M)
        self.u = np.zeros(P)
        self.r_norm = np.zeros(P)
        self.alarm = np.zeros(P)
        self.isolated = 0.0
        self.detection_time = -1.0
        self.f_hat = np.zeros(P)
        self.gamma_hat = np.zeros(P)
        self.dstate = None
        self.diag = None
        self._cache_key = None
        self._cache = None

        real_matrix(self, "A", "A", description="plant state matrix A the observers are designed for")
        real_matrix(self, "B", "B", description="plant actuator matrix B")
        real_matrix(self, "C", "C", description="plant output matrix C")
        real_matrix(self, "D", "D", description="plant disturbance distribution matrix D")
        real(self, "h", causality="parameter", unit="s",
             description="sampling period the observers are designed for; every communication step must equal it")
        real_vector(self, "bank_poles", "bank_poles", causality="parameter", unit="1/s",
                    description=["continuous-time pole 1 of each bank observer (with disturbance_order = 1 "
                                 "each bank observer has order 1)",
                                 "continuous-time pole 2 of each bank observer, used only when "
                                 "disturbance_order = 0 (order 2)"])
        real_vector(self, "full_poles", "full_poles", causality="parameter", unit="1/s",
                    description=["continuous-time pole of the full UIO (order n - l - p = 1)"])
        real_vector(self, "threshold", "threshold", causality="parameter",
                    description=[f"threshold on the residual norm of UIO{i + 1}" for i in range(P)])
        real(self, "hold_time", causality="parameter", unit="s",
             description="the residual norm must stay above threshold this long to raise the latched alarm")
        real(self, "residual_tau", causality="parameter", unit="s",
             description="time constant of the residual-norm low-pass filter (0 = none)")
        integer(self, "estimator", causality="parameter",
                description="fault estimator: 0 = discrete (eq. 22 on the ZOH model), 1 = filtered "
                            "(derivative-free filtered continuous eq. 22)")
        real(self, "tau", causality="parameter", unit="s",
             description="filter time constant of the filtered estimator")
        real(self, "tau_gamma", causality="parameter", unit="s",
             description="window time constant of the gamma least squares (0 = instantaneous ratio)")
        real(self, "u_min", causality="parameter",
             description="gamma estimate held while the mean of u^2 over the window is below u_min^2")
        real(self, "gamma_max", causality="parameter", unit="1",
             description="upper clip of gamma_hat, in [0, 1)")
        integer(self, "disturbance_order", causality="parameter",
                description="0: bank decouples a disturbance held over each step; 1: also its first-order "
                            "variation inside a step")
        real_vector(self, "y", "y", causality="input", unit=OUTPUT_UNITS, description=Y_DESC)
        real_vector(self, "u", "u", causality="input",
                    description=[f"control of actuator {i + 1} applied over the coming step" for i in range(P)])
        ydeps = tuple(f"y[{k + 1}]" for k in range(M))
        for i in range(P):
            real_vector(self, f"r{i + 1}", None, causality="output",
                         unit=OUTPUT_UNITS, depends_on=ydeps,
                         description=[f"residual y - C xhat_{i + 1} of bank observer UIO{i + 1}, "
                                       f"component {k + 1}" for k in range(M)],
                         getter=lambda k, i=i: float(self._instant()[1][i, k]), size=M)
        real_vector(self, "x_hat", None, causality="output", unit=STATE_UNITS, depends_on=ydeps,
                     description=[f"estimated {d} (eq. 21, full UIO)" for d in STATE_DESC],
                     getter=lambda k: float(self._instant()[0][k]), size=N)
        real_vector(self, "r_norm", "r_norm", causality="output", depends_on=(),
                    description=[f"evaluated (filtered) residual norm of UIO{i + 1} at the last step"
                                 for i in range(P)])
        real_vector(self, "alarm", "alarm", causality="output", variability="discrete", depends_on=(),
                    description=[f"latched alarm of UIO{i + 1}: 1 = fault on actuator {i + 1}, else 0"
                                 for i in range(P)])
        real(self, "isolated", causality="output", variability="discrete", depends_on=(),
             description="isolated actuator: 0 = none, i = actuator i, -1 = several")
        real(self, "detection_time", causality="output", variability="discrete", unit="s", depends_on=(),
             description="time of the first alarm (-1 before detection)")
        real_vector(self, "f_hat", "f_hat", causality="output", depends_on=(),
                    description=[f"additive fault estimate of actuator {i + 1} (eq. 22)" for i in range(P)])
        real_vector(self, "gamma_hat", "gamma_hat", causality="output", unit="1", depends_on=(),
                    description=[f"loss-of-effectiveness estimate of actuator {i + 1} (isolated actuators "
                                 "only, else 0)" for i in range(P)])

    # ------------------------------------------------------------ instantaneous
    def _instant(self):
        """(xhat, residuals) from the current observer state and the current ``y`` input."""
        if self.diag is None:
            return np.zeros(N), np.zeros((P, M))
        key = (self.y.tobytes(), self.dstate.tobytes())
        if key != self._cache_key:
            self._cache = (self.diag.xhat(self.dstate, self.y), self.diag.residuals(self.dstate, self.y))
            self._cache_key = key
        return self._cache

    # ------------------------------------------------------------ configuration
    def exit_initialization_mode(self):
        for v in self.vars.values():
            if v.causality.name == "parameter" and isinstance(v.getter(), float):
                val = v.getter()
                self.require(bool(np.isfinite(val)), f"parameter {v.name} = {val} is not finite")
        self.require(self.h > 0, f"h = {self.h} must be > 0")
        self.require(self.estimator in (0, 1), f"estimator = {self.estimator} must be 0 (discrete) or 1 (filtered)")
        self.require(self.disturbance_order in (0, 1), f"disturbance_order = {self.disturbance_order} must be 0 or 1")
        for i in range(P):
            self.require(self.threshold[i] >= 0, f"threshold[{i + 1}] = {self.threshold[i]} must be >= 0")
        try:
            system = LTISystem(self.A.copy(), self.B.copy(), self.C.copy(), self.D.copy())
        except ModelError as exc:
            raise self.config_error(f"plant matrices A, B, C, D: {exc}") from None
        order = system.n - (system.l * (1 + int(self.disturbance_order)) + system.p - 1)
        self.require(0 <= order <= self.bank_poles.size,
                     f"bank observers have order {order}: bank_poles[1..{self.bank_poles.size}] cannot serve it")
        try:
            cfg = DiagnoserConfig(h=float(self.h), bank_poles=tuple(float(p) for p in self.bank_poles[:order]),
                                  full_poles=tuple(float(p) for p in self.full_poles),
                                  threshold=tuple(float(v) for v in self.threshold),
                                  hold_time=float(self.hold_time), residual_tau=float(self.residual_tau),
                                  method=ESTIMATORS[int(self.estimator)], tau=float(self.tau),
                                  tau_gamma=float(self.tau_gamma), u_min=float(self.u_min),
                                  gamma_max=float(self.gamma_max),
                                  disturbance_order=int(self.disturbance_order))
        except ModelError as exc:
            raise self.config_error(f"diagnoser parameters: {exc}") from None
        try:
            self.diag = Diagnoser(system, cfg)
        except UIOExistenceError as exc:
            raise self.config_error(f"{exc} (observer design from parameters A, B, C, D)") from None
        except ModelError as exc:
            raise self.config_error(f"observer design: {exc}") from None
        self.dstate = self.diag.initial_state()

    # ------------------------------------------------------------------ stepping
    def do_step(self, current_time: float, step_size: float) -> bool:
        if abs(step_size - self.h) > 1e-12 * abs(self.h):
            self.log(f"{self.instance_name}: communication step size {step_size!r} differs from the "
                     f"observer design period h = {self.h!r}", status=Fmi2Status.error)
            return False
        self.dstate, out = self.diag.step(self.dstate, current_time, self.y.copy(), self.u.copy())
        self.r_norm = out.norms
        self.alarm = out.alarms
        self.isolated = float(out.isolated)
        self.detection_time = -1.0 if np.isnan(out.detection_time) else float(out.detection_time)
        self.f_hat = out.fhat
        self.gamma_hat = out.gamma_hat
        return True
