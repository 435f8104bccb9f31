"""runtime.mujoco (issue 24): MuJoCo's scene of the URDF arms against the generated model and our simulate."""

from __future__ import annotations

import sys

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")  # the test extra pins it: CI never skips

import generated  # noqa: E402
from generated._support import ModelInputError  # noqa: E402
from runtime import mujoco as rm  # noqa: E402
from runtime.scenarios import arms, mujoco_scenes  # noqa: E402
from runtime.simulate import simulate  # noqa: E402


@pytest.fixture(scope="module", params=["ur5_saft", "panda_saft"])
def plant(request):
    f = generated.load(request.param)
    with rm.MujocoPlant(f) as p:
        yield p


def _link(mod, name, i):
    return mod.PARAMS[f"{name}_{i}"]


def test_scene_structure(plant):
    """Links and rotors: 2n hinges (the Panda's fingers held, not joints), n motors, rotor inertia B about its
    axis, and MuJoCo's fused bodies carry our lumped mass, centre of mass and inertia."""
    m, mod = plant.model, plant.fns.module
    n = mod.LINKS
    assert (m.njnt, m.nv, m.nu, m.neq) == (2 * n, 2 * n, n, 0)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, plant.data, M)
    B = np.array([_link(mod, "B", i) for i in range(1, n + 1)])
    assert np.array_equal(np.diag(M)[plant.rotor_dofs], B)
    assert np.all(M[np.ix_(plant.rotor_dofs, plant.link_dofs)] == 0)  # decoupled: the reduced model
    for i, j in enumerate(plant.joints, 1):
        b = m.jnt_bodyid[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j)]
        assert m.body_mass[b] == pytest.approx(_link(mod, "m", i), rel=1e-14)
        assert np.allclose(m.body_ipos[b], [_link(mod, f"c{a}", i) for a in "xyz"], rtol=0, atol=1e-12)
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, m.body_iquat[b])
        R = R.reshape(3, 3)
        I_mj = R @ np.diag(m.body_inertia[b]) @ R.T
        Iu = np.array([[_link(mod, f"I{a}{c}" if f"I{a}{c}_1" in mod.PARAMS else f"I{c}{a}", i) for c in "xyz"]
                      for a in "xyz"])
        assert np.abs(I_mj - Iu).max() <= 1e-12 * np.abs(Iu).max()
    if mod.MODEL == "panda_saft":  # link 7 carries the hand and both fingers (0.7355 + 0.73 + 2 x 0.015 kg)
        assert plant.body_masses()[-1] == pytest.approx(1.495522, abs=1e-12)


def test_accelerations_equal_dynamics(plant):
    """MuJoCo's qacc at random states and torques equals the generated dynamics (links and motors)."""
    f, n = plant.fns, plant.fns.module.LINKS
    rng = np.random.default_rng(7)
    for _ in range(20):
        x, u = rng.uniform(-0.5, 0.5, 4 * n), rng.uniform(-5, 5, n)
        plant.set_state(x)
        plant.data.ctrl[:] = u
        plant.forward()
        acc = plant.data.qacc[plant.dof_index]
        ref = f.dynamics(x, u)[2 * n:]
        assert np.abs(acc - ref).max() <= 1e-12 * np.abs(ref).max()


def test_closed_loop_equals_simulate(plant):
    """Gravity cancellation and PD: MuJoCo (RK4, 1 ms) and simulate(mode='sampled', substeps=1) agree to 1e-8 rad
    over 2 s (measured 3e-14: the same RK4 on the same equations, only rounding differs)."""
    f, n = plant.fns, plant.fns.module.LINKS
    q0 = arms.static_equilibrium(f, np.zeros(n))[:n] + 0.3 if n == 6 else None
    x0 = arms.static_equilibrium(f, q0) if n == 6 else arms.static_equilibrium(f, mujoco_scenes.panda.Q_START)
    if n == 6:
        w = 3.0 * np.arange(1, n + 1) / 7
        pd = np.concatenate([x0[:n] + 0.3, [300.0] * n, [40.0] * n])
        from runtime.controllers import GravityCancellation

        controllers = (GravityCancellation(f, lambda t: 5.0 * np.sin(w * t)), lambda t, x: f.pd_regulator(x, pd))
    else:
        controllers = [c for _, c in mujoco_scenes.panda_controllers(f)]
    for c in controllers:
        mj = rm.simulate_mujoco(plant, 2.0, x0, c)
        ours = simulate(f, 2.0, x0, c, mode="sampled", period=1e-3, substeps=1)
        assert np.ptp(ours.states[:, :n], axis=0).max() > 0.3  # the arm moves
        assert np.abs(mj.states - ours.states).max() <= 1e-8


def test_tendon_spring_equals_callback():
    """A linear SAFT as MuJoCo's own fixed tendon (stiffness K, no callback) gives the callback's trajectory."""
    f = generated.load("ur5_saft")
    x0 = arms.static_equilibrium(f, np.array([0.3, -1.0, 1.2, -0.5, 0.4, 0.2]))
    pd = np.concatenate([x0[:6] + 0.2, [300.0] * 6, [40.0] * 6])
    runs = []
    for spring in rm.SPRINGS:
        with rm.MujocoPlant(f, spring=spring) as p:
            runs.append(rm.simulate_mujoco(p, 0.5, x0, lambda t, x: f.pd_regulator(x, pd)).states)
    assert np.abs(runs[0] - runs[1]).max() <= 1e-12


@pytest.fixture(scope="module")
def contact():
    run, info, _ = mujoco_scenes.contact_run(generated.load("panda_saft"))
    return mujoco_scenes.contact_agreement(run), run


def test_contact_detected_and_estimated(contact):
    """The residual of MuJoCo's state detects MuJoCo's table contact in the sample it starts (an impact) and
    matches J^T f: to 0.01 N m at rest (measured 2.9e-3 of 8.8 N m), to 1.5 N m of the first-order filter of J^T f
    in the impact transient (measured 1.1 of 29 N m peak: the filter takes J^T f linear between samples)."""
    a, run = contact
    assert a["residual_floor_before_contact_Nm"] < 0.01 < mujoco_scenes.THRESHOLD
    assert a["t_detect_s"] is not None and a["t_detect_s"] - a["t_contact_s"] <= 0.005
    assert a["qfrc_constraint_vs_jtf_max_Nm"] <= 1e-10  # MuJoCo's two views of its contact agree
    assert a["contact_at_rest_max_Nm"] > 5.0 and a["residual_vs_contact_at_rest_max_Nm"] <= 0.01
    assert a["residual_vs_filtered_max_Nm"] <= 1.5


def test_scene_xml_loads():
    f = generated.load("panda_saft")
    with rm.MujocoPlant(f, spring="tendon", table=0.3) as p:
        m = mujoco.MjModel.from_xml_string(p.xml())
    assert (m.njnt, m.nu, m.ntendon) == (14, 7, 7)


def test_refusals(monkeypatch):
    with pytest.raises(ModelInputError, match="URDF"):
        rm.MujocoPlant("arm2_elastic")
    with pytest.raises(ModelInputError, match="URDF arms"):
        rm.MujocoPlant("saft_elastic")
    with pytest.raises(ModelInputError, match="m_1"):
        rm.MujocoPlant("ur5_saft", p={"m_1": 5.0})
    with pytest.raises(ModelInputError, match="spring"):
        rm.MujocoPlant("ur5_saft", spring="rope")
    monkeypatch.setitem(sys.modules, "mujoco", None)
    with pytest.raises(ImportError, match=r"extra 'mujoco'.*compliant-codegen\[mujoco\]"):
        rm.MujocoPlant("ur5_saft")
