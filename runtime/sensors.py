"""What a sampled controller measures: encoder quantization and Gaussian noise; torque saturation."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Mapping

import numpy as np


@dataclass
class Sensors:
    """Quantize the named positions to 2 pi / counts_per_rev (an encoder: floor to the last count) and add
    zero-mean Gaussian noise of the given standard deviation to any named state. Velocities are not
    differentiated from the encoders here: they are the true ones plus their noise."""

    counts_per_rev: Mapping[str, int] = field(default_factory=dict)
    noise_std: Mapping[str, float] = field(default_factory=dict)
    seed: int = 0
    # Velocity estimation: where set (rad/s), each encoder's velocity is estimated from its quantized
    # positions by a critically damped alpha-beta filter of that bandwidth at the sampling period.
    velocity_bandwidth: float | None = None
    period: float = 1e-3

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
        est = np.flatnonzero(quant[:n]) if self.velocity_bandwidth else np.array([], dtype=int)
        if self.velocity_bandwidth is not None and not self.velocity_bandwidth > 0:
            raise ValueError(f"{model}: velocity_bandwidth must be > 0 rad/s, got {self.velocity_bandwidth}")
        lam = math.exp(-(self.velocity_bandwidth or 0.0) * self.period)
        alpha, beta = 1 - lam**2, (1 - lam) ** 2  # critically damped alpha-beta gains
        filt: dict[str, np.ndarray] = {}

        def measure(x: np.ndarray) -> np.ndarray:
            y = x.copy()
            y[quant] = np.floor(y[quant] / res[quant]) * res[quant]
            if est.size:
                z = y[est]
                if not filt:
                    filt["pos"], filt["vel"] = z.copy(), x[est + n].copy()  # start from the known state
                pred = filt["pos"] + self.period * filt["vel"]
                innov = z - pred
                filt["pos"] = pred + alpha * innov
                filt["vel"] = filt["vel"] + beta / self.period * innov
                y[est + n] = filt["vel"]
            if noisy.any():
                y[noisy] += rng.normal(0.0, std[noisy])
            return y

        return measure


def torque_limits(model: str, inputs: tuple[str, ...], limit) -> np.ndarray | None:
    """Per-input torque limits (N m) from a scalar or a sequence; None without saturation."""
    if limit is None:
        return None
    lim = np.broadcast_to(np.asarray(limit, dtype=float), (len(inputs),)).copy()
    if not np.all(lim > 0):
        raise ValueError(f"{model}: torque limits must be > 0 for ({', '.join(inputs)}), got {lim.tolist()}")
    return lim
