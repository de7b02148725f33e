"""Toy FMU slave used to prove the build infrastructure (tests only).

Discrete system with a hidden numpy state ``x``::

    x[k+1] = a x[k] + dt * SCALE * K u[k]      y = x      e = u1 + u2

``y`` has no direct feedthrough, ``e`` has.  ``n_steps`` counts steps and
``saturated`` tells whether ``max|x| > x_max``.  ``|a| < 1`` is checked at
``exit_initialization_mode``.
"""

from __future__ import annotations

import numpy as np

from ftcfmu.fmus.fmi_support import FtcSlave, boolean, integer, real, real_matrix, real_vector
from ftctoy_core import dynamics
from ftctoy_core.dynamics import step


class FtcToyGain(FtcSlave):
    """Toy discrete gain system (see module docstring)."""

    author = "ftcfmu"
    description = "ftcfmu build-infrastructure toy"
    state_attributes = ("x", "n_steps", "saturated")

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = np.zeros(2)
        self.y = np.zeros(2)
        self.K = np.array([[1.0, 0.5], [-0.25, 2.0]])
        self.x = np.zeros(2)
        self.a = 0.9
        self.x_max = 10.0
        self.n_steps = 0
        self.saturated = False
        self.scale = dynamics.SCALE

        real(self, "a", causality="parameter", unit="1", description="pole, |a| < 1")
        real(self, "x_max", causality="parameter", unit="m/s", description="saturation flag threshold")
        real_matrix(self, "K", "K", unit="1", description="input gain")
        real_vector(self, "u", "u", causality="input", unit="m/s", description="input")
        real_vector(self, "y", "y", causality="output", unit="m/s", description="state",
                    depends_on=())
        real(self, "e", causality="output", unit="m/s", description="u[1] + u[2]",
             getter=lambda: float(self.u[0] + self.u[1]), depends_on=("u[1]", "u[2]"))
        integer(self, "n_steps", causality="output", description="number of steps taken",
                depends_on=())
        boolean(self, "saturated", causality="output", description="max|x| > x_max",
                depends_on=())
        real(self, "scale", causality="output", variability="constant", initial="exact",
             unit="1", description="core SCALE constant (identifies the vendored version)",
             depends_on=())

    def exit_initialization_mode(self):
        self.require(abs(self.a) < 1.0, f"parameter a must satisfy |a| < 1 (got a={self.a!r})")
        self.require(self.x_max > 0.0, f"parameter x_max must be > 0 (got {self.x_max!r})")

    def do_step(self, current_time: float, step_size: float) -> bool:
        self.x = step(self.x, self.u, self.K, self.a, step_size)
        self.y[:] = self.x
        self.n_steps += 1
        self.saturated = bool(np.max(np.abs(self.x)) > self.x_max)
        return True
