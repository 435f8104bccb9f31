"""rollouts(): N compiled rollouts over initial states and/or parameter sets, split across threads, each row
equal to its own rollout(), a failing row recorded without stopping the others."""

from __future__ import annotations

import numpy as np
import pytest

from generated import vsa2
from generated._support import ModelInputError

X = np.array(vsa2.NOMINAL_STATE)
GAINS = [1.0, 4.0, 6.0, 4.0, 100.0, 20.0]
REF = np.tile([0.0] * 5 + [1.35, 0.0, 0.0], (300, 1))


@pytest.fixture(scope="module")
def f():
    return vsa2.load("c")


def test_rows_equal_their_own_rollout_on_any_number_of_threads(f):
    X0 = np.tile(X, (7, 1))
    X0[:, 0] += np.linspace(-0.1, 0.1, 7)
    X0[4, 1] = 0.8  # theta1 = theta2 = 0.8: A singular at the start, so this row fails in period 0
    runs = [f.rollouts(X0, REF, GAINS, [1e-3, 2], threads=t) for t in (1, 2, 5)]
    for r in runs:
        assert r.status.tolist() == [0, 0, 0, 0, 1, 0, 0] and r.step.tolist() == [-1] * 4 + [0] + [-1] * 2
        for i in (0, 3, 6):
            assert np.array_equal(r.states[i], f.rollout(X0[i], REF, GAINS, [1e-3, 2]).states)
        assert np.all(np.isnan(r.states[4, 1:]))
        assert np.array_equal(r.states, runs[0].states, equal_nan=True)


def test_parameter_rows_are_the_plants_of_each_row(f):
    P = np.tile(f.param_vector(), (3, 1))
    P[:, list(vsa2.PARAMS).index("M")] *= [1.0, 1.2, 0.8]
    r = f.rollouts(X, REF, GAINS, [1e-3, 2], p=P)
    for i in range(3):
        assert np.array_equal(r.states[i], f.rollout(X, REF, GAINS, [1e-3, 2], p=P[i]).states)
    assert not np.array_equal(r.states[1], r.states[2])


def test_bad_rows_are_refused_by_name(f):
    P = np.tile(f.param_vector(), (3, 1))
    P[2, list(vsa2.PARAMS).index("m")] = -1.0
    with pytest.raises(ModelInputError, match=r"row 2: parameter 'm' \[kg\] = -1.0 must be >= 0"):
        f.rollouts(X, REF, GAINS, [1e-3, 2], p=P)
    with pytest.raises(ModelInputError, match=r"x0 must be \(N, 6\)"):
        f.rollouts(np.zeros((2, 5)), REF, GAINS, [1e-3, 2])
    with pytest.raises(ModelInputError, match="x0 must be"):
        f.rollouts(np.tile(X, (2, 1)), REF, GAINS, [1e-3, 2], p=P)  # 2 states, 3 parameter rows


def test_plant_and_controller_parameters_apart_row_by_row(f):
    """One C call over rows with their own x0, gains, plant p and controller pc: each row bit-identical to its own
    rollout(); pc defaults to p, and a controller with nominal values on a perturbed plant is a third result."""
    n = 4
    P = np.tile(f.param_vector(), (n, 1))
    P[:, list(vsa2.PARAMS).index("M")] *= [1.0, 1.2, 0.8, 1.1]
    PC = np.tile(f.param_vector(), (n, 1))
    G = np.tile(GAINS, (n, 1))
    G[3, 0] = 2.0
    X0 = np.tile(X, (n, 1))
    X0[:, 0] += [0.0, 0.01, -0.01, 0.02]
    r = f.rollouts(X0, REF, G, [1e-3, 2], p=P, pc=PC, threads=2)
    for i in range(n):
        one = f.rollout(X0[i], REF, G[i], [1e-3, 2], p=P[i], pc=PC[i])
        assert np.array_equal(r.states[i], one.states) and np.array_equal(r.inputs[i], one.inputs)
    matched = f.rollouts(X0, REF, G, [1e-3, 2], p=P)  # pc = p: no mismatch
    assert np.array_equal(matched.states[0], r.states[0])  # row 0 is nominal in both
    assert not np.array_equal(matched.states[1], r.states[1])
    assert r.errors == ("",) * n and r.status.tolist() == [0] * n


def test_a_failing_row_says_why_as_rollout_would(f):
    X0 = np.tile(X, (2, 1))
    X0[1, 1] = 0.8  # theta1 = theta2: A singular in period 0
    r = f.rollouts(X0, REF, GAINS, [1e-3, 2])
    with pytest.raises(Exception) as exc:
        f.rollout(X0[1], REF, GAINS, [1e-3, 2])
    assert r.errors[0] == "" and r.errors[1] == str(exc.value) and "period 0 (controller)" in r.errors[1]


def test_compiled_simulate_runs_a_mismatched_plant_as_the_sampled_loop_does(f):
    """mode='compiled' with the plant's p different from the controller's gives the sampled loop's result (the
    same ZOH + RK4 scheme); before, it refused differing parameter sets."""
    from runtime.controllers import matched_state, thesis_tracking
    from runtime.simulate import simulate

    c = thesis_tracking(f)  # nominal controller
    x0 = matched_state(c)
    plant = {"M": 1.15 * vsa2.PARAMS["M"]}
    runs = {m: simulate(f, 0.5, x0, c, mode=m, p=plant) for m in ("compiled", "sampled")}
    nominal = simulate(f, 0.5, x0, c, mode="compiled")
    assert np.max(np.abs(runs["compiled"].states - runs["sampled"].states)) <= 1e-12
    assert np.max(np.abs(runs["compiled"].states - nominal.states)) > 1e-6
