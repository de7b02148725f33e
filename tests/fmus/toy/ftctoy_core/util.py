"""Toy helper module (exercises intra-package relative imports)."""

import numpy as np

#: Changed by the tests to produce a second "version" of the core.
SCALE = 1.0


def scaled(m: np.ndarray) -> np.ndarray:
    """Return ``SCALE * m``."""
    return SCALE * m
