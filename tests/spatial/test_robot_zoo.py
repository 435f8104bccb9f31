"""Issue 23, 2: the robot zoo. Every serial arm of example-robot-data that can be cut to a chain (tests/spatial/data/
zoo/, README there: the sources, and the robots left out with the reason) builds with a SAFT joint at every moving
joint and equals Pinocchio on M, C dq + g, g, inverse dynamics, and the pose and Jacobian of the tip and of one
intermediate frame, to 1e-10 relative (to the largest reference entry of each quantity) at random states.

The reference is Pinocchio's model of the WHOLE URDF (buildModelFromXML of the file's text; a joint named like a
link renamed for Pinocchio only), reduced by buildReducedModel with every joint off the chain locked at the case's
value (0 unless given, a <mimic> joint following the joint it mimics; the same values go to urdf_arm(locked=)):
never a model cut by our own rules, so a body the chain carries and our parser dropped shows as a mismatch.
Pinocchio's continuous joints are (cos, sin) pairs in its q; we compare in joint angles. Our side is the generated
code: the arm's function specs (symbolic.spatial.functions.rigid_body_functions: only those compared), lowered and
emitted by the casadi backend as in `codegen generate` (only the functions compared, no C compiled:
test_the_zoo_evaluates_the_generated_casadi_code checks that text equals the committed package's), executed and
called. A chain whose base is not the URDF root sits in Pinocchio's world at the constant pose T0 of its base link:
poses are compared as T0^-1 T, Jacobians (LOCAL_WORLD_ALIGNED) rotated to base axes, and Pinocchio's gravity is -g0
along the base's z (our convention).

The negative control: one mass 1e-6 off (relative, on our side) fails the same comparison, for every robot.
"""

from __future__ import annotations

import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

from symbolic.backends.casadi_py import emit_casadi_module
from symbolic.backends.blocks import lower_all
from symbolic.spatial.catalog import _saft
from symbolic.spatial.functions import _ident, arm_functions, rigid_body_functions
from symbolic.spatial.model import urdf_arm

pin = pytest.importorskip("pinocchio")
pytestmark = pytest.mark.slow

ZOO = Path(__file__).resolve().parent / "data" / "zoo"
TOL = 1e-10
N_STATES = 25
SAFT = {"*": _saft(1e4, 0.5)}  # every moving joint elastic: K = 10^4 N m/rad, B = 0.5 kg m^2 [A]
TERMS = ("mass_matrix", "nonlinear_effects", "gravity_torque", "inverse_dynamics")


@dataclass(frozen=True)
class Case:
    file: str
    base: str
    tip: str
    mid: str  # an intermediate frame on the chain
    locked: dict = field(default_factory=dict)  # off-chain joints held away from 0 (both sides)


ZOO_CASES = {
    "ur3": Case("ur3_robot.urdf", "base_link", "tool0", "forearm_link"),
    "ur3_joint_limited": Case("ur3_joint_limited_robot.urdf", "base_link", "tool0", "forearm_link"),
    "ur3_gripper": Case("ur3_gripper.urdf", "base_link", "tool0", "forearm_link"),
    "ur5": Case("ur5_robot.urdf", "base_link", "tool0", "forearm_link"),
    "ur5_joint_limited": Case("ur5_joint_limited_robot.urdf", "base_link", "tool0", "forearm_link"),
    "ur5_gripper": Case("ur5_gripper.urdf", "base_link", "tool0", "forearm_link"),
    "ur10": Case("ur10_robot.urdf", "base_link", "tool0", "forearm_link"),
    "ur10_joint_limited": Case("ur10_joint_limited_robot.urdf", "base_link", "tool0", "forearm_link"),
    # the fingers (prismatic, the second a mimic of the first) held open at 2 cm, lumped into link 7
    "panda": Case("panda.urdf", "panda_link0", "panda_hand_tcp", "panda_link4", {"panda_finger_joint1": 0.02}),
    "kinova_j2s6s200": Case("kinova.urdf", "base", "j2s6s200_end_effector", "j2s6s200_link_3"),  # 3 continuous
    "xarm7": Case("xarm7.urdf", "link_base", "link_eef", "link4"),  # link_eef has no <inertial>
    "so100": Case("so100.urdf", "base", "gripper", "lower_arm", {"gripper": 0.3}),  # jaw held at 0.3 rad
    "so101": Case("so101.urdf", "base_link", "gripper_frame_link", "lower_arm_link"),  # jaw at 0
    "z1": Case("z1.urdf", "link00", "gripperStator", "link03", {"jointGripper": -0.5}),
    "b1_z1": Case("b1-z1.urdf", "trunk", "gripperStator", "link03"),  # the Z1 on the B1's trunk, legs locked
    "anymal_kinova": Case("anymal-kinova.urdf", "base", "j2s6s200_end_effector", "j2s6s200_link_3"),
    "talos_left_arm": Case("talos_reduced.urdf", "torso_2_link", "gripper_left_base_link", "arm_left_4_link"),
    # torso and right arm: the head, the left arm and its gripper hang off torso_2 (a moving body), held bent
    "talos_torso_right_arm": Case("talos_reduced.urdf", "base_link", "gripper_right_base_link", "arm_right_3_link",
                                  {"arm_left_2_joint": 0.7, "arm_left_4_joint": -1.2, "head_2_joint": 0.3}),
    "talos_arm_file": Case("talos_left_arm.urdf", "arm_left_1_link", "gripper_left_base_link", "arm_left_4_link"),
    "romeo_left_arm": Case("romeo.urdf", "torso", "l_gripper", "LElbowYawLink"),
    "icub_left_arm": Case("icub.urdf", "chest", "l_gripper", "l_forearm"),
    "baxter_left_arm": Case("baxter.urdf", "torso", "left_gripper", "left_lower_elbow"),
    "pr2_right_arm": Case("pr2.urdf", "torso_lift_link", "r_gripper_tool_frame", "r_elbow_flex_link"),
    # the torso lift (prismatic) and the arm; the head rides on the lift, the five-finger hand under the tip
    "tiago": Case("tiago.urdf", "torso_fixed_link", "hand_grasping_frame", "arm_3_link",
                  {"head_1_joint": 0.5, "hand_index_flex_1_joint": 0.4}),
    "tiago_no_hand": Case("tiago_no_hand.urdf", "torso_lift_link", "arm_tool_link", "arm_4_link"),
    "tiago_pro_left_arm": Case("tiago_pro.urdf", "torso_lift_link", "gripper_left_base_link", "arm_left_4_link"),
    "centauro_left_arm": Case("centauro.urdf", "torso_2", "ball1_tip", "arm1_3"),
    "g1_left_arm": Case("g1_29dof_with_hand_rev_1_0.urdf", "torso_link", "left_hand_palm_link", "left_elbow_link"),
    "simple_humanoid_right_arm": Case("simple_humanoid.urdf", "torso", "r_wrist", "RARM_LINK3"),
    # shoulder and wrist as revolute joints through massless virtual links (no <inertial>): M(q) is regular
    "human_left_arm": Case("human.urdf", "middle_thorax", "left_hand", "left_upperarm"),
    "hextilt_flying_arm_5": Case("hextilt_flying_arm_5.urdf", "hextilt__base_link", "flying_arm_5__gripper",
                                 "flying_arm_5__link_3"),
    "borinot_flying_arm_2": Case("borinot_flying_arm_2.urdf", "borinot__base_link", "flying_arm_2__ee",
                                 "flying_arm_2__link1"),
    "finger_edu": Case("finger_edu.urdf", "base_link", "finger_tip_link", "finger_middle_link"),
    "double_pendulum_continuous": Case("double_pendulum_continuous.urdf", "base_link", "link2", "link1"),
    "asr_twodof": Case("TwoDofs.urdf", "world", "Tip", "Link1"),
}


def chain_joints(case: Case) -> list[str]:
    """The moving joints on the path base -> tip, read from the URDF text (what Pinocchio keeps unlocked)."""
    root = ET.parse(ZOO / case.file).getroot()
    parent = {j.find("child").get("link"): j for j in root.findall("joint")}
    out, at = [], case.tip
    while at != case.base:
        j = parent[at]
        if j.get("type") != "fixed":
            out.append(j.get("name"))
        at = j.find("parent").get("link")
    return out[::-1]


@dataclass
class Reference:
    model: object
    data: object
    T0: object  # pin.SE3: the base link in Pinocchio's world
    continuous: list[bool]


def held(case: Case) -> dict[str, float]:
    """The value of each joint off the chain: case.locked, else a <mimic> joint's multiplier * value + offset of
    the joint it mimics, else 0."""
    root = ET.parse(ZOO / case.file).getroot()
    mimic = {j.get("name"): j.find("mimic") for j in root.findall("joint") if j.find("mimic") is not None}

    def value(name):
        if name in case.locked or name not in mimic:
            return case.locked.get(name, 0.0)
        m = mimic[name]
        return float(m.get("multiplier", "1")) * value(m.get("joint")) + float(m.get("offset", "0"))

    return {j.get("name"): value(j.get("name")) for j in root.findall("joint")}


def pinocchio_urdf(case: Case) -> tuple[str, dict[str, str]]:
    """The URDF text for Pinocchio, and its joint names: a joint named like a link (SO-100's 'gripper') is renamed
    there, since buildReducedModel refuses to lock it ("Several frames match the filter"); nothing else changes."""
    root = ET.parse(ZOO / case.file).getroot()
    links = {ln.get("name") for ln in root.findall("link")}
    names = {}
    for j in root.findall("joint"):
        names[j.get("name")] = j.get("name") + "__pin" if j.get("name") in links else j.get("name")
    for j in root.findall("joint"):
        j.set("name", names[j.get("name")])
        m = j.find("mimic")
        if m is not None:
            m.set("joint", names[m.get("joint")])
    return ET.tostring(root, encoding="unicode"), names


def reference(case: Case) -> Reference:
    """Pinocchio's model of the whole URDF, every joint off the chain locked (at held(case))."""
    text, names = pinocchio_urdf(case)
    ours_of = {v: k for k, v in names.items()}
    full = pin.buildModelFromXML(text)
    keep = set(chain_joints(case))
    values = held(case)
    q_ref = pin.neutral(full)
    lock = []
    for jid in range(1, full.njoints):
        name = ours_of[full.names[jid]]
        if name in keep:
            continue
        lock.append(jid)
        v, jm = values[name], full.joints[jid]
        if jm.nq == 1:
            q_ref[jm.idx_q] = v
        elif jm.nq == 2:  # continuous: (cos, sin)
            q_ref[jm.idx_q:jm.idx_q + 2] = np.cos(v), np.sin(v)
        else:
            raise AssertionError(f"{case.file}: joint {name} with nq = {jm.nq} off the chain")
    unknown = set(case.locked) - {ours_of[full.names[j]] for j in lock}
    assert not unknown, f"locked values for joints that are not off the chain: {unknown}"
    model = pin.buildReducedModel(full, lock, q_ref)
    assert [ours_of[nm] for nm in list(model.names)[1:]] == chain_joints(case)
    data = model.createData()
    pin.framesForwardKinematics(model, data, pin.neutral(model))
    T0 = data.oMf[model.getFrameId(case.base, pin.BODY)].copy()
    model.gravity.linear = T0.rotation @ np.array([0.0, 0.0, -9.81])  # -g0 along the base's z
    continuous = [model.joints[j].nq == 2 for j in range(1, model.njoints)]
    return Reference(model, model.createData(), T0, continuous)


def pin_q(ref: Reference, q: np.ndarray) -> np.ndarray:
    """Joint angles -> Pinocchio's configuration ((cos, sin) for a continuous joint)."""
    out = []
    for qi, c in zip(q, ref.continuous):
        out += [np.cos(qi), np.sin(qi)] if c else [qi]
    return np.array(out)


def reference_terms(ref: Reference, case: Case, q, dq, ddq) -> dict:
    model, data, T0 = ref.model, ref.data, ref.T0
    qp = pin_q(ref, q)
    M = pin.crba(model, data, qp)
    out = {"M": np.triu(M) + np.triu(M, 1).T, "h": pin.nonLinearEffects(model, data, qp, dq).copy(),
           "g": pin.computeGeneralizedGravity(model, data, qp).copy(), "tau": pin.rnea(model, data, qp, dq, ddq).copy()}
    pin.framesForwardKinematics(model, data, qp)
    R0t = T0.rotation.T
    for fr in (case.mid, case.tip):
        fid = model.getFrameId(fr, pin.BODY)
        T = T0.actInv(data.oMf[fid])
        out[f"pose {fr}"] = np.hstack([T.rotation, T.translation[:, None]])
        J = pin.computeFrameJacobian(model, data, qp, fid, pin.LOCAL_WORLD_ALIGNED)
        out[f"J {fr}"] = np.vstack([R0t @ J[:3], R0t @ J[3:]])
    return out


@dataclass
class Ours:
    arm: object
    fns: dict  # spec name -> casadi.Function
    p: np.ndarray
    seconds: float  # build + derive + lower + emit + casadi build


@lru_cache(maxsize=None)
def ours(name: str) -> Ours:
    """The arm of the case, its compared functions generated by the casadi backend and loaded."""
    case = ZOO_CASES[name]
    t0 = time.perf_counter()
    kw = {"locked": dict(case.locked)} if case.locked else {}
    arm = urdf_arm(f"zoo_{name}", ZOO / case.file, case.base, case.tip, SAFT, frames=(case.mid, case.tip),
                   fbl=False, **kw)
    wanted = {*TERMS, *(f"{k}_{_ident(f)}" for f in (case.mid, case.tip) for k in ("pose", "jacobian"))}
    specs = [s for s in rigid_body_functions(arm) if s.name in wanted]
    assert len(specs) == len(wanted)
    fns = _built(emit_casadi_module(arm, _lowered(arm, specs), "# the robot zoo"), f"<zoo {name} casadi_functions.py>")
    return Ours(arm, fns, np.array([p.value for p in arm.params]), time.perf_counter() - t0)


def _lowered(arm, specs) -> list:
    """The specs lowered as `codegen generate` lowers an arm's (against the blocks they share)."""
    return lower_all(specs, {p.name for p in arm.params}).lowered


def call(fn, *args) -> np.ndarray:
    out = fn(*args)
    return np.array(out[0] if isinstance(out, (list, tuple)) else out, dtype=float)


def our_terms(o: Ours, case: Case, x, ddq, p) -> dict:
    n = o.arm.links
    f = o.fns
    out = {"M": call(f["mass_matrix"], x, p), "h": call(f["nonlinear_effects"], x, p).reshape(n),
           "g": call(f["gravity_torque"], x, p).reshape(n), "tau": call(f["inverse_dynamics"], x, ddq, p).reshape(n)}
    for fr in (case.mid, case.tip):
        out[f"pose {fr}"] = call(f[f"pose_{_ident(fr)}"], x, p)
        out[f"J {fr}"] = call(f[f"jacobian_{_ident(fr)}"], x, p)
    return out


def rel(a, b) -> float:
    """Largest difference relative to the largest reference entry."""
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


def compare(name: str, p: np.ndarray | None = None, n_states: int = N_STATES) -> tuple[bool, dict]:
    """(every quantity within TOL, worst relative error per quantity) over random states."""
    case, o = ZOO_CASES[name], ours(name)
    ref = reference(case)
    n = o.arm.links
    assert [b.joint for b in o.arm.chain.bodies] == chain_joints(case)
    rng = np.random.default_rng(23)
    worst: dict = {}
    for _ in range(n_states):
        q, dq = rng.uniform(-np.pi, np.pi, n), rng.uniform(-3, 3, n)
        x = np.concatenate([q, q + rng.uniform(-0.01, 0.01, n), dq, rng.uniform(-3, 3, n)])  # (q, theta, dq, dtheta)
        ddq = rng.uniform(-5, 5, n)
        want = reference_terms(ref, case, q, dq, ddq)
        have = our_terms(o, case, x, ddq, o.p if p is None else p)
        for k, v in want.items():
            assert have[k].shape == v.shape, (k, have[k].shape, v.shape)
            worst[k] = max(worst.get(k, 0.0), rel(have[k], v))
    return max(worst.values()) < TOL, worst


@pytest.mark.parametrize("name", ZOO_CASES)
def test_zoo_arm_equals_pinocchio_on_the_whole_urdf(name):
    ok, worst = compare(name)
    o = ours(name)
    print(f"\nzoo {name}: {o.arm.links} dof, generated in {o.seconds:.1f} s, worst "
          + ", ".join(f"{k} {v:.1e}" for k, v in worst.items()))
    assert len(worst) == 8
    assert ok, worst


@pytest.mark.parametrize("name", ZOO_CASES)
def test_zoo_negative_control_one_mass_off_fails(name):
    """The heaviest moving body after the first 1e-6 heavier (relative, our side): the comparison reports failure."""
    o = ours(name)
    masses = {i: p for i, p in enumerate(o.arm.params) if p.name.startswith("m_") and p.name != "m_1"}
    i = max(masses, key=lambda k: masses[k].value)  # body 1 turns about the first axis: little weight on M and g
    p = o.p.copy()
    p[i] *= 1 + 1e-6
    ok, worst = compare(name, p, n_states=5)
    assert not ok and max(worst["M"], worst["g"]) > 10 * TOL, worst
    assert worst[f"pose {ZOO_CASES[name].tip}"] < TOL  # a mass changes no kinematics: it is the mass that fails


def _built(text: str, where: str) -> dict:
    namespace: dict = {}
    exec(compile(text, where, "exec"), namespace)
    return namespace["build"]()


def test_the_zoo_evaluates_the_generated_casadi_code():
    """What the zoo calls computes what `codegen generate` writes: the built-in ur5_saft's compared functions,
    derived and emitted the zoo's way (rigid_body_functions, not the whole arm_functions, lowered by the same
    lower_all), equal those of the committed generated/ur5_saft/casadi_functions.py at random states to 1e-13
    (the statements are grouped otherwise: the shared blocks are planned over the functions derived)."""
    from symbolic.spatial.catalog import ur5_saft

    arm = ur5_saft()
    committed = (Path(__file__).resolve().parents[2] / "generated" / "ur5_saft" / "casadi_functions.py").read_text()
    names = (*TERMS, "pose_tool0", "jacobian_tool0")
    specs = [s for s in rigid_body_functions(arm) if s.name in names]
    zoo = _built(emit_casadi_module(arm, _lowered(arm, specs), "# zoo"), "<zoo ur5>")
    gen = _built(committed, "<generated ur5_saft>")
    p = np.array([q.value for q in arm.params])
    rng = np.random.default_rng(5)
    n = arm.links
    for _ in range(20):
        x = rng.uniform(-2, 2, 4 * n)
        for fname in names:
            args = (x, rng.uniform(-5, 5, n), p) if fname == "inverse_dynamics" else (x, p)
            want = call(gen[fname], *args)
            assert np.max(np.abs(call(zoo[fname], *args) - want)) <= 1e-13 * max(1.0, np.max(np.abs(want))), fname


def test_rigid_body_functions_and_arm_functions_are_one_derivation_each_per_arm():
    """rigid_body_functions derives a part of the program: the same arm cannot then be derived whole (its program
    would hold the frames before the Coriolis partials), nor the other way round; both errors name the arm."""
    from symbolic import catalog

    arm = catalog.get("arm2_elastic")
    assert [s.name for s in rigid_body_functions(arm)][:5] == list(TERMS[:2]) + ["coriolis_dq", *TERMS[2:]]
    with pytest.raises(ValueError, match="arm2_elastic.*rigid_body_functions"):
        arm_functions(arm)
    whole = catalog.get("arm2_elastic")
    arm_functions(whole)
    with pytest.raises(ValueError, match="arm2_elastic.*derived already"):
        rigid_body_functions(whole)
