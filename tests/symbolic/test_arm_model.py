"""Planar N-link arms: M(q), C, g, U_g of the recursions against an independent Lagrange derivation, their
invariants, bad input."""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

from symbolic import models
from symbolic.models import ModelDefinitionError
from planar_lagrange import lagrange
from symbolic.derive.functions import model_functions
from symbolic.models.arms import rigid_joint
from symbolic.spatial import planar
from symbolic.spatial.planar import arm, elastic_arm

ARMS = [planar.arm2_elastic, planar.arm3_elastic, planar.arm2_vsa2]


def _numeric(a, expr_matrix, rng, n=20):
    """expr_matrix at n random (q, dq) with nominal parameters."""
    syms = [*a.q, *a.dq]
    subs = a.nominal
    f = sp.lambdify(syms, sp.Matrix(expr_matrix).xreplace(subs), modules="numpy")
    pts = [np.concatenate([rng.uniform(-3, 3, a.links), rng.uniform(-2, 2, a.links)]) for _ in range(n)]
    return [np.array(f(*pt), dtype=float) for pt in pts]


@pytest.mark.parametrize("build", ARMS, ids=["arm2_elastic", "arm3_elastic", "arm2_vsa2"])
def test_recursive_link_terms_match_an_independent_lagrange_derivation(build):
    """M (composite rigid bodies), C dq and g (Newton-Euler) and U_g of the planar chain, with the program
    substituted, against the closed-form Lagrangian of planar_lagrange."""
    a = build()
    M, c, g, U = lagrange(a)
    pairs = [(a.mass_matrix, M), (a.coriolis_dq, c), (a.gravity_vector, g), (sp.Matrix([a.gravity_potential]),
                                                                                 sp.Matrix([U]))]
    for got, ref in pairs:
        # the same 20 seeded (q, dq) for both
        for x, y in zip(_numeric(a, a.explicit(got), np.random.default_rng(4)),
                        _numeric(a, ref, np.random.default_rng(4))):
            assert np.allclose(x, y, rtol=1e-12, atol=1e-13)
            assert np.abs(y).max() > 1e-6  # a non-trivial value


@pytest.mark.parametrize("name", ["arm2_elastic", "arm3_elastic", "arm2_vsa2"])
def test_generated_mass_matrix_spd_and_mdot_minus_2c_skew(name):
    """The generated coriolis_matrix (Christoffel symbols of the program's dM/dq_k): dM/dt - 2C skew with dM/dt by
    central differences of mass_matrix along dq, C dq equal to Newton-Euler's coriolis_dq; M SPD."""
    from conftest import gen_module

    mod = gen_module(name)
    f = mod.load("c")
    n, npos = mod.LINKS, len(mod.STATE) // 2
    for x in mod.sample_states(30, seed=9):
        M = f.mass_matrix(x)
        assert np.allclose(M, M.T, rtol=0, atol=1e-15) and np.linalg.eigvalsh(M).min() > 1e-6
        e, h = np.zeros(len(x)), 1e-6
        e[:n] = x[npos:npos + n]
        N = (f.mass_matrix(x + h * e) - f.mass_matrix(x - h * e)) / (2 * h) - 2 * f.coriolis_matrix(x)
        assert np.abs(N).max() > 1e-6  # not trivially zero
        assert np.abs(N + N.T).max() < 1e-8
        assert np.allclose(f.coriolis_matrix(x) @ x[npos:npos + n], f.coriolis_dq(x), rtol=1e-12, atol=1e-15)


def test_mass_matrix_spd_for_five_links():
    a = elastic_arm(5)
    for Mx in _numeric(a, a.explicit(a.mass_matrix), np.random.default_rng(9)):
        assert np.allclose(Mx, Mx.T, rtol=0, atol=1e-15)
        assert np.linalg.eigvalsh(Mx).min() > 1e-6


def test_one_link_arm_is_the_one_dof_saft():
    """N = 1 with M = I + m d^2 gives the saft_elastic link equation and g(q) = m g0 d sin q."""
    a = arm("one", links=[{"m": 0.1, "l": 0.5, "d": 0.25, "I": 0.0}], joints=[models.saft_elastic()])
    q = a.q[0]
    m, d, g0, inertia = sp.symbols("m_1 d_1 g0 I_1")
    assert sp.simplify(a.explicit(a.mass_matrix)[0, 0] - (inertia + m * d**2)) == 0
    assert sp.simplify(a.explicit(a.gravity_vector)[0] - m * g0 * d * sp.sin(q)) == 0
    assert sp.simplify(a.explicit(a.coriolis_dq)[0]) == 0


GOOD = {"m": 1.0, "l": 0.5, "d": 0.25, "I": 0.02}


@pytest.mark.parametrize("link, pattern", [
    ({**GOOD, "m": -1.0}, r"link 2 field 'm' \(mass\) must be >= 0"),
    ({**GOOD, "l": -0.5}, r"link 2 field 'l' \(length\) must be >= 0"),
    ({**GOOD, "I": -0.01}, r"link 2 field 'I' \(inertia about the centre of mass\) must be >= 0"),
    ({**GOOD, "d": -0.1}, r"link 2 field 'd'"),
    ({k: v for k, v in GOOD.items() if k != "l"}, r"link 2 is missing 'l' \(link length"),
    ({**GOOD, "mass": 1.0}, r"link 2 has unknown fields \['mass'\]"),
    ({**GOOD, "m": float("nan")}, r"link 2 field 'm' = nan is not finite"),
])
def test_bad_links_are_rejected_naming_link_and_field(link, pattern):
    with pytest.raises(ModelDefinitionError, match=r"arm 'bad': " + pattern):
        arm("bad", links=[GOOD, link, GOOD], joints=[models.saft_elastic()] * 3)


def test_zero_length_accepted_where_M_stays_positive_definite():
    """Coinciding joints (issue 23: lengths >= 0; only M(q) as a whole must be positive definite)."""
    arm("ok", links=[{**GOOD, "l": 0.0}, GOOD], joints=[models.saft_elastic()] * 2)
    arm("ok", links=[GOOD, {**GOOD, "l": 0.0}], joints=[models.saft_elastic()] * 2)  # the last link may be a point


def test_joint_count_and_kind_checked():
    with pytest.raises(ModelDefinitionError, match=r"arm 'bad': 2 links but 1 joints"):
        arm("bad", links=[GOOD, GOOD], joints=[models.saft_elastic()])
    with pytest.raises(ModelDefinitionError, match=r"arm 'bad': needs at least one link"):
        arm("bad", links=[], joints=[])
    with pytest.raises(ModelDefinitionError, match=r"joint 1 must be a 1-dof model"):
        arm("bad", links=[GOOD], joints=["saft"])


def test_planar_arm_with_a_rigid_joint_has_its_dynamics_without_feedback_linearization():
    """One machinery for every arm: a rigid joint (input = link torque) in a planar arm, as in a URDF arm;
    feedback linearization needs every joint compliant (relative degrees 2 and 4 would couple through M^-1)."""
    a = arm("mixed", links=[GOOD, GOOD], joints=[models.saft_elastic(), rigid_joint()])
    assert a.joint_kinds == ("saft", "rigid") and [s.name for s in a.inputs] == ["tau_1", "tau_2"]
    names = {s.name for s in model_functions(a)}
    assert {"dynamics", "gravity_cancellation", "residual_update", "pose_tip"} <= names
    assert not names & {"fbl", "drift", "pd_regulator"}


def test_generated_arm_metadata():
    """State (q, motor positions, dq, motor rates) per joint, link data tagged A, joint data from the 1-dof model."""
    from conftest import gen_module

    mod = gen_module("arm2_vsa2")
    assert mod.LINKS == 2 and mod.TYPOLOGY == "arm"
    assert mod.STATE == ("q_1", "q_2", "theta1_1", "theta2_1", "theta1_2", "theta2_2",
                         "dq_1", "dq_2", "dtheta1_1", "dtheta2_1", "dtheta1_2", "dtheta2_2")
    assert mod.OUTPUT == ("q_1", "q_2", "sigma_1", "sigma_2")
    assert mod.RELATIVE_DEGREES == (4, 4, 2, 2)
    for i in (1, 2):
        for k in "mldI":
            assert mod.PARAM_INFO[f"{k}_{i}"][1] == "A"
        assert mod.PARAM_INFO[f"k_{i}"][1] == "T" and mod.PARAMS[f"k_{i}"] == 0.5  # the VSA-II spring
    e = gen_module("arm3_elastic")
    assert e.INPUT == ("tau_1", "tau_2", "tau_3") and e.PARAMS["K_2"] == 0.1
    assert e.COORDINATES[:4] == ("q_1", "dq_1", "ddq_1", "dddq_1")


def test_arm_with_a_joint_that_cannot_be_linearized_fails_at_derivation():
    """An antagonistic joint with linear springs has constant stiffness: its block is singular, named."""
    from symbolic.derive.lie import DerivationError

    K = sp.Symbol("K")
    linear = models.antagonistic("linear_pair", params={"M": 0.01, "B": 0.05, "D_q": 1e-4, "D_theta": 1e-3,
                                                        "m": 0.1, "d": 0.25, "g0": 9.81, "K": 0.1},
                                 tau_e=K * models.PHI)
    a = arm("bad", links=[GOOD, GOOD], joints=[models.saft_elastic(), linear])
    with pytest.raises(DerivationError, match=r"arm 'bad': the decoupling block of joint 2 \(antagonistic\) is "
                                              r"singular at the nominal state"):
        model_functions(a)
