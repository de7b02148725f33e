"""Faulty, disturbed plant of eq. (8) with exact sampled-data stepping.

Fault model (eq. 7, sound version)
----------------------------------
An actuator loss of effectiveness scales the applied input:
``u_eff = (I - Gamma(t)) u`` with ``gamma_i`` in ``[0, 1)``.  In the paper's
additive form ``x' = A x + B (u + f)`` this is ``f = -Gamma u``.  Eq. (7) as
printed, ``f = (I - Gamma) u``, would give the *healthy* plant (Gamma = 0) an
input ``2 u``; we implement ``f = -Gamma u``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import paper
from .lti import LTISystem, ModelError, as_matrix, zoh_affine

__all__ = ["ActuatorFault", "Disturbance", "PlantConfig", "DiscretePlant", "paper_disturbance", "paper_fault"]


@dataclass(frozen=True)
class ActuatorFault:
    """Loss of effectiveness ``gamma`` of one actuator.

    Parameters
    ----------
    actuator : 0-based actuator index.
    magnitude : final loss ``gamma`` in [0, 1) (0.7 = 70 % loss, eq. 30).
    onset : time t_f (s) at which the fault starts.
    ramp : 0 for an abrupt (step) fault; > 0 for an incipient fault growing
        linearly from 0 to ``magnitude`` over ``ramp`` seconds.
    """

    actuator: int
    magnitude: float
    onset: float
    ramp: float = 0.0

    def __post_init__(self) -> None:
        if not (0.0 <= self.magnitude < 1.0):
            raise ModelError(f"fault magnitude gamma[{self.actuator + 1}] = {self.magnitude} must be in [0, 1)")
        if not np.isfinite(self.onset):
            raise ModelError(f"fault onset of actuator {self.actuator + 1} must be finite, got {self.onset}")
        if not (self.ramp >= 0.0 and np.isfinite(self.ramp)):
            raise ModelError(f"fault ramp of actuator {self.actuator + 1} must be >= 0, got {self.ramp}")

    def gamma(self, t: float) -> float:
        """Loss of effectiveness at time ``t``."""
        if t < self.onset:
            return 0.0
        if self.ramp == 0.0 or t >= self.onset + self.ramp:
            return self.magnitude
        return self.magnitude * (t - self.onset) / self.ramp

    def slope(self, t: float) -> float:
        """d gamma / dt on the interval that starts at ``t`` (right derivative)."""
        if self.ramp > 0.0 and self.onset <= t < self.onset + self.ramp:
            return self.magnitude / self.ramp
        return 0.0

    @property
    def breakpoints(self) -> tuple[float, ...]:
        return (self.onset,) if self.ramp == 0.0 else (self.onset, self.onset + self.ramp)


@dataclass(frozen=True)
class Disturbance:
    """Unknown input ``d(t) = gain x(t) + bias`` for ``t >= onset``, else 0 (general eq. 29)."""

    gain: np.ndarray
    bias: np.ndarray
    onset: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "gain", as_matrix("disturbance gain", self.gain))
        bias = np.array(self.bias, dtype=float).reshape(-1)
        if not np.all(np.isfinite(bias)):
            raise ModelError("disturbance bias must be finite")
        if bias.size != self.gain.shape[0]:
            raise ModelError(f"disturbance bias has {bias.size} entries, gain has {self.gain.shape[0]} rows")
        bias.setflags(write=False)
        object.__setattr__(self, "bias", bias)
        if not np.isfinite(self.onset):
            raise ModelError(f"disturbance onset must be finite, got {self.onset}")

    def value(self, x: np.ndarray, t: float) -> np.ndarray:
        """``d(t)`` for state ``x``."""
        if t < self.onset:
            return np.zeros(self.gain.shape[0])
        return self.gain @ x + self.bias


def paper_disturbance(onset: float = paper.DISTURBANCE_ONSET) -> Disturbance:
    """Eq. (29): ``d = 0.5 x2 + 0.2 x3`` from 1 s, entering through ``D = e3``."""
    return Disturbance(gain=paper.DISTURBANCE_GAIN, bias=paper.DISTURBANCE_BIAS, onset=onset)


def paper_fault(magnitude: float = paper.FAULT_MAGNITUDE, onset: float = paper.FAULT_ONSET,
                actuator: int = paper.FAULT_ACTUATOR) -> ActuatorFault:
    """Eq. (30): 70 % loss of actuator 2 from 2 s (``actuator`` is 0-based)."""
    return ActuatorFault(actuator=actuator, magnitude=magnitude, onset=onset)


@dataclass(frozen=True)
class PlantConfig:
    """Everything that defines a plant run: model, faults, disturbance, noise, x0."""

    system: LTISystem
    faults: tuple[ActuatorFault, ...] = ()
    disturbance: Disturbance | None = None
    noise_std: np.ndarray | None = None
    seed: int = 0
    x0: np.ndarray | None = None

    def __post_init__(self) -> None:
        s = self.system
        seen = set()
        for f in self.faults:
            if not (0 <= f.actuator < s.p):
                raise ModelError(f"fault on actuator {f.actuator + 1}: the plant has actuators 1..{s.p}")
            if f.actuator in seen:
                raise ModelError(f"two faults on actuator {f.actuator + 1}")
            seen.add(f.actuator)
        if self.disturbance is not None and self.disturbance.gain.shape != (s.l, s.n):
            raise ModelError(f"disturbance gain has shape {self.disturbance.gain.shape}, expected {(s.l, s.n)} (l, n)")
        std = np.zeros(s.m) if self.noise_std is None else np.broadcast_to(np.array(self.noise_std, float), (s.m,)).copy()
        bad = np.flatnonzero(~(np.isfinite(std) & (std >= 0)))
        if bad.size:
            raise ModelError(f"noise_std[{bad[0] + 1}] = {std[bad[0]]} must be finite and >= 0")
        if not (isinstance(self.seed, (int, np.integer)) and self.seed >= 0):
            raise ModelError(f"noise seed = {self.seed} must be an integer >= 0")
        std.setflags(write=False)
        object.__setattr__(self, "noise_std", std)
        x0 = np.zeros(s.n) if self.x0 is None else np.array(self.x0, float).reshape(-1)
        if x0.shape != (s.n,) or not np.all(np.isfinite(x0)):
            raise ModelError(f"x0 must be {s.n} finite values, got {x0}")
        x0.setflags(write=False)
        object.__setattr__(self, "x0", x0)


@dataclass
class DiscretePlant:
    """Exact sampled-data stepping of the faulty, disturbed plant.

    Over a communication step the input ``u`` is held (ZOH).  The step is split
    at every breakpoint (fault onset, ramp end, disturbance onset); on each piece
    the dynamics are linear with an input affine in time, integrated exactly by
    :func:`~.lti.zoh_affine`.  The matrix exponentials depend only on the
    disturbance regime and the piece length, and are cached: they are computed
    once per regime and step size, so stepping is a few matrix products.
    """

    config: PlantConfig
    _cache: dict = field(default_factory=dict, init=False, repr=False)

    def __post_init__(self) -> None:
        bps = {b for f in self.config.faults for b in f.breakpoints}
        if self.config.disturbance is not None:
            bps.add(self.config.disturbance.onset)
        self._breakpoints = np.array(sorted(bps))

    # ------------------------------------------------------------------ model
    def gamma(self, t: float) -> np.ndarray:
        """Loss-of-effectiveness vector ``gamma(t)`` (p,)."""
        g = np.zeros(self.config.system.p)
        for f in self.config.faults:
            g[f.actuator] = f.gamma(t)
        return g

    def _gamma_slope(self, t: float) -> np.ndarray:
        g = np.zeros(self.config.system.p)
        for f in self.config.faults:
            g[f.actuator] = f.slope(t)
        return g

    def _matrices(self, disturbed: bool, dt: float):
        key = (disturbed, round(dt, 15))
        mats = self._cache.get(key)
        if mats is None:
            s = self.config.system
            A = s.A + (s.D @ self.config.disturbance.gain if disturbed else 0.0)
            Baug = np.hstack([s.B, s.D])  # inputs: effective u, constant bias
            mats = zoh_affine(A, Baug, dt)
            self._cache[key] = mats
        return mats

    # --------------------------------------------------------------- stepping
    def step(self, x: np.ndarray, u: np.ndarray, t: float, h: float) -> np.ndarray:
        """State at ``t + h`` from state ``x`` at ``t`` with ``u`` held over the step."""
        s, dist = self.config.system, self.config.disturbance
        u = np.asarray(u, float)
        eps = 1e-9 * h
        cuts = [t] + [b for b in self._breakpoints if t + eps < b < t + h - eps] + [t + h]
        for a, b in zip(cuts[:-1], cuts[1:]):
            mid = 0.5 * (a + b)
            disturbed = dist is not None and mid >= dist.onset
            Phi, G0, G1 = self._matrices(disturbed, b - a)
            g0 = self._gamma_at_piece(a, b)
            slope = self._gamma_slope(mid)
            inp0 = np.concatenate([(1.0 - g0) * u, dist.bias if disturbed else np.zeros(s.l)])
            inp1 = np.concatenate([-slope * u, np.zeros(s.l)])
            x = Phi @ x + G0 @ inp0 + G1 @ inp1
        return x

    def _gamma_at_piece(self, a: float, b: float) -> np.ndarray:
        """gamma at the start of a piece, taken as the right limit (onset inside counts)."""
        g = np.zeros(self.config.system.p)
        mid = 0.5 * (a + b)
        for f in self.config.faults:
            if mid < f.onset:
                continue
            g[f.actuator] = f.gamma(a) if f.ramp > 0 else f.magnitude
        return g

    def output(self, x: np.ndarray, noise: np.ndarray | None = None) -> np.ndarray:
        """``y = C x (+ noise)``."""
        y = self.config.system.C @ x
        return y if noise is None else y + noise

    def noise_rng(self) -> np.random.Generator:
        """A fresh, seeded generator for the measurement noise."""
        return np.random.default_rng(self.config.seed)

    def draw_noise(self, rng: np.random.Generator) -> np.ndarray:
        """One noise sample (m,); draws nothing when every std is zero."""
        std = self.config.noise_std
        if not np.any(std):
            return np.zeros_like(std)
        return std * rng.standard_normal(std.size)

    def derivative(self, x: np.ndarray, u: np.ndarray, t: float) -> np.ndarray:
        """``x'`` at time ``t`` (for reference integrations and the exact-ydot estimator)."""
        s, dist = self.config.system, self.config.disturbance
        dx = s.A @ x + s.B @ ((1.0 - self.gamma(t)) * np.asarray(u, float))
        if dist is not None:
            dx = dx + s.D @ dist.value(x, t)
        return dx
