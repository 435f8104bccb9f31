"""What a sampled controller measures: encoder quantization and Gaussian noise; torque saturation."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Mapping

import numpy as np

from .estimation import KinematicKalmanFilter


VELOCITY_ESTIMATORS = ("alpha-beta", "kalman")


@dataclass
class Sensors:
    """Quantize the named positions to 2 pi / counts_per_rev (an encoder: floor to the last count) and add
    zero-mean Gaussian noise of the given standard deviation to any named state. Velocities are the true ones
    plus their noise, unless a velocity estimator is chosen: then each encoder's velocity is estimated from its
    quantized positions at the sampling period, by

    - velocity="alpha-beta": a critically damped alpha-beta filter of bandwidth velocity_bandwidth (rad/s);
    - velocity="kalman": the modified kinematic Kalman filter (9.6)-(9.8), its V_a, V_max, V_min, alpha from
      kalman (a dict of KinematicKalmanFilter's keywords; defaults those of Sect. 9.6).

    velocity_bandwidth alone (velocity=None) means the alpha-beta filter, as before."""

    counts_per_rev: Mapping[str, int] = field(default_factory=dict)
    noise_std: Mapping[str, float] = field(default_factory=dict)
    seed: int = 0
    velocity_bandwidth: float | None = None
    period: float = 1e-3
    velocity: str | None = None
    kalman: Mapping[str, float] = field(default_factory=dict)

    def _estimator(self, model: str):
        """The chosen velocity estimator's name (None for none), its settings checked."""
        kind = self.velocity or ("alpha-beta" if self.velocity_bandwidth is not None else None)
        if kind is not None and kind not in VELOCITY_ESTIMATORS:
            raise ValueError(f"{model}: velocity estimator must be one of {', '.join(VELOCITY_ESTIMATORS)} (or None "
                             f"for the true velocities), got {kind!r}")
        if kind == "alpha-beta" and not (self.velocity_bandwidth is not None and self.velocity_bandwidth > 0):
            raise ValueError(f"{model}: velocity_bandwidth must be > 0 rad/s for the alpha-beta estimator, got "
                             f"{self.velocity_bandwidth}")
        if kind is not None and not self.counts_per_rev:
            raise ValueError(f"{model}: a velocity estimator needs encoders: give counts_per_rev")
        return kind

    def bind(self, model: str, state: tuple[str, ...]):
        """A function x -> measured x for a model with this state order."""
        for name in (*self.counts_per_rev, *self.noise_std):
            if name not in state:
                raise ValueError(f"{model}: sensor on unknown state {name!r}; the state is ({', '.join(state)})")
        for name, n in self.counts_per_rev.items():
            if not (isinstance(n, int) and n > 0):
                raise ValueError(f"{model}: counts_per_rev[{name!r}] must be a positive integer, got {n!r}")
        res = np.array([2 * math.pi / self.counts_per_rev[s] if s in self.counts_per_rev else 0.0 for s in state])
        std = np.array([float(self.noise_std.get(s, 0.0)) for s in state])
        quant, noisy = res > 0, std > 0
        rng = np.random.default_rng(self.seed)
        n = len(state) // 2
        kind = self._estimator(model)
        est = np.flatnonzero(quant[:n]) if kind else np.array([], dtype=int)
        velocity = None
        if kind == "alpha-beta":
            velocity = _AlphaBeta(self.velocity_bandwidth, self.period)
        elif kind == "kalman":
            counts = [self.counts_per_rev[state[i]] for i in est]
            velocity = _Kalman(KinematicKalmanFilter(self.period, counts, **dict(self.kalman)))

        def measure(x: np.ndarray) -> np.ndarray:
            y = x.copy()
            y[quant] = np.floor(y[quant] / res[quant]) * res[quant]
            if velocity is not None:
                y[est + n] = velocity(y[est], x[est + n])
            if noisy.any():
                y[noisy] += rng.normal(0.0, std[noisy])
            return y

        return measure


class _AlphaBeta:
    """Critically damped alpha-beta filter of bandwidth w (rad/s) at period T; starts from the true state."""

    def __init__(self, w: float, T: float) -> None:
        lam = math.exp(-w * T)
        self.T, self.alpha, self.beta, self.pos, self.vel = T, 1 - lam**2, (1 - lam) ** 2, None, None

    def __call__(self, z, true_velocity) -> np.ndarray:
        if self.pos is None:
            self.pos, self.vel = z.copy(), true_velocity.copy()  # start from the known state
        pred = self.pos + self.T * self.vel
        innov = z - pred
        self.pos = pred + self.alpha * innov
        self.vel = self.vel + self.beta / self.T * innov
        return self.vel


class _Kalman:
    """The MKKF (9.6)-(9.8) on the quantized positions; starts from the first reading and the true velocity."""

    def __init__(self, kkf) -> None:
        self.kkf, self.started = kkf, False

    def __call__(self, z, true_velocity) -> np.ndarray:
        if not self.started:
            self.kkf.reset(z, true_velocity)
            self.started = True
            return np.array(true_velocity, dtype=float)
        return np.array(self.kkf.update(z)[1], dtype=float)


def torque_limits(model: str, inputs: tuple[str, ...], limit) -> np.ndarray | None:
    """Per-input torque limits (N m) from a scalar or a sequence; None without saturation."""
    if limit is None:
        return None
    lim = np.broadcast_to(np.asarray(limit, dtype=float), (len(inputs),)).copy()
    if not np.all(lim > 0):
        raise ValueError(f"{model}: torque limits must be > 0 for ({', '.join(inputs)}), got {lim.tolist()}")
    return lim
