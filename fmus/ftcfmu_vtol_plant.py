"""VtolPlant FMU: the faulty, disturbed VTOL plant of eq. (8) with exact ZOH stepping.

Thin adapter over :class:`ftcfmu.components.plant.DiscretePlant` (all maths in the
core).  Over ``[t, t + h]`` the input ``u`` is held; ``do_step`` advances the
true state exactly (``DiscretePlant.step``), then draws one measurement-noise
sample for the new communication point, so that the outputs at ``t + h`` are
``y = C x(t + h) + v_{k+1}``.  After initialisation the outputs are those of
``t0``: ``y = C x0 + v_0`` (noise sample 0), as in
:func:`ftcfmu.components.closed_loop.simulate_closed_loop`.

No output has direct feedthrough.  Hidden state (true ``x``, the current
noise sample, the noise generator's bit-generator state) is part of the FMU
state.
"""
from __future__ import annotations

import functools
from dataclasses import replace

import numpy as np

from ftcfmu.components import paper
from ftcfmu.components.lti import LTISystem, ModelError
from ftcfmu.components.plant import ActuatorFault, DiscretePlant, Disturbance, PlantConfig
from ftcfmu.fmus.fmi_support import FtcSlave, boolean, integer, real, real_matrix, real_vector

_VTOL = paper.vtol_system()
N, P, M, L = _VTOL.n, _VTOL.p, _VTOL.m, _VTOL.l  # 4 states, 2 actuators, 4 outputs, 1 disturbance
OUTPUT_DESC = tuple(f"{d} x[{i + 1}] (+ noise)" for i, d in enumerate(paper.OUTPUT_NAMES[:3])) + (
    f"{paper.OUTPUT_NAMES[3]} (+ noise); {paper.NO_UNIT_NOTE}",)


class VtolPlant(FtcSlave):
    """Faulty, disturbed VTOL aircraft (eq. 8, 29, 30), exact sampled-data stepping."""

    author = "ftcfmu"
    description = ("VTOL aircraft plant x' = A x + B (I - Gamma(t)) u + D d(x, t), y = C x + noise, "
                   "with actuator loss-of-effectiveness faults and a state-dependent disturbance")
    state_attributes = ("noise", "_rng_state")

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        s = _VTOL
        self.A, self.B, self.C, self.D = (np.array(M_, dtype=float) for M_ in (s.A, s.B, s.C, s.D))
        self.x0 = np.zeros(N)
        self.fault_gamma = np.zeros(P)
        self.fault_gamma[paper.FAULT_ACTUATOR] = paper.FAULT_MAGNITUDE
        self.fault_onset = np.full(P, paper.FAULT_ONSET)
        self.fault_ramp = np.zeros(P)
        self.dist_enabled = True
        self.dist_onset = paper.DISTURBANCE_ONSET
        self.dist_gain = np.array(paper.DISTURBANCE_GAIN)
        self.dist_bias = np.array(paper.DISTURBANCE_BIAS)
        self.noise_std = np.zeros(M)
        self.noise_seed = 0
        self.u = np.zeros(P)
        self.x = np.zeros(N)
        self.y = np.zeros(M)
        self.gamma_out = np.zeros(P)
        self.noise = np.zeros(M)
        self._rng_state = None
        self.plant = None
        self._rng = None

        real_matrix(self, "A", "A", description="state matrix A of eq. (8)")
        real_matrix(self, "B", "B", description="actuator matrix B of eq. (8)")
        real_matrix(self, "C", "C", description="output matrix C of eq. (8)")
        real_matrix(self, "D", "D", description="disturbance distribution matrix D of eq. (8)")
        real_vector(self, "x0", "x0", causality="parameter", unit=paper.STATE_UNITS,
                     description=[f"initial {d}" for d in paper.STATE_NAMES])
        real_vector(self, "fault_gamma", "fault_gamma", causality="parameter", variability="tunable", unit="1",
                    description=[f"final loss of effectiveness of actuator {i + 1}, in [0, 1) "
                                 "(0 = healthy, 0.7 = 70 % loss)" for i in range(P)])
        real_vector(self, "fault_onset", "fault_onset", causality="parameter", variability="tunable", unit="s",
                    description=[f"onset time of the fault of actuator {i + 1}" for i in range(P)])
        real_vector(self, "fault_ramp", "fault_ramp", causality="parameter", variability="tunable", unit="s",
                    description=[f"ramp duration of the fault of actuator {i + 1} (0 = abrupt, > 0 = "
                                 "incipient, linear from 0 to fault_gamma)" for i in range(P)])
        boolean(self, "dist_enabled", causality="parameter",
                description="whether the disturbance d = dist_gain x + dist_bias acts from dist_onset")
        real(self, "dist_onset", causality="parameter", unit="s", description="disturbance onset time")
        real_matrix(self, "dist_gain", "dist_gain",
                    description="disturbance state gain, d = dist_gain x + dist_bias (eq. 29)")
        real_vector(self, "dist_bias", "dist_bias", causality="parameter",
                    description="constant part of the disturbance d")
        real_vector(self, "noise_std", "noise_std", causality="parameter", unit=paper.OUTPUT_UNITS,
                     description=[f"standard deviation of the white measurement noise on y[{i + 1}] "
                                   "(0 = none)" for i in range(M)])
        integer(self, "noise_seed", causality="parameter",
                description="seed of the measurement-noise generator (numpy default_rng), >= 0")
        real_vector(self, "u", "u", causality="input", description=list(paper.INPUT_NAMES))
        real_vector(self, "y", "y", causality="output", unit=paper.OUTPUT_UNITS, description=OUTPUT_DESC,
                     depends_on=())
        real_vector(self, "x", "x", causality="output", unit=paper.STATE_UNITS,
                     description=[f"true {d} (no noise)" for d in paper.STATE_NAMES], depends_on=())
        real_vector(self, "gamma", "gamma_out", causality="output", unit="1", depends_on=(),
                    description=[f"true loss of effectiveness of actuator {i + 1} at the current time"
                                 for i in range(P)])

        self.bind_buffer()

    # ------------------------------------------------------------ configuration
    def exit_initialization_mode(self):
        self.check_finite_parameters()
        try:
            system = LTISystem(self.A.copy(), self.B.copy(), self.C.copy(), self.D.copy())
        except ModelError as exc:
            raise self.config_error(f"plant matrices A, B, C, D: {exc}") from None
        faults = self._faults()
        dist = None
        if self.dist_enabled:
            try:
                dist = Disturbance(gain=self.dist_gain.copy(), bias=self.dist_bias.copy(),
                                   onset=float(self.dist_onset))
            except ModelError as exc:
                raise self.config_error(f"dist_gain, dist_bias, dist_onset: {exc}") from None
        try:
            cfg = PlantConfig(system, faults=tuple(faults), disturbance=dist, noise_std=self.noise_std.copy(),
                              seed=int(self.noise_seed), x0=self.x0.copy())
        except ModelError as exc:
            raise self.config_error(f"plant parameters: {exc}") from None
        self.plant = DiscretePlant(cfg)
        self._rng = self.plant.noise_rng()
        self.x[:] = cfg.x0
        self._sample(self._t0)

    def _faults(self) -> tuple[ActuatorFault, ...]:
        """The actuator faults of the parameters ``fault_gamma``, ``fault_onset``, ``fault_ramp``."""
        faults = []
        for i in range(P):
            try:  # the core's fault model owns the rules (gamma in [0, 1), ramp >= 0, finite onset)
                fault = ActuatorFault(actuator=i, magnitude=float(self.fault_gamma[i]),
                                      onset=float(self.fault_onset[i]), ramp=float(self.fault_ramp[i]))
            except ModelError as exc:
                raise self.config_error(f"fault_gamma[{i + 1}], fault_onset[{i + 1}], "
                                        f"fault_ramp[{i + 1}]: {exc}") from None
            if fault.magnitude > 0.0:  # a healthy actuator: no fault object (no step split at its onset)
                faults.append(fault)
        return tuple(faults)

    def set_real(self, vrs, values):
        """Inputs and parameters; a fault parameter set while stepping (``tunable``) acts from the next step.

        That is what lets a campaign branch many fault scenarios from one saved FMU state
        (:mod:`ftcfmu.orchestration.campaign_run`).  The fault model is rebuilt on the
        spot; its state (``x``, the noise generator) is untouched.  A refused value (an
        error status naming it) leaves every fault parameter as it was.
        """
        if self.plant is None or self._fault_vrs.isdisjoint(vrs):
            return super().set_real(vrs, values)
        before = self.fault_gamma.copy(), self.fault_onset.copy(), self.fault_ramp.copy()
        super().set_real(vrs, values)
        try:
            self._refault()
        except Exception:
            self.fault_gamma[:], self.fault_onset[:], self.fault_ramp[:] = before
            raise

    @functools.cached_property
    def _fault_vrs(self) -> frozenset[int]:
        """Value references of ``fault_gamma/onset/ramp[i]`` (found once: set_real runs every step in some hosts)."""
        names = {f"{a}[{i + 1}]" for a in ("fault_gamma", "fault_onset", "fault_ramp") for i in range(P)}
        return frozenset(vr for vr, v in self.vars.items() if v.name in names)

    def _refault(self) -> None:
        """Rebuild the fault model from the fault parameters if they changed (a bad value: an error naming it)."""
        faults = self._faults()
        if faults != self.plant.config.faults:
            self.plant = DiscretePlant(replace(self.plant.config, faults=faults))


    def setup_experiment(self, start_time, stop_time, tolerance):
        self._t0 = float(start_time)

    _t0 = 0.0

    def _sample(self, t: float) -> None:
        """Outputs at communication point ``t``: one new noise sample."""
        self.noise = self.plant.draw_noise(self._rng)
        self.plant.output_into(self.x, self.noise, self.y)
        self.gamma_out[:] = self.plant.gamma(t)

    # ------------------------------------------------------------------ stepping
    def do_step(self, current_time: float, step_size: float) -> bool:
        self.x[:] = self.plant.step(self.x, self.u, current_time, step_size)
        self._sample(current_time + step_size)
        return True

    # ---------------------------------------------------------------- FMU state
    def _get_fmu_state(self):
        # the generator's state is read only here: building it is a dict per call
        self._rng_state = None if self._rng is None else self._rng.bit_generator.state
        return super()._get_fmu_state()

    def _set_fmu_state(self, state):
        super()._set_fmu_state(state)
        if self.plant is not None:  # the fault parameters are tunable: the state may hold others
            self._refault()
        if self._rng is not None and self._rng_state is not None:
            self._rng.bit_generator.state = self._rng_state
