"""simulate()'s default reference validation runs its costly parts once per reference, and still refuses bad ones."""

from __future__ import annotations

import math

import numpy as np
import pytest

from generated import vsa2
from runtime.controllers import FeedbackLinearization
from runtime.references import Logistic, ReferenceInputError, StiffWhenSlow, UserReference


def test_a_passed_check_is_remembered_per_span_and_a_failed_one_is_not():
    calls = []

    def r(t):
        calls.append(1)
        return np.sin(t)

    ref = UserReference([r, np.cos])
    ref.check_consistent(np.linspace(0, 1, 11), 1, "q_d")
    ref.check_consistent(np.linspace(0, 1, 11), 1, "q_d")
    assert len(calls) == 1
    ref.check_consistent(np.linspace(0, 2, 11), 1, "q_d")  # another span: checked again
    assert len(calls) == 2
    bad = UserReference([np.sin, np.sin])  # wrong derivative
    for _ in range(2):
        with pytest.raises(ReferenceInputError, match="does not match"):
            bad.check_consistent(np.linspace(0, 1, 11), 1, "q_d")


def test_an_infeasible_stiffness_is_refused_on_every_call():
    f = vsa2.load("c")
    q_d = Logistic(0.0, math.pi / 2, 10.0, 4.0)
    c = FeedbackLinearization(f, q_d, StiffWhenSlow(q_d, 1e4, 0.5))
    for _ in range(2):
        with pytest.raises(ReferenceInputError, match="outside the stiffness the device can reach"):
            c.validate(np.linspace(0, 5, 5001))
