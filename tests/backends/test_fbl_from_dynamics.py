"""The generated feedback linearization against the model's own dynamics, not against b and A.

Along x' = dynamics(x, u), each linearizing coordinate's time derivative (central differences with
Richardson extrapolation, to 1e-6 of the terms' size) is the next coordinate of its chain, each chain
starts at an output h(x), and under u = fbl(x, v) the chain ends' derivatives are v (6.3, 6.9, 6.12):
y^[r] = v without using the derived b(x), A(x). With b and A from the same derivation on both sides,
test_user_model and the arm FBL tests would pass a wrong derivation; this one would not."""

from __future__ import annotations

import importlib

import numpy as np
import pytest

import generated


def _chains(names):
    """(index of each coordinate's derivative in z, or None at a chain's end), and the chain starts."""
    nxt = [names.index("d" + n) if "d" + n in names else None for n in names]
    starts = [i for i, n in enumerate(names) if not (n.startswith("d") and n[1:] in names)]
    return nxt, starts


def _rate(fn, x, xdot, h):
    d = lambda s: (fn(x + s * xdot) - fn(x - s * xdot)) / (2 * s)  # noqa: E731
    return (4 * d(h / 2) - d(h)) / 3


@pytest.mark.parametrize("name", [n for n in generated.MODELS  # spatial arms have no FBL
                                  if "fbl" in importlib.import_module(f"generated.{n}").FUNCTIONS])
def test_fbl_gives_y_r_equal_v_along_the_dynamics(name):
    f = generated.load(name)
    mod = f.module
    nxt, starts = _chains(list(mod.COORDINATES))
    ends = [i for i, j in enumerate(nxt) if j is None]
    assert len(starts) == len(ends) == len(mod.OUTPUT) == len(mod.INPUT)
    rng = np.random.default_rng(5)
    x_nom = np.array(mod.NOMINAL_STATE, dtype=float)
    n = len(x_nom) // 2
    for _ in range(3):
        x = x_nom + np.concatenate([0.05 * rng.normal(size=n), 0.3 * rng.normal(size=n)])
        v = rng.normal(size=len(mod.INPUT))
        u = f.fbl(x, v)
        xdot = f.dynamics(x, u)
        h = 1e-3 / max(1.0, np.abs(xdot).max())
        z = f.linearizing_coordinates(x)
        dz = _rate(f.linearizing_coordinates, x, xdot, h)
        np.testing.assert_allclose(z[starts], np.atleast_1d(f.outputs(x)), rtol=1e-12, atol=1e-12)
        expected = np.array([z[j] if j is not None else 0.0 for j in nxt])
        expected[ends] = v
        drift = _rate(f.linearizing_coordinates, x, f.dynamics(x, 0 * u), h)  # b(x) at the chain ends
        scale = np.maximum(1.0, np.maximum(np.abs(expected), np.abs(drift)))  # the sizes that cancel into v
        assert np.all(np.abs(dz - expected) <= 1e-6 * scale), (name, dz, expected)
