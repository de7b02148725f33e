"""Helpers shared by the core tests: the paper scenario run and the settling time."""
import numpy as np

from ftcfmu.components import closed_loop
from ftcfmu.components.diagnosis import DiagnoserConfig

H = 1e-3
STOP = 4.0
FAULT_T = 2.0


def paper_run(actuator: int, activation: str = "settled", config: DiagnoserConfig | None = None):
    """VTOL, eq. 29 disturbance from 1 s, 70 % loss on ``actuator`` (0-based) at 2 s."""
    return closed_loop.paper_closed_loop(STOP, h=H, actuator=actuator, onset=FAULT_T, activation=activation,
                                         diagnoser=config)


def settling_time(t: np.ndarray, g: np.ndarray, target: float, band: float) -> float:
    """First time after which |g - target| <= band for good (nan if never)."""
    return closed_loop.settling_time(t, g - target, band)
