"""A 1-link URDF pendulum through the recursive (spatial) path equals the 1-dof saft_elastic and vsa2 models of the
Lie-derivative path, function by function: the same plant from two independent derivations."""

from __future__ import annotations

import importlib
import sys

import numpy as np
import pytest

import generated
from symbolic import catalog, pipeline
from symbolic.spatial.model import urdf_arm
from spatial_ref import flat

PAIRS = {  # functions with the same arguments and meaning in both paths for N = 1
    "saft_elastic": ("dynamics", "gravity_free_state", "gravity_cancellation", "pd_regulator", "lyapunov", "momentum",
                     "momentum_rate", "stiffness", "flexibility_torque", "outputs"),
    "vsa2": ("dynamics", "momentum", "momentum_rate", "stiffness", "flexibility_torque", "outputs"),
}


def pendulum(name: str):
    """The 1-dof model's link as a URDF body on a joint about y: centre of mass d below the joint (q = 0 hangs
    down), inertia I = M - m d^2 about it, so that M is the inertia about the joint; the same m, d, g0."""
    joint = catalog.get(name)
    P = {p.name: p.value for p in joint.params}
    inertia = P["M"] - P["m"] * P["d"] ** 2
    urdf = f"""<robot name="pendulum"><link name="base"/>
      <link name="rod"><inertial><origin xyz="0 0 {-P['d']!r}" rpy="0 0 0"/><mass value="{P['m']!r}"/>
        <inertia ixx="{inertia!r}" ixy="0" ixz="0" iyy="{inertia!r}" iyz="0" izz="1e-4"/></inertial></link>
      <joint name="hinge" type="continuous"><parent link="base"/><child link="rod"/><axis xyz="0 1 0"/>
        <origin xyz="0 0 1" rpy="0 0 0"/></joint></robot>"""
    return urdf_arm(f"urdf_{name}", urdf, "base", "rod", {"hinge": joint}, g0=P["g0"])


@pytest.fixture(scope="module")
def pkg(tmp_path_factory):
    out = tmp_path_factory.mktemp("pkgs") / "urdf_pendulum_pkg"
    pipeline.generate([pendulum(n) for n in PAIRS], out_dir=out, progress=lambda s: None)
    sys.path.insert(0, str(out.parent))
    return {n: importlib.import_module(f"urdf_pendulum_pkg.urdf_{n}").load("c") for n in PAIRS}


def _args(name, fname, x, rng):
    m = 1 if name == "saft_elastic" else 2
    if fname in ("dynamics", "momentum_rate", "gravity_cancellation"):
        return (x, rng.uniform(-0.05, 0.05, m))
    if fname in ("pd_regulator", "lyapunov"):
        return (x, np.array([rng.uniform(-1, 1), 0.3, 0.2]))
    return (x,)


@pytest.mark.parametrize("name", list(PAIRS))
def test_urdf_pendulum_equals_the_one_dof_model(pkg, name):
    one_dof, one_urdf = generated.load(name), pkg[name]
    rng = np.random.default_rng(11)
    for x in one_dof.module.sample_states(20, seed=12):
        for fname in PAIRS[name]:
            args = _args(name, fname, x, rng)
            a, b = flat(getattr(one_urdf, fname)(*args)), flat(getattr(one_dof, fname)(*args))
            if fname == "flexibility_torque":  # per transmission (1-dof) against per joint (arms): the sum
                b = b.sum(keepdims=True)
            assert np.allclose(a, b, rtol=1e-11, atol=1e-13), (name, fname, a, b)
        # energy: kinetic and potential, both zero-potential at q = 0 (hanging down)
        if "energy" in one_dof.module.FUNCTIONS:
            assert np.allclose(one_urdf.energy(x), one_dof.energy(x), rtol=1e-11, atol=1e-13)
        # the wrench at the rod's frame: a force F_x at the joint axis height gives no torque, a moment M_y does
        ext = np.zeros(7)
        ext[4] = 0.3
        dx = one_urdf.dynamics(x, np.zeros(len(one_dof.module.INPUT)), tau_ext=ext)
        assert np.allclose(dx, one_dof.dynamics(x, np.zeros(len(one_dof.module.INPUT)), tau_ext=0.3), rtol=1e-11)
