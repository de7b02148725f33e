"""PimController FMU: Pseudo-Inverse Method accommodation (eq. 3-5, 25-26) and its activation.

Thin adapter over :class:`ftcfmu.components.pim.Accommodator` (all maths in the core).
``u = G e - K x_hat`` with the gains in force: direct feedthrough on
``x_hat``.  ``do_step(t, h)`` updates the activation test and, once active,
the gains from ``gamma_hat`` and the isolation signal ``alarm`` at ``t``
(eq. 25 on line); ``mode``, ``activation_time`` and ``refusals`` change only
there.  ``gamma_true`` is read only by the oracle activation test.
"""
from __future__ import annotations

import numpy as np
from pythonfmu.enums import Fmi2Status

from ftcfmu.components.lti import LTISystem, ModelError, vtol_system
from ftcfmu.components.pim import (ACTIVATION_TESTS, PAPER_E, PAPER_KN, Accommodator, ActivationConfig, PimDesign,
                            ReferenceModel, paper_reference_model)
# Every FMU vendors the same core under the same name: import all of it now, so that an FMU
# loaded later in this interpreter never needs a module from an extraction dir the importer
# may have deleted since (fmpy.simulate_fmu removes it).
from ftcfmu.fmus.fmi_support import FtcSlave, integer, real, real_matrix, real_vector

_VTOL = vtol_system()
N, P = _VTOL.n, _VTOL.p
Q = P  # reference inputs e (N = B by default)

STATE_UNITS = ("m/s", "m/s", "rad/s", "rad")
STATE_DESC = ("horizontal velocity", "vertical velocity", "pitch rate", "pitch angle")


class PimController(FtcSlave):
    """PIM state-feedback controller with on-line reconfiguration after fault isolation."""

    author = "ftcfmu"
    description = ("Pseudo-inverse-method fault-tolerant controller u = G e - K x_hat: nominal gains "
                   "(eq. 3-5) before activation, reconfigured gains K_r, G_r (eq. 25-26) from gamma_hat after")
    state_attributes = ("cstate",)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        s = _VTOL
        self.A = np.array(s.A, dtype=float)
        self.B = np.array(s.B, dtype=float)
        self.e = np.array(PAPER_E, dtype=float)
        self.Kn = np.array(PAPER_KN, dtype=float)
        self.gain_source = 0
        self.M = self.A - self.B @ self.Kn
        self.N = self.B.copy()
        self.activation_test = 0
        self.delta_th = 1e-3
        self.delta_settle = 1e-3
        self.window = 0.05
        self.gamma_min = 0.01
        self.h = 1e-3
        self.x_hat = np.zeros(N)
        self.gamma_hat = np.zeros(P)
        self.alarm = np.zeros(P)
        self.gamma_true = np.zeros(P)
        self.cstate = None
        self.ctrl = None

        real_matrix(self, "A", "A", description="plant state matrix A (eq. 25)")
        real_matrix(self, "B", "B", description="plant actuator matrix B (eq. 25)")
        real_vector(self, "e", "e", causality="parameter",
                    description=[f"reference input e[{i + 1}] of the reference model x' = M x + N e"
                                 for i in range(Q)])
        real_matrix(self, "Kn", "Kn", description="nominal feedback gain K_n of eq. (28); with gain_source = 0 "
                                                  "it defines the reference model M = A - B Kn, N = B")
        integer(self, "gain_source", causality="parameter",
                description="reference model: 0 = M = A - B Kn, N = B (paper, eq. 28); 1 = parameters M, N")
        real_matrix(self, "M", "M", description="reference-model state matrix (used when gain_source = 1)")
        real_matrix(self, "N", "N", description="reference-model input matrix (used when gain_source = 1)")
        integer(self, "activation_test", causality="parameter",
                description="when to switch to the accommodating control: 0 = settled gamma_hat (online), "
                            "1 = oracle |gamma_true - gamma_hat| <= delta_th (simulation only), "
                            "2 = immediately at isolation, 3 = never")
        real(self, "delta_th", causality="parameter", unit="1",
             description="oracle test tolerance on |gamma_true - gamma_hat|")
        real(self, "delta_settle", causality="parameter", unit="1",
             description="settled test: maximum spread of gamma_hat over the window")
        real(self, "window", causality="parameter", unit="s", description="settled test window length")
        real(self, "gamma_min", causality="parameter", unit="1",
             description="settled test: minimum gamma_hat of the isolated actuators")
        real(self, "h", causality="parameter", unit="s",
             description="sampling period (the activation window counts samples of h); every "
                         "communication step must equal it")
        real_vector(self, "x_hat", "x_hat", causality="input", unit=STATE_UNITS,
                     description=[f"estimated {d}" for d in STATE_DESC])
        real_vector(self, "gamma_hat", "gamma_hat", causality="input", unit="1",
                    description=[f"loss-of-effectiveness estimate of actuator {i + 1}" for i in range(P)])
        real_vector(self, "alarm", "alarm", causality="input",
                    description=[f"isolation signal of actuator {i + 1} (> 0.5 = faulty)" for i in range(P)])
        real_vector(self, "gamma_true", "gamma_true", causality="input", unit="1",
                    description=[f"true loss of effectiveness of actuator {i + 1} (oracle test only)"
                                 for i in range(P)])
        xdeps = tuple(f"x_hat[{k + 1}]" for k in range(N))
        real_vector(self, "u", None, causality="output", depends_on=xdeps,
                     description=[f"control of actuator {i + 1}, u = G e - K x_hat" for i in range(P)],
                     getter=lambda k: float(self._control()[k]), size=P)
        real(self, "mode", causality="output", variability="discrete", depends_on=(),
             getter=lambda: 0.0 if self.cstate is None else float(self.ctrl.active(self.cstate)),
             description="0 = nominal control, 1 = accommodating (reconfigured) control")
        real(self, "activation_time", causality="output", variability="discrete", unit="s", depends_on=(),
             getter=self._activation_time, description="time the accommodation was activated (-1 before)")
        real(self, "refusals", causality="output", variability="discrete", depends_on=(),
             getter=lambda: 0.0 if self.cstate is None else float(self.ctrl.refusals(self.cstate)),
             description="number of refused reconfigurations (unstable A - B(I - Gamma)K_r or gamma outside [0, 1))")

    def _control(self) -> np.ndarray:
        if self.cstate is None:
            return np.zeros(P)
        return self.ctrl.control(self.cstate, self.x_hat)

    def _activation_time(self) -> float:
        if self.cstate is None:
            return -1.0
        t = self.ctrl.activation_time(self.cstate)
        return -1.0 if np.isnan(t) else t

    # ------------------------------------------------------------ configuration
    def exit_initialization_mode(self):
        for v in self.vars.values():
            if v.causality.name == "parameter" and isinstance(v.getter(), float):
                val = v.getter()
                self.require(bool(np.isfinite(val)), f"parameter {v.name} = {val} is not finite")
        self.require(self.gain_source in (0, 1), f"gain_source = {self.gain_source} must be 0 or 1")
        self.require(0 <= self.activation_test < len(ACTIVATION_TESTS),
                     f"activation_test = {self.activation_test} must be 0 (settled), 1 (oracle), "
                     "2 (immediate) or 3 (never)")
        self.require(self.h > 0, f"h = {self.h} must be > 0")
        try:
            # C, D are not used by the PIM (eq. 3-5, 25): identity output, no disturbance
            system = LTISystem(self.A.copy(), self.B.copy(), np.eye(N), None)
        except ModelError as exc:
            raise self.config_error(f"plant matrices A, B: {exc}") from None
        try:
            ref = (paper_reference_model(system, self.Kn.copy()) if self.gain_source == 0
                   else ReferenceModel(self.M.copy(), self.N.copy()))
            design = PimDesign(system, ref, self.e.copy())
            act = ActivationConfig(test=ACTIVATION_TESTS[int(self.activation_test)], delta_th=float(self.delta_th),
                                   delta_settle=float(self.delta_settle), window=float(self.window),
                                   gamma_min=float(self.gamma_min))
            self.ctrl = Accommodator(design, act, float(self.h))
        except ModelError as exc:
            raise self.config_error(f"controller parameters: {exc}") from None
        self.cstate = self.ctrl.initial_state()

    # ------------------------------------------------------------------ stepping
    def do_step(self, current_time: float, step_size: float) -> bool:
        if abs(step_size - self.h) > 1e-12 * abs(self.h):
            self.log(f"{self.instance_name}: communication step size {step_size!r} differs from the "
                     f"sampling period h = {self.h!r}", status=Fmi2Status.error)
            return False
        oracle = ACTIVATION_TESTS[int(self.activation_test)] == "oracle"
        self.cstate = self.ctrl.step(self.cstate, current_time, self.gamma_hat.copy(), self.alarm.copy(),
                                     self.gamma_true.copy() if oracle else None)
        return True
