"""The paper's case study (section 4): every scenario value, defined once.

The VTOL matrices are :func:`~.lti.vtol_system` (eq. 8 as printed); this module
holds the rest of the scenario and the physical meaning of the VTOL signals.
The core's constructors (:func:`~.plant.paper_fault`,
:func:`~.plant.paper_disturbance`, :func:`~.pim.paper_reference_model`,
:func:`~.closed_loop.paper_closed_loop`), the three FMU slaves' start values and
the case study all read these names; nothing else writes the numbers.
Indices are 0-based here (``FAULT_ACTUATOR = 1`` is actuator 2).
"""
from __future__ import annotations

import numpy as np

from .lti import vtol_system

__all__ = ["vtol_system", "H", "STOP", "E", "KN", "DISTURBANCE_GAIN", "DISTURBANCE_BIAS", "DISTURBANCE_ONSET",
           "FAULT_ACTUATOR", "FAULT_MAGNITUDE", "FAULT_ONSET", "STATE_UNITS", "STATE_NAMES", "OUTPUT_UNITS",
           "OUTPUT_NAMES", "NO_UNIT_NOTE", "INPUT_NAMES"]


def _frozen(a) -> np.ndarray:
    arr = np.array(a, dtype=float)
    arr.setflags(write=False)
    return arr


H = 1e-3  #: sampling period / communication step (s)
STOP = 7.0  #: end of the scenario (s)

E = _frozen([0.5, 1.0])  #: reference input, G_n e of eq. (28)
KN = _frozen([[7.5417, 0.5117, -1.8532, -7.5164],
              [4.4390, 0.3060, -0.9332, -3.7883]])  #: nominal feedback gain of eq. (28)

DISTURBANCE_GAIN = _frozen([[0.0, 0.5, 0.2, 0.0]])  #: eq. (29): d = 0.5 x2 + 0.2 x3 ...
DISTURBANCE_BIAS = _frozen([0.0])  #: ... with no constant part
DISTURBANCE_ONSET = 1.0  #: (s)

FAULT_ACTUATOR = 1  #: eq. (30): actuator 2 (0-based index) ...
FAULT_MAGNITUDE = 0.7  #: ... loses 70 % of its effectiveness ...
FAULT_ONSET = 2.0  #: ... from 2 s

# Physical meaning of the VTOL signals (section 4), for FMU units and descriptions.
STATE_NAMES = ("horizontal velocity", "vertical velocity", "pitch rate", "pitch angle")
STATE_UNITS = ("m/s", "m/s", "rad/s", "rad")
OUTPUT_NAMES = ("measured horizontal velocity", "measured vertical velocity", "measured pitch rate",
                "measured x[2] + x[3] + x[4]")
NO_UNIT_NOTE = "mixes m/s, rad/s and rad, so no unit"  #: why y[4] has no unit
OUTPUT_UNITS = ("m/s", "m/s", "rad/s", None)
INPUT_NAMES = ("collective pitch command (actuator 1)", "longitudinal cyclic command (actuator 2)")
