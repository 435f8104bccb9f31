"""Issue 23 section 2: every body the chain carries counts, against Pinocchio's model of the WHOLE URDF.

A 6-dof arm (joint 6 continuous) cut at its wrist link, with what real arms carry off the base-tip path: a 0.8 kg
gripper on fixed joints below the tip link (flange, gripper), a prismatic finger and a mimic finger on it (held at
their zero, or locked at a value), a camera on a continuous joint off the chain on link 3, a cable box on a fixed
joint on link 2. M(q), C(q, dq) dq + g(q), g(q) and the pose of a fingertip frame off the path, evaluated from
the arm's own straight-line program, equal Pinocchio's buildReducedModel (every joint off the chain locked) to
1e-12 relative. Before issue 23 the gripper, fingers, camera and cable box were dropped: M off by tens of percent.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import sympy as sp
from sympy.printing.pycode import PythonCodePrinter

from symbolic.models import ModelDefinitionError
from symbolic.spatial.model import urdf_arm

from spatial_ref import Reference, rel

pin = pytest.importorskip("pinocchio")


def _link(name, m, c, inertia, rpy="0 0 0"):
    ixx, ixy, ixz, iyy, iyz, izz = inertia
    return (f'<link name="{name}"><inertial><origin xyz="{c}" rpy="{rpy}"/><mass value="{m}"/>'
            f'<inertia ixx="{ixx}" ixy="{ixy}" ixz="{ixz}" iyy="{iyy}" iyz="{iyz}" izz="{izz}"/></inertial></link>')


def _joint(name, kind, parent, child, xyz, rpy="0 0 0", axis="0 0 1", extra=""):
    lim = '<limit lower="-3" upper="3" effort="10" velocity="1"/>' if kind in ("revolute", "prismatic") else ""
    return (f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="{xyz}" rpy="{rpy}"/><axis xyz="{axis}"/>{lim}{extra}</joint>')


ARM = "\n".join([
    '<robot name="six">', '<link name="world"/>',
    _link("base", 4.0, "0 0 0.05", (0.02, 0, 0, 0.02, 0, 0.03)),
    _link("l1", 3.7, "0 -0.02 0.1", (0.0103, 0.0001, -0.0002, 0.0102, 0.0003, 0.0066)),
    _link("l2", 8.4, "0.2 0 0.13", (0.13, -0.002, 0.01, 0.134, 0.001, 0.015), rpy="0.1 0.2 0.3"),
    _link("l3", 2.3, "0.15 0 0.01", (0.031, 0, 0.001, 0.032, 0, 0.004)),
    _link("l4", 1.2, "0 0.01 0.02", (0.0022, 0, 0, 0.0021, 0.0001, 0.002)),
    _link("l5", 1.2, "0 -0.01 0.02", (0.0022, 0, 0, 0.0021, -0.0001, 0.002)),
    _link("wrist", 0.19, "0 0 -0.01", (0.0001, 0, 0, 0.0001, 0, 0.00013)),
    _link("flange", 0.1, "0 0 0.005", (0.00003, 0, 0, 0.00003, 0, 0.00005)),
    _link("gripper", 0.8, "0.004 -0.002 0.06", (0.0012, 0.00002, -0.00004, 0.0011, 0.00003, 0.0007),
          rpy="0 0 0.4"),
    _link("finger_l", 0.05, "0 0.01 0.02", (0.00001, 0, 0, 0.00001, 0, 0.000004)),
    _link("finger_r", 0.05, "0 -0.01 0.02", (0.00001, 0, 0, 0.00001, 0, 0.000004)),
    '<link name="fingertip"/>',
    _link("camera", 0.3, "0.02 0 0.01", (0.0004, 0, 0, 0.0003, 0, 0.0002)),
    _link("cable_box", 0.6, "0 0.03 0", (0.0009, 0, 0, 0.0008, 0, 0.0006)),
    _joint("world_joint", "fixed", "world", "base", "0.1 0.2 0.3", rpy="0 0 0.5"),
    _joint("j1", "revolute", "base", "l1", "0 0 0.089"),
    _joint("j2", "revolute", "l1", "l2", "0 0.136 0", rpy="0 1.5707963267948966 0", axis="0 1 0"),
    _joint("j3", "revolute", "l2", "l3", "0 -0.12 0.425", axis="0 1 0"),
    _joint("j4", "revolute", "l3", "l4", "0 0 0.392", rpy="0 1.5707963267948966 0", axis="0 1 0"),
    _joint("j5", "revolute", "l4", "l5", "0 0.093 0", rpy="0.3 -0.2 0.1", axis="0 0 1"),
    _joint("j6", "continuous", "l5", "wrist", "0 0 0.095", axis="0 0.6 0.8"),
    _joint("flange_joint", "fixed", "wrist", "flange", "0 0.08 0", rpy="-1.5707963267948966 0 0"),
    _joint("gripper_joint", "fixed", "flange", "gripper", "0 0 0.01", rpy="0 0 0.785398163397"),
    _joint("finger_l_joint", "prismatic", "gripper", "finger_l", "0 0 0.1", axis="0 1 0"),
    _joint("finger_r_joint", "prismatic", "gripper", "finger_r", "0 0 0.1", axis="0 -1 0",
           extra='<mimic joint="finger_l_joint" multiplier="1.5" offset="0.001"/>'),
    _joint("fingertip_joint", "fixed", "finger_l", "fingertip", "0 0.005 0.04", rpy="0 0.3 0"),
    _joint("camera_pan", "continuous", "l3", "camera", "0.2 0.05 0.03", rpy="0.2 0 0", axis="1 0 0"),
    _joint("cable_box_joint", "fixed", "l2", "cable_box", "0.1 0.05 0.1"),
    '</robot>',
])
SAFT = {"*": {"model": "saft_elastic", "params": {"K": 1000.0}}}


def _program(arm, exprs):
    """A Python function (q, dq) of the arm's straight-line program for the expressions, at nominal parameters."""
    printer = PythonCodePrinter({"fully_qualified_modules": True})
    lines = ["def f(q, dq):"]
    lines += [f"    {s.name} = q[{i}]" for i, s in enumerate(arm.q)]
    lines += [f"    {s.name} = dq[{i}]" for i, s in enumerate(arm.dq)]
    lines += [f"    {p.name} = {p.value!r}" for p in arm.params]
    lines += [f"    {s.name} = {printer.doprint(e)}" for s, e in arm.program.needed(exprs)]
    lines.append(f"    return [{', '.join(printer.doprint(sp.sympify(e)) for e in exprs)}]")
    env = {"math": math}
    exec("\n".join(lines), env)
    return env["f"]


def _worst(arm, ref, n_states=20, seed=23):
    n = len(arm.q)
    R = arm.recursions
    pos, rot = R.frame_pose("fingertip")
    M, h, g = arm.mass_matrix, arm.coriolis_dq + arm.gravity_vector, arm.gravity_vector
    f = _program(arm, [*M, *h, *g, *pos, *rot])
    rng = np.random.default_rng(seed)
    worst = {"M": 0.0, "h": 0.0, "g": 0.0, "pose": 0.0}
    for _ in range(n_states):
        q, dq = rng.uniform(-np.pi, np.pi, n), rng.uniform(-3, 3, n)
        out = np.array(f(q, dq), dtype=float)
        mine = {"M": out[:n * n].reshape(n, n), "h": out[n * n:n * n + n], "g": out[n * n + n:n * n + 2 * n],
                "pose": np.hstack([out[-9:].reshape(3, 3), out[-12:-9, None]])}
        theirs = ref.quantities(q, dq, np.zeros(n), ["fingertip"])
        theirs["pose"] = theirs["pose fingertip"]
        for k in worst:
            worst[k] = max(worst[k], rel(mine[k], theirs[k]))
    return worst


@pytest.fixture(scope="module")
def arm_held_at_zero():
    return urdf_arm("six", ARM, "base", "wrist", SAFT, frames=("wrist", "fingertip"), fbl=False)


def test_a_gripper_below_the_tip_and_bodies_off_the_path_count(tmp_path, arm_held_at_zero):
    path = tmp_path / "six.urdf"
    path.write_text(ARM)
    worst = _worst(arm_held_at_zero, Reference(path, "base", "wrist"))
    assert max(worst.values()) < 1e-12, worst
    b = arm_held_at_zero.chain.bodies
    assert b[5].carried == ("wrist", "flange", "gripper", "finger_l", "fingertip", "finger_r")
    assert "camera" in b[2].carried and "cable_box" in b[1].carried
    assert arm_held_at_zero.chain.locked == {"finger_l_joint": 0.0, "finger_r_joint": 0.001, "camera_pan": 0.0}
    assert math.isclose(b[5].mass, 0.19 + 0.1 + 0.8 + 0.05 + 0.05)


def test_locked_joints_are_held_at_their_value(tmp_path):
    path = tmp_path / "six.urdf"
    path.write_text(ARM)
    locked = {"finger_l_joint": 0.02, "camera_pan": 0.7}
    arm = urdf_arm("six", path, "base", "wrist", SAFT, locked=locked, frames=("fingertip",), fbl=False)
    assert arm.chain.locked["finger_r_joint"] == pytest.approx(1.5 * 0.02 + 0.001)
    worst = _worst(arm, Reference(path, "base", "wrist", locked=locked), n_states=10)
    assert max(worst.values()) < 1e-12, worst
    # the comparison can fail: the reference with the finger held elsewhere differs
    other = _worst(arm, Reference(path, "base", "wrist", locked={"finger_l_joint": 0.0, "camera_pan": 0.7}),
                   n_states=3)
    assert other["M"] > 1e-6 and other["pose"] > 1e-3, other


def test_a_mass_off_the_chain_is_seen(tmp_path, arm_held_at_zero):
    """The negative control: the reference with the gripper's mass 1e-6 off differs beyond the tolerance."""
    path = tmp_path / "six.urdf"
    path.write_text(ARM.replace('<mass value="0.8"/>', '<mass value="0.8000008"/>'))
    worst = _worst(arm_held_at_zero, Reference(path, "base", "wrist"), n_states=3)
    assert worst["M"] > 1e-9 and worst["g"] > 1e-9, worst


@pytest.mark.parametrize("locked, words", [
    ({"nope": 0.1}, ["'nope'", "not in the URDF", "camera_pan, finger_l_joint, finger_r_joint"]),
    ({"j3": 0.1}, ["'j3'", "on the chain"]),
    ({"gripper_joint": 0.1}, ["'gripper_joint'", "'fixed'"]),
    ({"camera_pan": float("nan")}, ["'camera_pan'", "finite number"]),
    ({"camera_pan": "0.3"}, ["'camera_pan'", "finite number"]),
    ({"finger_l_joint": 0.01, "finger_r_joint": 0.01}, ["'finger_r_joint'", "follows 'finger_l_joint'",
                                                        "lock 'finger_l_joint' instead"]),
])
def test_bad_locked_is_refused(locked, words):
    with pytest.raises(ModelDefinitionError) as err:
        urdf_arm("six", ARM, "base", "wrist", SAFT, locked=locked)
    for w in words:
        assert w in str(err.value), (w, str(err.value))


def test_a_consistent_mimic_value_is_accepted():
    arm = urdf_arm("six", ARM, "base", "wrist", SAFT, locked={"finger_l_joint": 0.01, "finger_r_joint": 0.016},
                   fbl=False)
    assert arm.chain.locked["finger_r_joint"] == pytest.approx(0.016)


def test_mimic_joints_of_the_chain_are_refused():
    on_chain = ARM.replace('<joint name="j6" type="continuous">',
                           '<joint name="j6" type="continuous"><mimic joint="j5"/>')
    with pytest.raises(ModelDefinitionError, match="joint 'j6' on the chain is a <mimic> joint"):
        urdf_arm("six", on_chain, "base", "wrist", SAFT)
    follows_chain = ARM.replace('<mimic joint="finger_l_joint"', '<mimic joint="j6"')
    with pytest.raises(ModelDefinitionError, match="'finger_r_joint' mimics the chain joint 'j6'"):
        urdf_arm("six", follows_chain, "base", "wrist", SAFT)
