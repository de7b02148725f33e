"""Adaptive residual threshold valid for every plant within a stated model uncertainty.

Uncertainty model (docs/model_mismatch.md): the true plant is ``x' = (A + dA) x +
(B + dB) u_eff + D d`` with ``|dA| <= rho_A |A|`` and ``|dB| <= rho_B |B|``
elementwise, ``u_eff = (1 - gamma) u`` and ``D`` exact.  Written around the
nominal model the mismatch is one more unknown input ``eta = dA x + dB u_eff``::

    x' = A x + B u_eff + D d + eta,     |eta(t)| <= rho_A |A| |x(t)| + rho_B |B| |u|     (elementwise)

Over a step the plant the bank sees (exact ZOH of the nominal model) gets the
extra term ``xi_k = int_0^h e^{A (h - s)} eta(t_k + s) ds`` and, as
``|e^{A s}| <= e^{|A| s}`` elementwise (the exponential series term by term),
``|xi_k| <= Gp b_k`` with ``Gp = int_0^h e^{|A| s} ds`` and ``b_k`` the bound
of ``|eta|`` over the step.  The nominal part of the plant is decoupled by
bank observer ``UIO_i`` exactly (the residual fact of :mod:`~.uio`); its error
``e = w - xbar1`` then obeys ``e_{k+1} = F e_k - Tinv_1 xi_k`` and ``r_k = -Q
C~1 e_k``, so ``r_k = sum_{j>=1} M_j xi_{k-j}`` with ``M_j = Q C~1 F^{j-1}
Tinv_1``.  With ``F = V diag(lam) V^-1``, ``M_j = sum_l c_l lam_l^{j-1} g_l``
(``c_l = Q C~1 V[:, l]``, ``g_l = (V^-1 Tinv_1)[l]``) and the triangle
inequality give the positive majorant filter (one state per observer mode)::

    s_{l,k} = |lam_l| s_{l,k-1} + |g_l| Gp b_{k-1},     |r_k| <= beta_k = sum_l |c_l| s_{l,k}

(exact, i.e. ``sum_j |M_j|``, for a first-order observer, the VTOL bank's
default).  The residual low-pass maps ``beta`` through the same positive filter
and the alarm compares ``||rf_k||`` with ``threshold + ||beta_f,k||``: the
residual is linear in noise and mismatch, so the noise threshold and the
mismatch bound add.

The state in ``b_k`` is the measured one, ``x = C^+ y`` (so ``C`` must have
full column rank), with ``|x - C^+ y| <= |C^+| noise_bound``; over the step
``|x(t)| <= (1 + CURVATURE_MARGIN) max(|x_k|, |x_{k+1}|)``: the chord bounds
``|x|`` up to the intra-step bulge ``h^2 |x''| / 8``, a relative ``O(h^2
||A||^2)`` term (about 1e-6 for the VTOL at h = 1 ms) that the margin covers.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .lti import LTISystem, ModelError, zoh
from .uio import UIODesign

__all__ = ["MismatchBound", "uncertainty_bounds", "draw_plant", "CURVATURE_MARGIN"]

#: Relative margin on the chord bound of |x| over a step (the intra-step bulge, module docstring).
CURVATURE_MARGIN = 1e-3
#: a relative elementwise bound must stay below this: at 100 % an entry of A or B may vanish or change
#: sign, i.e. there is no model left to decouple with
MAX_UNCERTAINTY = 1.0


def uncertainty_bounds(rho: float, rho_A: float | None = None, rho_B: float | None = None) -> tuple[float, float]:
    """``(rho_A, rho_B)``: the per-matrix bounds, each defaulting to ``rho`` (None or < 0 = the default)."""
    ra = rho if rho_A is None or rho_A < 0 else rho_A
    rb = rho if rho_B is None or rho_B < 0 else rho_B
    for name, v in (("model_uncertainty_A", ra), ("model_uncertainty_B", rb)):
        if not (v >= 0 and np.isfinite(v)):
            raise ModelError(f"{name} = {v} must be finite and >= 0")
    return float(ra), float(rb)


@dataclass(frozen=True)
class MismatchBound:
    """The majorant filter of the module docstring for a whole bank (all observers' modes stacked).

    Attributes
    ----------
    lam : (R,) moduli of the observer poles, R = sum of the bank orders.
    G : (R, n) ``|g_l| Gp`` rows (one per mode).
    Cm : (p m, R) ``|c_l|`` columns (observer i's modes in rows ``i m .. (i + 1) m``).
    Ax : (n, n) ``(1 + CURVATURE_MARGIN) rho_A |A|``; ``Bu`` : (n, p) ``rho_B |B|``; ``b0`` : (n,) ``rho_A |A| |C^+| noise_bound``.
    Cp : (n, m) ``C^+`` (the state from the measurement).
    GAB, c0 : ``G [Ax, Bu]`` (R, n + p) and ``G b0`` (R,): the step's input map in one product.
    """

    lam: np.ndarray
    G: np.ndarray
    Cm: np.ndarray
    Ax: np.ndarray
    Bu: np.ndarray
    b0: np.ndarray
    Cp: np.ndarray
    GAB: np.ndarray
    c0: np.ndarray

    @classmethod
    def design(cls, system: LTISystem, bank: tuple[UIODesign, ...], h: float, rho_A: float, rho_B: float,
               noise_bound=0.0) -> "MismatchBound":
        """Build the filter for the bank designed at period ``h`` (module docstring for the derivation).

        Raises
        ------
        ModelError
            ``C`` without full column rank (the state is not known from ``y``)
            or an observer matrix ``F`` that is not diagonalisable.
        """
        s = system
        rank = np.linalg.matrix_rank(s.C)
        if rank < s.n:
            raise ModelError(f"model_uncertainty needs the state from the measurement: rank(C) = {rank} < n = {s.n}")
        nb = np.broadcast_to(np.asarray(noise_bound, float), (s.m,))
        if not np.all(np.isfinite(nb) & (nb >= 0)):
            raise ModelError(f"noise_bound = {nb.tolist()} must be finite and >= 0")
        Cp = np.linalg.pinv(s.C)
        _, Gp = zoh(np.abs(s.A), np.eye(s.n), h)  # int_0^h e^{|A| s} ds >= |int_0^h e^{A s} ds|
        lam, G, Cm = [], [], np.zeros((s.p * s.m, sum(b.order for b in bank)))
        col = 0
        for i, b in enumerate(bank):
            if b.order == 0:
                continue
            ev, V = np.linalg.eig(b.F)
            if np.linalg.cond(V) > 1e8:
                raise ModelError(f"bank observer UIO{i + 1}: F is not diagonalisable (cond(V) = "
                                 f"{np.linalg.cond(V):.3g}): give distinct poles")
            c = b.Q @ b.C1t @ V  # (m, r)
            g = np.linalg.solve(V, b.Tinv[:b.order])  # (r, n)
            lam.append(np.abs(ev))
            G.append(np.abs(g) @ Gp)
            Cm[i * s.m:(i + 1) * s.m, col:col + b.order] = np.abs(c)
            col += b.order
        G = np.vstack(G)
        Ax, Bu = (1.0 + CURVATURE_MARGIN) * rho_A * np.abs(s.A), rho_B * np.abs(s.B)
        b0 = rho_A * np.abs(s.A) @ (np.abs(Cp) @ nb)
        out = cls(np.concatenate(lam), G, Cm, Ax, Bu, b0, Cp, G @ np.hstack([Ax, Bu]), G @ b0)
        for v in vars(out).values():
            v.setflags(write=False)
        return out

    @property
    def order(self) -> int:
        """Number of filter states (sum of the bank orders)."""
        return self.lam.size

    def step(self, s: np.ndarray, xu_prev: np.ndarray, x_now: np.ndarray) -> np.ndarray:
        """``s_k`` from ``s_{k-1}``, ``xu_prev = [|x_{k-1}|; |u_{k-1}|]`` and ``|x_k|`` (new array).

        ``b_{k-1} = Ax max(|x_{k-1}|, |x_k|) + Bu |u_{k-1}| + b0`` enters as
        one product, ``GAB [max(..); |u_{k-1}|] + c0``; ``xu_prev`` is overwritten.
        """
        n = x_now.size
        np.maximum(xu_prev[:n], x_now, out=xu_prev[:n])
        return self.lam * s + self.GAB @ xu_prev + self.c0


def draw_plant(system: LTISystem, rho_A: float, rho_B: float, rng: np.random.Generator) -> LTISystem:
    """A random plant within the bound: ``A (1 + rho_A U)``, ``B (1 + rho_B U)``, ``U`` uniform in [-1, 1].

    Elementwise and independent; ``A`` is drawn before ``B`` (one generator,
    so a seed gives the same plant everywhere).  ``C`` and ``D`` are kept.
    """
    A = system.A * (1.0 + rho_A * rng.uniform(-1.0, 1.0, system.A.shape))
    B = system.B * (1.0 + rho_B * rng.uniform(-1.0, 1.0, system.B.shape))
    return LTISystem(A, B, system.C, system.D)
