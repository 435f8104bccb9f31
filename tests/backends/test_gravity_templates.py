"""The emitted Newton template (gravity_free_state) and gravity_cancellation against numpy.

gravity_free_state's x0 must give the gravity-free twin (f0 = f + e g) the loaded model's linearizing
coordinates (7.21, 7.23, 7.33, 7.46). For a one-link model the twin's coordinates at x0 are the loaded
model's plus the gravity terms, ddq0 = ddq(x0) + g(q)/M and dddq0 = dddq(x0) + g'(q) dq/M - D_q g(q)/M^2,
while sigma and dsigma do not involve g. A numpy Newton method with a finite-difference Jacobian on those position-level
equations finds the motor positions here, independently of the emitted Newton step; and
gravity_cancellation must be gravity_cancellation_law at that x0."""

from __future__ import annotations

import numpy as np
import pytest

import generated
from generated._support import CheckError

ONE_LINK = [n for n in generated.MODELS if generated.load(n).module.LINKS == 1]


def _twin_coordinates(f, x0, M, D_q):
    """z0(x0) of the gravity-free twin from the loaded model's functions (g' by central differences)."""
    n = len(x0) // 2
    z = f.linearizing_coordinates(x0).copy()
    g = float(f.gravity_torque(x0))
    e = np.zeros(len(x0))
    e[0] = 1e-6
    dg = (float(f.gravity_torque(x0 + e)) - float(f.gravity_torque(x0 - e))) / 2e-6
    z[2] += g / M
    z[3] += dg * x0[n] / M - D_q * g / M**2
    return z


@pytest.mark.parametrize("name", ONE_LINK)
def test_gravity_free_state_and_cancellation_match_numpy(name):
    f = generated.load(name)
    mod = f.module
    M, D_q = mod.PARAMS["M"], mod.PARAMS["D_q"]
    n = len(mod.STATE) // 2
    pos = [2, 4] if n == 3 else [2]  # ddq (and sigma): the position-level equations
    rng = np.random.default_rng(8)
    checked = 0
    for x in mod.sample_states(20, seed=4):  # inside the domain; where gravity can be carried (else CheckError)
        z = f.linearizing_coordinates(x)
        guess = x[1:n].copy()
        try:
            x0, _ = f.gravity_free_state(x, guess=guess)
        except CheckError:
            continue
        checked += 1

        def F(w, x=x, z=z):  # position-level equations in the motor positions w (velocities enter neither)
            return (_twin_coordinates(f, np.concatenate([[x[0]], w, x[n:]]), M, D_q) - z)[pos]
        w = guess.copy()
        for _ in range(30):
            J = np.column_stack([(F(w + h) - F(w - h)) / 2e-7 for h in 1e-7 * np.eye(n - 1)])
            step = np.linalg.solve(J, F(w))
            w = w - step
            if np.abs(step).max() < 1e-13:
                break
        np.testing.assert_allclose(x0[1:n], w, rtol=1e-9, atol=1e-11)
        assert x0[0] == x[0] and x0[n] == x[n]
        # the rates: the twin's dddq (and dsigma) at x0 equal the loaded model's at x (7.23)
        z0 = _twin_coordinates(f, x0, M, D_q)
        np.testing.assert_allclose(z0, z, rtol=1e-8, atol=1e-8 * np.abs(z).max())
        u0 = rng.normal(size=len(mod.INPUT))
        u, x0_c, _ = f.gravity_cancellation(x, u0, guess=guess)
        np.testing.assert_array_equal(x0_c, x0)
        np.testing.assert_allclose(u, f.gravity_cancellation_law(x, x0, u0), rtol=1e-12, atol=1e-14)
    assert checked >= 8, checked
