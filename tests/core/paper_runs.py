"""Helpers shared by the core tests: the paper scenario run and the settling time."""
import numpy as np

from components.closed_loop import simulate_closed_loop
from components.diagnosis import Diagnoser, DiagnoserConfig
from components.lti import vtol_system
from components.pim import PAPER_E, Accommodator, ActivationConfig, PimDesign, paper_reference_model
from components.plant import DiscretePlant, PlantConfig, paper_disturbance, paper_fault

H = 1e-3
STOP = 4.0
FAULT_T = 2.0


def paper_run(actuator: int, activation: str = "settled", config: DiagnoserConfig | None = None):
    """VTOL, eq. 29 disturbance from 1 s, 70 % loss on ``actuator`` (0-based) at 2 s."""
    s = vtol_system()
    plant = DiscretePlant(PlantConfig(s, faults=(paper_fault(actuator=actuator, onset=FAULT_T),),
                                      disturbance=paper_disturbance()))
    diag = Diagnoser(s, config or DiagnoserConfig(h=H))
    ctrl = Accommodator(PimDesign(s, paper_reference_model(s), PAPER_E), ActivationConfig(test=activation), H)
    return simulate_closed_loop(plant, diag, ctrl, STOP, H), diag


def settling_time(t: np.ndarray, g: np.ndarray, target: float, band: float) -> float:
    """First time after which |g - target| <= band for good (nan if never)."""
    bad = np.flatnonzero(np.abs(g - target) > band)
    if bad.size == 0:
        return float(t[0])
    return float(t[bad[-1] + 1]) if bad[-1] + 1 < len(t) else float("nan")
