"""The planar arms as URDF chains: arm2_elastic and arm2_vsa2 written as URDFs (two joints about y, links hanging
down at q = 0) through the recursive path equal the closed-form Lagrangian arms function by function, Newton
gravity cancellation of the VSA-II joints and feedback linearization included; and the spatial VSA arm follows
its gravity-free twin."""

from __future__ import annotations

import importlib
import sys

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import generated
from runtime.controllers import holding_torques
from generated._support import CheckError
from symbolic import models, pipeline
from spatial_ref import flat
from symbolic.spatial.model import urdf_arm

pytestmark = pytest.mark.slow  # generates two spatial arms (about 30 s on 2 shared cores)

# feedback linearization: the spatial arms' derivatives through the program against the closed-form planar ones
FBL = ("coriolis_matrix", "linearizing_coordinates", "decoupling_matrix", "drift", "fbl")
PAIRS = {
    "arm2_elastic": ("dynamics", "mass_matrix", "gravity_torque", "stiffness", "flexibility_torque", "outputs",
                     "momentum", "momentum_rate", "gravity_free_state", "gravity_cancellation", "pd_regulator",
                     "lyapunov", *FBL),
    "arm2_vsa2": ("dynamics", "mass_matrix", "gravity_torque", "stiffness", "flexibility_torque", "outputs",
                  "momentum", "momentum_rate", "gravity_free_state", "gravity_cancellation", *FBL),
}


def _link(name, m, d, inertia):
    return (f'<link name="{name}"><inertial><origin xyz="0 0 {-d!r}" rpy="0 0 0"/><mass value="{m!r}"/>'
            f'<inertia ixx="{inertia!r}" ixy="0" ixz="0" iyy="{inertia!r}" iyz="0" izz="1e-5"/></inertial></link>')


def as_urdf(name: str):
    """The planar arm's links as URDF bodies: joint i about y at the end of link i - 1."""
    planar = models.get(name)
    P = {p.name: p.value for p in planar.params}
    links = "".join(_link(f"l{i}", P[f"m_{i}"], P[f"d_{i}"], P[f"I_{i}"]) for i in (1, 2))
    urdf = f"""<robot name="{name}"><link name="base"/>{links}
      <joint name="j1" type="continuous"><parent link="base"/><child link="l1"/><axis xyz="0 1 0"/></joint>
      <joint name="j2" type="continuous"><parent link="l1"/><child link="l2"/><axis xyz="0 1 0"/>
        <origin xyz="0 0 {-P['l_1']!r}" rpy="0 0 0"/></joint></robot>"""
    joint = models.saft_elastic() if name == "arm2_elastic" else models.vsa2()
    # the planar arm's joint parameters (renamed K_1, B_1 ...) are the 1-dof model's: use them as they are
    return urdf_arm(f"urdf_{name}", urdf, "base", "l2", {"*": joint}, g0=P["g0"])


@pytest.fixture(scope="module")
def pkg(tmp_path_factory):
    out = tmp_path_factory.mktemp("pkgs") / "urdf_planar_pkg"
    pipeline.generate([as_urdf(n) for n in PAIRS], out_dir=out, progress=lambda s: None)
    sys.path.insert(0, str(out.parent))
    return {n: importlib.import_module(f"urdf_planar_pkg.urdf_{n}").load("c") for n in PAIRS}


def _args(name, fname, x, rng, mod):
    m = len(mod.INPUT)
    if fname in ("dynamics", "momentum_rate", "gravity_cancellation"):
        return (x, rng.uniform(-0.02, 0.02, m))
    if fname == "fbl":
        return (x, rng.uniform(-1, 1, len(mod.RELATIVE_DEGREES)))
    if fname in ("pd_regulator", "lyapunov"):
        return (x, np.concatenate([rng.uniform(-1, 1, 2), [0.3, 0.3, 0.2, 0.2]]))
    return (x,)


@pytest.mark.parametrize("name", list(PAIRS))
def test_planar_arm_as_urdf_equals_the_lagrangian_arm(pkg, name):
    planar, spatial = generated.load(name), pkg[name]
    assert spatial.module.PARAMS["K_1" if name == "arm2_elastic" else "k_1"] == \
        planar.module.PARAMS["K_1" if name == "arm2_elastic" else "k_1"]
    rng = np.random.default_rng(3)
    compared = 0
    for x in planar.module.sample_states(20, seed=4):
        for fname in PAIRS[name]:
            args = _args(name, fname, x, rng, planar.module)
            # Newton from the same cold start on both sides (not each wrapper's warm start of its last call)
            kw = {"guess": x[2:6]} if name == "arm2_vsa2" and fname.startswith("gravity_free_state") else {}
            try:
                b = flat(getattr(planar, fname)(*args, **kw))
            except CheckError:  # no gravity-free state reached from this start: not a comparison
                continue
            a = flat(getattr(spatial, fname)(*args, **kw))
            assert np.allclose(a, b, rtol=1e-9, atol=1e-12), (name, fname, a, b)
            compared += 1
    assert compared >= 18 * len(PAIRS[name])


def test_spatial_vsa_arm_follows_its_gravity_free_twin(pkg):
    """Newton per joint (7.21, 7.33) and the law d^2F/dt^2 = 0: the VSA-II URDF arm under gravity_cancellation
    against its twin (g0 = 0) driven by its holding torques plus 1e-3 sin(k t) N m on motor k, 1 s, positions and
    joint stiffness (as runtime.scenarios.arms.arm2_vsa2_gravity_twin for the planar arm)."""
    f = pkg["arm2_vsa2"]
    planar = generated.load("arm2_vsa2")
    N2 = len(f.module.STATE)
    x = np.array(planar.module.NOMINAL_STATE)  # motors pre-loaded, at rest
    x[:2] = (0.3, -0.2)
    hold = holding_torques(f, f.gravity_free_state(x)[0], p={"g0": 0.0})  # the twin's motors held against the springs

    def u0(t):
        return hold + 1e-3 * np.sin(np.arange(1, 5) * t)

    def rhs(t, z):
        xl, xt = z[:N2], z[N2:]
        return np.concatenate([f.dynamics(xl, f.gravity_cancellation(xl, u0(t))[0]),
                               f.dynamics(xt, u0(t), p={"g0": 0.0})])

    x0, info = f.gravity_free_state(x)
    assert info["iterations"] > 0
    sol = solve_ivp(rhs, (0, 1.0), np.concatenate([x, x0]), method="DOP853", rtol=1e-11, atol=1e-11,
                    t_eval=np.linspace(0, 1, 21))
    assert sol.status == 0
    q_err = np.abs(sol.y[:2] - sol.y[N2:N2 + 2]).max()
    s_err = max(np.abs(f.stiffness(a) - f.stiffness(b)).max() for a, b in zip(sol.y[:N2].T, sol.y[N2:].T))
    assert q_err < 1e-9 and s_err < 1e-8, (q_err, s_err)
    assert np.abs(sol.y[N2:N2 + 2] - sol.y[N2:N2 + 2, :1]).max() > 1e-3  # the twin did move
