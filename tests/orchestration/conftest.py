"""Session fixtures: build the toy FMUs once into a temporary directory."""
from __future__ import annotations

import textwrap
import warnings
from pathlib import Path

import numpy as np
import pytest

from tests.fixtures.build import build_all
from ftcfmu.orchestration.system import SystemFileWarning

H = 0.01
AD = np.array([[1.0, H], [0.0, 1.0]])
BD = np.array([H * H / 2, H])
K = np.array([4.0, 2.0])
G = 1.0
X0 = np.array([0.5, 0.0])


@pytest.fixture(scope="session")
def fmus(tmp_path_factory) -> dict[str, Path]:
    return build_all(tmp_path_factory.mktemp("fixture_fmus"))


def write_system(dir_: Path, name: str, text: str) -> Path:
    p = dir_ / name
    p.write_text(textwrap.dedent(text))
    return p


@pytest.fixture
def ramp_system(tmp_path, fmus) -> Path:
    """ramp (slope 1) -> forward-Euler integrator; int.enable left unconnected."""
    return write_system(tmp_path, "ramp.toml", f"""
        connections = ["ramp.y -> int.u"]
        [experiment]
        stop = 1.0
        step = 0.1
        [components.ramp]
        fmu = "{fmus['ftcfix_ramp']}"
        [components.int]
        fmu = "{fmus['ftcfix_integrator']}"
        """)


@pytest.fixture
def toy_system(tmp_path, fmus) -> Path:
    """Native C LTI plant (double integrator) + pythonfmu state feedback u = g - K x."""
    return write_system(tmp_path, "toy.toml", f"""
        name = "toy"
        connections = ["plant.meas_0 -> ctrl.x[1]", "plant.meas_1 -> ctrl.x[2]",
                       "ctrl.u[1] -> plant.act_cmd_0"]
        [experiment]
        stop = 1.0
        step = {H}
        algorithm = "gauss-seidel"
        [components.ctrl]
        fmu = "{fmus['ftcfix_statefb']}"
        parameters = {{ K = [[{K[0]}, {K[1]}]], g = {G} }}
        [components.plant]
        fmu = "{fmus['ftcfix_cplant']}"
        parameters = {{ Ad_12 = {AD[0, 1]}, Bd_11 = {BD[0]}, Bd_21 = {BD[1]}, x0_1 = {X0[0]} }}
        """)


def toy_expected(n: int, algorithm: str) -> np.ndarray:
    """States x_k of the toy closed loop, k = 0..n (analytic recursion)."""
    x = np.zeros((n + 1, 2))
    x[0] = X0
    u_prev = G - K @ X0          # controller output after initialisation
    for k in range(n):
        if algorithm == "gauss-seidel":
            u = G - K @ x[k]     # plant steps first with u(t_k) = g - K x_k
        else:
            u = u_prev           # Jacobi: controller output at t_k, computed from x_{k-1}
            u_prev = G - K @ x[k]
        x[k + 1] = AD @ x[k] + BD * u
    return x


@pytest.fixture(autouse=True)
def _quiet_unconnected():
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*unconnected input", category=SystemFileWarning)
        yield
