"""Issue 23 section 6: ambiguous or broken URDF files are refused, each naming the item and the fix (before, a
cycle made urdf_arm spin forever, duplicates were last-definition-wins, a mimic joint was an independent actuated
joint, a truncated file was "recovered", a nan origin failed later with "cannot convert float NaN to integer")."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

from symbolic.models import ModelDefinitionError
from symbolic.spatial.urdf import load_chain

ROOT = Path(__file__).resolve().parents[2]
INERTIAL = '<inertial><origin xyz="0 0 0.1" rpy="0 0 0"/><mass value="1.0"/>' \
           '<inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>'


def link(name):
    return f'<link name="{name}">{INERTIAL}</link>'


def joint(name, parent, child, kind="revolute", origin='xyz="0 0 0.2" rpy="0 0 0"', axis="0 0 1", extra=""):
    return (f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin {origin}/><axis xyz="{axis}"/>'
            f'<limit lower="-1" upper="1" effort="1" velocity="1"/>{extra}</joint>')


def urdf(*items):
    return '<robot name="r">' + "".join(items) + "</robot>"


GOOD = [link("base"), link("a"), link("b"), joint("ja", "base", "a"), joint("jb", "a", "b")]


def test_the_good_file_loads():
    assert [b.joint for b in load_chain(urdf(*GOOD), "base", "b").bodies] == ["ja", "jb"]


def test_a_cycle_is_refused_and_cannot_hang():
    """The walk from the tip back to the base used to spin forever in a loop: run in a subprocess, 120 s guard."""
    loop = urdf(link("base"), link("a"), link("b"), link("c"), joint("ja", "b", "a"), joint("jb", "a", "b"),
                joint("jc", "b", "c"))
    self_loop = urdf(link("base"), link("a"), joint("ja", "base", "a"), joint("jself", "a", "a"))
    code = textwrap.dedent(f"""
        from symbolic.models import ModelDefinitionError
        from symbolic.spatial.urdf import load_chain
        for text, words in (({loop!r}, ("cycle", "'a'", "'b'")), ({self_loop!r}, ("'jself'", "own parent"))):
            try:
                load_chain(text, "base", "c" if "jc" in text else "a", robot="r")
            except ModelDefinitionError as exc:
                assert all(w in str(exc) for w in words), str(exc)
                print("refused:", exc)
            else:
                raise SystemExit("accepted a cycle")
    """)
    run = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120,
                         env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
    assert run.returncode == 0, run.stdout + run.stderr
    assert run.stdout.count("refused:") == 2


@pytest.mark.parametrize("items, words", [
    ([*GOOD, link("a")], ["link name 'a' is defined twice", "unique"]),
    ([*GOOD, link("c"), joint("ja", "b", "c")], ["joint name 'ja' is defined twice", "unique"]),
    ([*GOOD, link("c"), joint("jx", "c", "b")], ["'b' is the child of two joints", "'jb'", "'jx'"]),
    ([link("base"), link("a"), link("b"), joint("ja", "base", "a"),
      joint("jb", "a", "b", extra='<mimic joint="ja"/>')], ["'jb' on the chain is a <mimic> joint", "independent"]),
    ([*GOOD, joint("jz", "b", "nowhere")], ["'jz'", "child link 'nowhere'", "not defined"]),
    ([link("base"), link("a"), link("b"), joint("ja", "base", "a"), joint("jb", "a", "b", kind="hinge")],
     ["'jb'", "'hinge'"]),
    ([link("base"), link("a"), link("b"), joint("ja", "base", "a"),
      '<joint name="jb" type="revolute"><parent link="a"/><child link="b"/><origin xyz="0 0 0"/>'
      '<origin xyz="1 0 0"/></joint>'], ["'jb'", "2 <origin>"]),
])
def test_ambiguous_files_are_refused(items, words):
    with pytest.raises(ModelDefinitionError) as err:
        load_chain(urdf(*items), "base", "b", robot="r")
    for w in words:
        assert w in str(err.value), (w, str(err.value))


@pytest.mark.parametrize("cut", [40, 120, -30, -8])
def test_a_truncated_file_is_refused(tmp_path, cut):
    path = tmp_path / "t.urdf"
    path.write_text(urdf(*GOOD)[:cut])
    with pytest.raises(ModelDefinitionError, match="not well-formed XML"):
        load_chain(path, "base", "b", robot="r")


def test_a_root_that_is_not_robot_is_refused():
    with pytest.raises(ModelDefinitionError, match="root element is <sdf>"):
        load_chain("<sdf></sdf>", "base", "b", robot="r")


BAD_NUMBERS = ["nan", "inf", "-inf", "1e999", "abc", "1,5", "0x10", ""]


@pytest.mark.parametrize("bad", BAD_NUMBERS)
@pytest.mark.parametrize("where, old, new, words", [
    ("joint origin xyz", 'xyz="0 0 0.2" rpy="0 0 0"/><axis xyz="0 0 1"/><limit lower="-1"',
     'xyz="0 {bad} 0.2" rpy="0 0 0"/><axis xyz="0 0 1"/><limit lower="-1"', ["joint 'ja' <origin> xyz"]),
    ("joint origin rpy", 'xyz="0 0 0.2" rpy="0 0 0"/><axis xyz="0 0 1"/><limit lower="-1"',
     'xyz="0 0 0.2" rpy="0 0 {bad}"/><axis xyz="0 0 1"/><limit lower="-1"', ["joint 'ja' <origin> rpy"]),
    ("axis", '<axis xyz="0 0 1"/>', '<axis xyz="0 {bad} 1"/>', ["joint 'ja' <axis> xyz"]),
    ("limit", 'lower="-1"', 'lower="{bad}"', ["joint 'ja' <limit> lower"]),
    ("mass", '<mass value="1.0"/>', '<mass value="{bad}"/>', ["link 'base' mass"]),
    ("inertia", 'iyz="0"', 'iyz="{bad}"', ["link 'base' inertia iyz"]),
    ("inertial origin", '<origin xyz="0 0 0.1" rpy="0 0 0"/><mass', '<origin xyz="0 0 0.1" rpy="{bad} 0 0"/><mass',
     ["link 'base' <inertial> <origin> rpy"]),
])
def test_a_bad_number_is_refused_naming_it(bad, where, old, new, words):
    """Every number of the file (this one on the first joint or link: also those the chain does not use)."""
    text = urdf(*GOOD)
    assert old in text, where
    text = text.replace(old, new.format(bad=bad), 1)
    with pytest.raises(ModelDefinitionError) as err:
        load_chain(text, "base", "b", robot="r")
    for w in [*words, "not a finite number"] if bad else words:
        assert w in str(err.value), (w, str(err.value))


def test_a_wrong_count_of_numbers_is_refused():
    text = urdf(*GOOD).replace('<axis xyz="0 0 1"/>', '<axis xyz="0 1"/>', 1)
    with pytest.raises(ModelDefinitionError, match="joint 'ja' <axis> xyz='0 1' must be three numbers"):
        load_chain(text, "base", "b", robot="r")


# ------------------------------------------------------------------- massless bodies (issue 23 sections 2, 4)

POINT = '<link name="b"><inertial><origin xyz="0.1 0 0"/><mass value="1"/>' \
        '<inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial></link>'


def massless(a: str, tip_link: str = '<link name="c"/>') -> str:
    """base -j1 (z)-> a -j2 (y)-> b (1 kg point at x = 0.1) -j3 (x)-> c."""
    return urdf('<link name="base"/>', a, POINT, tip_link,
                joint("j1", "base", "a", origin='xyz="0 0 0"'),
                joint("j2", "a", "b", origin='xyz="0 0 0"', axis="0 1 0"),
                joint("j3", "b", "c", origin='xyz="0 0 0"', axis="1 0 0"))


@pytest.mark.parametrize("a", ['<link name="a"/>', '<link name="a"><inertial><mass value="0"/></inertial></link>'])
def test_a_massless_moving_body_that_carries_mass_loads(a):
    """Once refused ('no <inertial>', then 'M(q) would be singular' for the <mass value="0"/> it advised), though
    b makes M(q) regular, as Pinocchio accepts it: M = diag(m (0.1 cos q2)^2, m 0.1^2) for the point mass b."""
    from symbolic.models.arms import mass_matrix_at
    from symbolic.spatial.model import urdf_arm

    ch = load_chain(massless(a), "base", "b")
    assert [b.mass for b in ch.bodies] == [0.0, 1.0] and not ch.bodies[0].inertia.any()
    arm = urdf_arm("massless", massless(a), "base", "b", {"*": "saft_elastic"})
    values = {**{sp.Symbol(p.name): p.value for p in arm.params}, **{s: 0.0 for s in arm.state}}
    values[arm.q[1]] = 0.3
    M = mass_matrix_at(arm, values)
    np.testing.assert_allclose(M, np.diag([(0.1 * np.cos(0.3)) ** 2, 0.01]), rtol=1e-14, atol=1e-16)


def test_a_massless_body_keeps_its_rotational_inertia():
    """A body of mass 0 with an inertia: the inertia counts (the lumping once returned zero for zero mass)."""
    a = ('<link name="a"><inertial><origin xyz="0 0 0" rpy="0 0 1.5707963267948966"/><mass value="0"/>'
         '<inertia ixx="0.5" ixy="0" ixz="0" iyy="0.25" iyz="0" izz="0.125"/></inertial></link>')
    body = load_chain(massless(a), "base", "b").bodies[0]
    assert body.mass == 0.0 and not body.com.any()
    np.testing.assert_array_equal(body.inertia, np.diag([0.25, 0.5, 0.125]))  # rotated by pi/2 about z


def test_a_joint_that_moves_no_mass_is_refused_naming_it():
    """The tip joint j3 moves only c, massless: M(q) is singular everywhere; named with its link and the fix."""
    from symbolic.spatial.model import urdf_arm

    with pytest.raises(ModelDefinitionError) as err:
        urdf_arm("massless", massless('<link name="a"/>'), "base", "c", {"*": "saft_elastic"})
    for words in ("arm 'massless'", "M(q) is singular", "joint 3 'j3'", "the links 'c'", "moves no mass",
                  "(zero: m_3 = 0, Ixx_3 = 0, Iyy_3 = 0, Izz_3 = 0)", "<inertial>", "choose a tip above"):
        assert words in str(err.value), (words, str(err.value))
    # c given a mass off the x axis: regular
    c = '<link name="c"><inertial><origin xyz="0 0.1 0"/><mass value="1"/><inertia/></inertial></link>'
    assert urdf_arm("massless", massless('<link name="a"/>', c), "base", "c", {"*": "saft_elastic"}).links == 3


def test_an_inertial_without_a_mass_is_refused():
    a = '<link name="a"><inertial><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>'
    with pytest.raises(ModelDefinitionError, match=r"link 'a' has an <inertial> without <mass value=...>; give"):
        load_chain(massless(a), "base", "b")
