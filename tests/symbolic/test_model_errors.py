"""Models that cannot be linearized, or are described wrongly, fail at generation with clear messages."""

from __future__ import annotations

import pytest
import sympy as sp

from symbolic import models
from symbolic.derive.lie import DerivationError, derive
from symbolic.models import PHI, THETA_C, ModelDefinitionError

SAFT = {"M": 0.01, "B": 0.05, "D_q": 1e-4, "D_theta": 1e-3, "m": 0.1, "d": 0.25, "g0": 9.81}
VSA = {"M": 0.01, "B": 0.05, "D_q": 1e-4, "D_theta": 1e-3, "m": 0.1, "d": 0.25, "g0": 9.81}
SERIAL = {**SAFT, "B_c": 1e-3, "D_theta_c": 1e-3}


def test_linear_antagonistic_has_no_stiffness_relative_degree():
    K = sp.Symbol("K")
    m = models.antagonistic("linear_pair", params={**VSA, "K": 0.1}, tau_e=K * PHI)
    with pytest.raises(DerivationError, match=r"linear_pair.*'sigma' has no relative degree.*linear"):
        derive(m)


def test_zero_dynamics_detected():
    m = models.vsa2()
    with pytest.raises(DerivationError, match="square system"):
        derive(m, outputs=(("q", m.state[0]),))
    # motor positions as outputs: relative degrees (2, 2) leave the link motion as zero dynamics
    with pytest.raises(DerivationError, match=r"vsa2.*\(2, 2\).*add up to 4.*zero dynamics of dimension 2"):
        derive(m, outputs=(("theta1", m.state[1]), ("theta2", m.state[2])))
    s = models.saft_elastic()
    with pytest.raises(DerivationError, match=r"\(2,\).*zero dynamics of dimension 2"):
        derive(s, outputs=(("theta", s.state[1]),))


def test_serial_without_theta_c_dependence_is_singular_at_nominal():
    K, K_c = sp.symbols("K K_c")
    m = models.serial("no_setpoint", params={**SERIAL, "K": 0.1, "K_c": 0.5},
                      potential=K * PHI**2 / 2 + K_c * PHI**4 / 4)
    with pytest.raises(DerivationError, match=r"no_setpoint.*(singular|no relative degree)"):
        derive(m)


def test_antagonistic_without_preload_is_singular_at_nominal():
    K, K_c = sp.symbols("K K_c")
    m = models.antagonistic("no_preload", params={**VSA, "K": 0.1, "K_c": 0.5},
                            potential=K * PHI**2 / 2 + K_c * PHI**4 / 4, preload=0.0)
    with pytest.raises(DerivationError, match=r"no_preload.*singular at the nominal state.*pre-load"):
        derive(m)


def test_definition_errors_name_the_model_and_the_fix():
    K = sp.Symbol("K")
    with pytest.raises(ModelDefinitionError, match=r"'bad'.*missing B"):
        models.saft("bad", params={k: v for k, v in SAFT.items() if k != "B"} | {"K": 1.0}, tau_e=K * PHI)
    with pytest.raises(ModelDefinitionError, match=r"'bad'.*symbols Z"):
        models.saft("bad", params={**SAFT, "K": 1.0}, tau_e=sp.Symbol("Z") * PHI)
    with pytest.raises(ModelDefinitionError, match="exactly one of tau_e"):
        models.saft("bad", params={**SAFT, "K": 1.0}, tau_e=K * PHI, potential=K * PHI**2 / 2)
    with pytest.raises(ModelDefinitionError, match="given twice"):
        models.saft("bad", params=[models.Parameter("K", 1.0), models.Parameter("K", 2.0)], tau_e=K * PHI)
    with pytest.raises(ModelDefinitionError, match="provenance tag"):
        models.Parameter("K", 1.0, tag="X")


def test_serial_from_torque_integrates_the_coupled_torque():
    """tau_e alone: psi_e = d/dtheta_c int_0^phi tau_e, which for the AwAS law gives (4.10)."""
    k_s, r_0, b = sp.symbols("k_s r_0 b")
    r = r_0 - b * THETA_C
    m = models.serial("awas_from_torque", params={**SERIAL, "k_s": 1.7e4, "r_0": 0.1, "b": 3e-4},
                      tau_e=k_s * r**2 * sp.sin(2 * PHI))
    q, th, tc = sp.symbols("q theta theta_c")
    psi = dict(m.flexibility)["psi_e"]
    assert sp.simplify(psi + 2 * k_s * b * (r_0 - b * tc) * sp.sin(q - th) ** 2) == 0
    assert m.potential is not None
