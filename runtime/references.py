"""Reference trajectories with analytic time derivatives, as the linear law (6.15) needs them.

A reference r(t) returns the stack (r, r', ..., r^[order]) for a scalar or an array of times. `order`
is its smoothness: feedback linearization needs q_d up to the 4th derivative and sigma_d up to the 2nd.
"""

from __future__ import annotations

import math
from typing import Callable, Sequence

import numpy as np
from numpy.polynomial import polynomial as P


class ReferenceInputError(ValueError):
    """A reference that cannot be tracked: not smooth enough, inconsistent derivatives, infeasible values."""


class Reference:
    """Base class: derivatives(t, k) -> array of shape (k + 1,) for scalar t, (k + 1, len(t)) otherwise."""

    order: int = 0
    name: str = "reference"

    def derivatives(self, t, k: int) -> np.ndarray:
        raise NotImplementedError

    def __call__(self, t):
        return self.derivatives(t, 0)[0]

    def require(self, k: int, what: str) -> None:
        if self.order < k:
            raise ReferenceInputError(
                f"{what}: {self.name} has derivatives up to order {self.order}, but feedback linearization "
                f"(6.15) needs them up to order {k}. Use a reference that is at least C^{k} with analytic "
                f"derivatives (e.g. Logistic, or UserReference with {k + 1} functions)."
            )

    def check_consistent(self, times: np.ndarray, k: int, what: str, rtol: float = 1e-3) -> None:
        """Each derivative must be the time derivative of the one below it (catches jumps and typos). Checked
        once per reference and time span: a passed check is remembered (a reference is not changed after use)."""
        key = (float(times[0]), float(times[-1]), k, rtol)
        passed = self.__dict__.setdefault("_consistent", set())
        if key in passed:
            return
        t = np.linspace(key[0], key[1], 20001)
        D = self.derivatives(t, k)
        if not np.all(np.isfinite(D)):
            bad = int(np.flatnonzero(~np.all(np.isfinite(D), axis=0))[0])
            raise ReferenceInputError(f"{what}: {self.name} is not finite at t = {t[bad]:.6g} s")
        for j in range(k):
            fd = np.gradient(D[j], t)
            # a floor above the differences' round-off (eps |D_j| / dt), so that a constant passes
            noise = 1e3 * np.finfo(float).eps * np.abs(D[j]).max() / (t[1] - t[0])
            scale = np.abs(D[j + 1]).max() + np.abs(fd).max() + noise + 1e-12
            err = np.abs(fd - D[j + 1])[2:-2]
            if err.max() > rtol * scale:
                i = int(np.argmax(err)) + 2
                raise ReferenceInputError(
                    f"{what}: derivative {j + 1} of {self.name} does not match the time derivative of derivative "
                    f"{j} near t = {t[i]:.6g} s (|difference| {err.max():.3g} vs scale {scale:.3g}): the reference "
                    f"is not C^{j + 1} there or its derivative is wrong. Feedback linearization needs a smooth "
                    f"reference (q_d in C^4, sigma_d in C^2)."
                )
        passed.add(key)


class Constant(Reference):
    def __init__(self, value: float) -> None:
        self.value, self.order, self.name = float(value), 1_000, f"Constant({value})"

    def derivatives(self, t, k: int) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        out = np.zeros((k + 1, *t.shape))
        out[0] = self.value
        return out


class Logistic(Reference):
    """r(t) = start + amplitude / (1 + exp(a - b t)); the rest-to-rest motion of (6.16) with a = 10, b = 4.

    With s = 1 / (1 + exp(a - b t)), ds/dt = b s (1 - s): every derivative is a polynomial in s.
    """

    def __init__(self, start: float = 0.0, amplitude: float = math.pi / 2, a: float = 10.0, b: float = 4.0) -> None:
        self.start, self.amplitude, self.a, self.b = float(start), float(amplitude), float(a), float(b)
        self.order = 12
        self.name = f"Logistic(start={start:g}, amplitude={amplitude:g}, a={a:g}, b={b:g})"
        polys, c = [np.array([0.0, 1.0])], np.array([0.0, b, -b])  # P_0 = s; P_{k+1} = b s (1 - s) P_k'
        for _ in range(self.order):
            polys.append(P.polymul(c, P.polyder(polys[-1])))
        self.polys = [p.tolist() for p in polys]  # floats: the scalar path's Horner sums read them as they are
        self._memo = self._scalar = None

    def derivatives(self, t, k: int) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        if t.ndim == 0:
            return self._at(float(t), k)
        memo = self._memo
        if memo is not None and memo[1] >= k and memo[0].shape == t.shape and np.array_equal(memo[0], t):
            return memo[2][: k + 1].copy()  # StiffWhenSlow asks again for the same times
        s = 1.0 / (1.0 + np.exp(self.a - self.b * t))
        out = np.empty((k + 1, *t.shape))
        for j in range(k + 1):
            out[j] = P.polyval(s, self.polys[j])
        out *= self.amplitude
        out[0] += self.start
        self._memo = (t.copy(), k, out)
        return out.copy()

    def _at(self, t: float, k: int) -> np.ndarray:
        """One instant (a sampled loop's period): polyval's Horner sums on floats, the same operations in the same
        order as the array path, at a tenth of its cost; the last instant is remembered as the array path's are."""
        memo = self._scalar
        if memo is not None and memo[0] == t and memo[1] >= k:
            return np.array(memo[2][: k + 1])
        s = float(1.0 / (1.0 + np.exp(self.a - self.b * np.float64(t))))
        out = []
        for c in self.polys[: k + 1]:
            acc = c[-1] + s * 0.0
            for ci in c[-2::-1]:
                acc = ci + acc * s
            out.append(acc * self.amplitude)
        out[0] += self.start
        self._scalar = (t, k, out)
        return np.array(out)


class StiffWhenSlow(Reference):
    """sigma_d(t) = sigma_init / (1 + c dq_d(t)): "stiff when slow, soft when fast" (6.16, parameters.md)."""

    def __init__(self, position: Reference, sigma_init: float, c_sigma: float = 0.5) -> None:
        self.position, self.sigma_init, self.c = position, float(sigma_init), float(c_sigma)
        self.order = min(2, position.order - 3)
        self.name = f"StiffWhenSlow(sigma_init={sigma_init:g}, c_sigma={c_sigma:g})"

    def derivatives(self, t, k: int) -> np.ndarray:
        if k > 2:
            raise ReferenceInputError(f"{self.name}: derivatives above order 2 are not provided")
        d = self.position.derivatives(t, 3)
        _, w, w1, w2 = d
        den = 1.0 + self.c * w
        s0 = self.sigma_init / den
        s1 = -self.sigma_init * self.c * w1 / den**2
        s2 = self.sigma_init * self.c * (2.0 * self.c * w1**2 / den**3 - w2 / den**2)
        return np.array([s0, s1, s2][: k + 1]) if d.ndim == 1 else np.stack([s0, s1, s2][: k + 1])  # one instant


class UserReference(Reference):
    """A reference from user functions [r, r', r'', ...] of t (each vectorized over numpy arrays)."""

    def __init__(self, functions: Sequence[Callable], name: str = "UserReference") -> None:
        if not functions:
            raise ReferenceInputError("UserReference needs at least the function r(t)")
        self.functions, self.order, self.name = list(functions), len(functions) - 1, name

    def derivatives(self, t, k: int) -> np.ndarray:
        self.require(k, "UserReference")
        t = np.asarray(t, dtype=float)
        return np.stack([np.broadcast_to(np.asarray(f(t), dtype=float), t.shape) for f in self.functions[: k + 1]])
