"""Every name the generator derives from user input is valid in both backends (issue 23, found by the robot zoo).

Before: a frame named with '__' (hextilt's flying_arm_5__link_3) gave the casadi function name
'<model>_pose_flying_arm_5__link_3', which casadi refuses, so load("casadi") failed with a bare RuntimeError while
C built; a model name ending in '_' did the same for every function ('tiny__dynamics'); two frames 'a-b' and
'a_b' gave one C function twice; a parameter named 'lambda', 'p2' or 'out' broke the casadi module or the C file;
a '*/' in a link name closed a C comment and a '\\N' in it broke the Python docstring. Now casadi Function names
are mangled (the public names stay), and what cannot be made to work is refused at definition, by name.
"""

from __future__ import annotations

import importlib
import sys

import casadi as ca
import numpy as np
import pytest
import sympy as sp

from symbolic import pipeline
from symbolic.backends.casadi_py import casadi_name
from symbolic.backends.lowering import bindings, lower
from symbolic.derive.functions import model_functions
from symbolic.models import ModelDefinitionError
from symbolic.models.base import PHI
from symbolic.models.saft import saft
from symbolic.spatial.model import urdf_arm

LINK = ('<link name="{n}"><inertial><origin xyz="0.1 0.05 0"/><mass value="1"/>'
        '<inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>')
ODD = 'odd*/\\N&quot;&quot;&quot;'  # in the XML; the link name is odd*/\N"""


def two_link(l1: str, l2: str, extra_link: str = "tool") -> str:
    return f"""<robot name="names"><link name="base"/>{LINK.format(n=l1)}{LINK.format(n=l2)}<link name="{extra_link}"/>
<joint name="j__1" type="revolute"><parent link="base"/><child link="{l1}"/><axis xyz="0 0 1"/></joint>
<joint name="j2" type="revolute"><parent link="{l1}"/><child link="{l2}"/><origin xyz="0 0 0.3"/>
<axis xyz="0 1 0"/></joint>
<joint name="fixed" type="fixed"><parent link="{l2}"/><child link="{extra_link}"/><origin xyz="0.2 0 0"/></joint>
</robot>"""


@pytest.fixture(scope="module")
def odd(tmp_path_factory):
    """Model 'tiny_' (casadi: 'tiny__dynamics'), frames '1st__link' (a digit first, '__'), 'arm__link' and a
    link named odd*/\\N\"\"\" (a C comment closer, a Python escape, a docstring end) fixed to it."""
    arm = urdf_arm("tiny_", two_link("1st__link", "arm__link", ODD), "base", "arm__link", {"*": "saft_elastic"},
                   frames=("1st__link", "arm__link", 'odd*/\\N"""'), fbl=False)
    out = tmp_path_factory.mktemp("pkgs") / "names_pkg"
    pipeline.generate([arm], out_dir=out, progress=lambda s: None)
    sys.path.insert(0, str(out.parent))
    return importlib.import_module("names_pkg.tiny_")


def test_odd_frame_and_model_names_generate_and_load_in_both_backends(odd):
    x = np.array([0.3, -0.4, 0.3, -0.4, 0.1, 0.2, 0.0, 0.0])
    c, cas = odd.load("c"), odd.load("casadi")
    names = ("pose_1st__link", "pose_arm__link", "pose_odd___N___", "jacobian_arm__link", "mass_matrix")
    assert all(n in odd.FUNCTIONS for n in names)
    for n in names:
        np.testing.assert_allclose(getattr(cas, n)(x), getattr(c, n)(x), rtol=1e-13, atol=1e-15)
    q1, q2 = x[:2]  # arm__link: Rz(q1) then, 0.3 up, Ry(q2); the odd link 0.2 along its x
    Rz = np.array([[np.cos(q1), -np.sin(q1), 0], [np.sin(q1), np.cos(q1), 0], [0, 0, 1]])
    Ry = np.array([[np.cos(q2), 0, np.sin(q2)], [0, 1, 0], [-np.sin(q2), 0, np.cos(q2)]])
    T = cas.pose_arm__link(x)
    np.testing.assert_allclose(T[:, :3], Rz @ Ry, atol=1e-15)
    np.testing.assert_allclose(T[:, 3], [0, 0, 0.3], atol=1e-15)
    np.testing.assert_allclose(c.pose_odd___N___(x)[:, 3], [0, 0, 0.3] + Rz @ Ry @ [0.2, 0, 0], atol=1e-15)
    assert repr('odd*/\\N"""') in c.pose_odd___N___.__doc__


@pytest.mark.parametrize("name", ["tiny_pose_arm__link", "tiny__dynamics", "_x", "1a", "null", "jac", "hess",
                                  "a.b", "é", "__", "a_", "ur5_saft_pose_tool0"])
def test_casadi_names_are_valid_deterministic_and_keep_valid_ones(name):
    made = casadi_name(name)
    x = ca.SX.sym("x")
    ca.Function(made, [x], [2 * x])  # casadi accepts it
    assert made == casadi_name(name)
    assert (made == name) == (name in ("a_", "ur5_saft_pose_tool0"))
    assert casadi_name(name + "x") != made


@pytest.mark.parametrize("links, words", [
    (("a-b", "a_b"), ["'a-b' and 'a_b'", "the same names", "pose_a_b"]),
    (("x", "x_batch"), ["'x' and 'x_batch'", "batch forms", "pose_x_batch"]),
    (("x_batch", "x"), ["'x' and 'x_batch'", "batch forms"]),
])
def test_frames_whose_functions_would_clash_are_refused(links, words):
    with pytest.raises(ModelDefinitionError) as err:
        urdf_arm("clash", two_link(*links), "base", links[1], {"*": "saft_elastic"}, frames=links, fbl=False)
    for w in words:
        assert w in str(err.value), (w, str(err.value))


SAFT_P = {"M": 0.01, "D_q": 0.0, "B": 0.01, "D_theta": 0.1, "m": 0.1, "d": 0.2, "g0": 9.81, "K": 10.0}


@pytest.mark.parametrize("name, words", [
    ("lambda", ["'lambda'", "keyword"]), ("p2", ["'p2'", "the generated code uses"]),
    ("out", ["'out'", "its arrays"]), ("ca", ["'ca'"]), ("exp", ["'exp'", "libm"]), ("w_3", ["'w_3'"]),
    ("α", ["'α'", "ASCII identifier"]), ("_c", ["'_c'"]),
])
def test_a_parameter_name_the_generated_code_cannot_hold_is_refused(name, words):
    with pytest.raises(ModelDefinitionError) as err:
        saft("odd", params={**SAFT_P, name: 0.5}, tau_e=sp.Symbol("K") * PHI * (1 + sp.Symbol(name) * PHI**2))
    for w in ["model 'odd'", "parameter name", "rename it", *words]:
        assert w in str(err.value), (w, str(err.value))


def test_a_parameter_named_like_a_state_is_refused():
    with pytest.raises(ModelDefinitionError, match="the parameter name 'theta' is also the name of a state"):
        saft("odd", params={**SAFT_P, "theta": 0.5}, tau_e=sp.Symbol("K") * PHI * (1 + sp.Symbol("theta")))


def test_a_parameter_named_like_an_argument_symbol_is_refused_where_bound():
    """K_I is the residual observer's gain (in its argument obs): a parameter K_I used there was bound twice (a C
    redefinition; in Python the parameter silently replaced the gain)."""
    model = saft("odd", params={**SAFT_P, "K_I": 0.5}, tau_e=sp.Symbol("K") * PHI * (1 + sp.Symbol("K_I") * PHI**2))
    spec = next(s for s in model_functions(model) if s.name == "residual_update")
    assert any(s.name == "K_I" for a in spec.args for s in a.symbols)
    with pytest.raises(ModelDefinitionError, match=r"model 'odd': function residual_update: 'K_I' is a parameter "
                                                   r"and also an entry of 'obs' of that name; rename the parameter"):
        bindings(model, lower(spec))


@pytest.mark.parametrize("name", ["R1", "X1", "S2", "pivot1", "n", "h", "a"])
def test_names_only_some_functions_use_are_free_where_they_do_not_clash(name):
    """An arm's solve blocks (S1, R1 in C, X1, pivot1 in casadi), the batch loop's n, RK4's h, an arm's
    acceleration array a: a 1-dof model's parameter may have these names; every function binds it cleanly."""
    model = saft("odd", params={**SAFT_P, name: 0.5}, tau_e=sp.Symbol("K") * PHI * (1 + sp.Symbol(name) * PHI**2))
    for spec in model_functions(model):
        low = lower(spec)
        assert sum(b["name"] == name for b in bindings(model, low)) <= 1
