"""Toy discrete dynamics x+ = a x + dt * SCALE * K u."""

import numpy as np

from .util import SCALE, scaled


def step(x: np.ndarray, u: np.ndarray, K: np.ndarray, a: float, dt: float) -> np.ndarray:
    """One step of ``x+ = a x + dt * SCALE * K @ u``.

    Parameters
    ----------
    x, u : ndarray, shape (2,)
    K : ndarray, shape (2, 2)
    a : float
        Pole, must satisfy ``|a| < 1``.
    dt : float
        Step size.

    Returns
    -------
    ndarray, shape (2,)
    """
    return a * x + dt * (scaled(K) @ u)


__all__ = ["SCALE", "step"]
