"""URDF and actuation input of spatial arms: what is read, and every refusal naming the link or joint."""

from __future__ import annotations

import numpy as np
import pytest

from symbolic.models import ModelDefinitionError
from symbolic.spatial.model import actuation_models, urdf_arm
from symbolic.spatial.urdf import load_chain

LINK = '<link name="{name}"><inertial><origin xyz="{c}" rpy="0 0 0"/><mass value="{m}"/>' \
       '<inertia ixx="0.01" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.03"/></inertial></link>'


def robot(joint2="revolute", mass2=1.0, inertial2=True, extra="", mass_tool=0.5):
    """base -(revolute z)- l1 -(joint2, y)- l2 -(fixed)- tool, and an off-chain link on l1."""
    l2 = LINK.format(name="l2", c="0.1 0 0", m=mass2) if inertial2 else '<link name="l2"/>'
    return f"""<robot name="two">
  <link name="base"/>
  {LINK.format(name="l1", c="0 0 0.1", m=2.0)}
  {l2}
  {LINK.format(name="tool", c="0 0 0.05", m=mass_tool)}
  {LINK.format(name="side", c="0 0 0", m=9.0)}
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><origin xyz="0 0 0.3" rpy="0 0 0"/>
    <axis xyz="0 0 1"/><limit lower="-2" upper="2" effort="10" velocity="1"/></joint>
  <joint name="j2" type="{joint2}"><parent link="l1"/><child link="l2"/>
    <origin xyz="0 0 0.4" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="10" velocity="1"/></joint>
  <joint name="tool_joint" type="fixed"><parent link="l2"/><child link="tool"/>
    <origin xyz="0.3 0 0" rpy="0 0 0"/></joint>
  <joint name="side_joint" type="fixed"><parent link="l1"/><child link="side"/><origin xyz="1 0 0" rpy="0 0 0"/></joint>
  {extra}
</robot>"""


SAFT = {"*": {"model": "saft_elastic", "params": {"K": 100.0}}}


def test_chain_is_cut_and_fixed_links_are_lumped():
    ch = load_chain(robot(), "base", "tool", robot="two")
    assert [b.joint for b in ch.bodies] == ["j1", "j2"]
    assert ch.bodies[0].mass == 11.0  # the off-chain link 'side' (9 kg at x = 1) is carried by l1 (issue 23)
    np.testing.assert_allclose(ch.bodies[0].com, (2.0 * np.array([0, 0, 0.1]) + 9.0 * np.array([1.0, 0, 0])) / 11)
    assert ch.frames["side"][0] == 1 and ch.bodies[0].carried == ("l1", "side")
    assert ch.bodies[1].mass == 1.5  # l2 with the tool fixed to it
    np.testing.assert_allclose(ch.bodies[1].com, (1.0 * np.array([0.1, 0, 0]) + 0.5 * np.array([0.3, 0, 0.05])) / 1.5)
    assert ch.frames["tool"][0] == 2 and ch.bodies[0].limits == (-2.0, 2.0)
    assert ch.bodies[1].origin[1, 1] == 0.0  # cos(pi/2) = 6e-17 taken exact


def test_prismatic_joints_and_toml_actuation(tmp_path):
    toml = tmp_path / "act.toml"
    toml.write_text('[default]\nmodel = "saft_elastic"\n[default.params]\nK = 50.0\n'
                    '[joints.j2]\nmodel = "saft_cubic"\n')
    arm = urdf_arm("two", robot(joint2="prismatic"), "base", "tool", toml)
    assert arm.chain.bodies[1].kind == "prismatic"
    values = {p.name: p.value for p in arm.params}
    assert values["K_1"] == 50.0 and "K_c_2" in values and values["m_2"] == 1.5


@pytest.mark.parametrize("kwargs, tip, actuation, words", [
    ({"joint2": "floating"}, "tool", SAFT, ["'j2'", "'floating'", "revolute, continuous, prismatic, fixed"]),
    ({}, "side", SAFT, ["'side'", "cannot be reached", "'l2'"]),
    ({}, "nowhere", SAFT, ["'nowhere'", "not in the URDF"]),
    ({}, "tool", {"j1": "saft_elastic", "j2": "saft_elastic", "tool_joint": "saft_elastic"},
     ["'tool_joint'", "not moving joints", "j1, j2"]),
    ({}, "tool", {"j1": "saft_elastic", "j9": "saft_elastic"}, ["'j9'", "not moving joints"]),
    ({}, "tool", {"j1": "saft_elastic"}, ["'j2'", "has no actuation"]),
    ({}, "tool", {"*": "spring"}, ["'j1'", "'spring'", "saft_elastic"]),
    ({}, "tool", {"*": {"model": "saft_elastic", "params": {"Q": 1.0}}}, ["'j1'", "['Q']", "K"]),
    ({}, "tool", {"*": {"model": "rigid", "params": {"K": 1.0}}}, ["'j1'", "rigid", "['K']", "D_q"]),
])
def test_bad_input_is_refused_naming_the_link_or_joint(kwargs, tip, actuation, words):
    base = "l2" if tip == "side" else "base"  # 'side' hangs off l1, not below l2
    with pytest.raises(ModelDefinitionError) as err:
        urdf_arm("two", robot(**kwargs), base, tip, actuation)
    for w in words:
        assert w in str(err.value), (w, str(err.value))


@pytest.mark.parametrize("kwargs", [{"mass2": 0.0}, {"inertial2": False}])
def test_zero_mass_link_is_fine_where_a_fixed_child_carries_mass(kwargs):
    """A massless l2 (mass 0, or no <inertial>: once refused) carries the tool: M(q) is regular."""
    ch = load_chain(robot(**kwargs), "base", "tool", robot="two")
    assert ch.bodies[1].mass == 0.5
    assert urdf_arm("two", robot(**kwargs), "base", "tool", SAFT).chain.bodies[1].mass == 0.5


def test_bad_frame_and_bad_inertia_are_refused():
    with pytest.raises(ModelDefinitionError, match="frame 'base' is not a link on the chain"):
        urdf_arm("two", robot(), "l1", "tool", SAFT, frames=("base",))  # above the base: carried by nothing
    bad = robot().replace('ixx="0.01" ixy="0"', 'ixx="0.01" ixy="5"', 1)
    with pytest.raises(ModelDefinitionError, match="link 'l1' has an inertia tensor that is not"):
        load_chain(bad, "base", "tool", robot="two")
    with pytest.raises(ModelDefinitionError, match="does not exist"):
        load_chain("/no/such/file.urdf", "base", "tool", robot="two")


def test_actuation_models_from_python_objects():
    from symbolic.models import saft_cubic

    ch = load_chain(robot(), "base", "tool", robot="two")
    models = actuation_models("two", ch, {"j1": saft_cubic(), "*": "saft_elastic"})
    assert [m.name for m in models] == ["saft_cubic", "saft_elastic"]
