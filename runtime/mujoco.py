"""MuJoCo as an independent plant for the URDF arms (extra `mujoco`): the links, their joints and the contacts are
MuJoCo's, the transmission is ours.

- Scene (MujocoPlant): the arm's URDF through MuJoCo's own URDF importer (visuals and collision meshes stripped,
  inertia from the <inertial> elements only, joint limits off), so that MuJoCo computes the link dynamics and fuses
  the fixed bodies itself (an independent check of our lumping); joints off the chain (the Panda's fingers) are
  removed and their bodies held at the arm's locked values. Per compliant joint a rotor: a body on a hinge about
  its own axis through its centre of mass, attached to the world (no gravity torque, inertia B about the axis),
  damping D_theta, driven by a motor actuator of gear 1: the reduced model (Spong's assumption, 3.5-3.6 per joint).
  Link damping D_q is the joints' damping; gravity -g0 along z of the base; RK4 at the control period.
- Spring: a passive-force callback in C (runtime/c/mujoco_spring.c, built against the wheel's headers, set by
  mujoco.set_mjcb_passive) that assembles our state x from qpos/qvel and adds -tau_e to the link dof and +tau_e
  to the rotor dof, tau_e from the generated C flexibility_torque (called directly, never re-implemented);
  spring="tendon": a fixed tendon q_i - theta_i of stiffness K_i instead (a linear SAFT only, no callback: the
  cross-check). MuJoCo's callback is global: the C callback looks each model up in its registry (slots
  published atomically, registration under a lock), so plants stepped in several threads each get their own
  spring, without the GIL; other models go to the callback found before the first plant (a C function; a Python
  one is refused: MuJoCo's compiler cannot run it), restored when the last plant closes (close(), or
  `with MujocoPlant(...) as plant`). A Python callback was the first try: with one installed, MuJoCo's compiler
  fails ("Python exception raised") on every model it compiles, so a second plant could not be built.
- Closed loop (simulate_mujoco): a controller u = controller(t, x) of ours, sampled at the control period
  (zero-order hold), reads MuJoCo's state and drives the rotors; optionally the discrete momentum residual
  (8.9-8.10, generated residual_update) beside it and MuJoCo's contact torques on the joints (qfrc_constraint,
  and J^T f from mj_contactForce and mj_jac at each contact point) as signals.
"""

from __future__ import annotations

import ctypes
import math
import threading
import time
import xml.etree.ElementTree as ET
from importlib import resources
from pathlib import Path

import numpy as np

from .controllers import parameter_vector
from .collision import MomentumResidual
from .simulate import SimulationResult

EXTRA = "mujoco"
SPRINGS = ("callback", "tendon")
MOVING = ("revolute", "continuous", "prismatic")
# The URDF arms of the catalog (symbolic/spatial/catalog.py): URDF file (package data), base, tip, locked joints.
URDF_ARMS = {
    "panda_saft": ("panda.urdf", "panda_link0", "panda_hand_tcp", {}),
    "ur5_saft": ("ur5.urdf", "base_link", "tool0", {}),
}
LINK_PARAMS = ("m", "cx", "cy", "cz", "Ixx", "Ixy", "Ixz", "Iyy", "Iyz", "Izz")


def load_mujoco():
    """The mujoco package, or an ImportError that names the extra to install."""
    try:
        import mujoco
    except ImportError as exc:
        raise ImportError(f"runtime.mujoco needs MuJoCo, the optional extra {EXTRA!r}: pip install "
                          f"'compliant-codegen[{EXTRA}]' (or pip install mujoco); import failed: {exc}") from None
    return mujoco


# ------------------------------------------------------------------------------------- the passive callback

_LOCK = threading.Lock()
_REGISTERED: set[int] = set()  # MjModel addresses with a spring in the C registry
_PREVIOUS: list = []  # [the callback installed before the first plant], while plants are registered
SOURCE_DIR = Path(__file__).resolve().parent / "c"
_LIBRARY: list = []  # [the loaded spring library], once per process


def spring_library(mj=None):
    """runtime/c/mujoco_spring.c compiled against the installed MuJoCo's headers (cached like the models)."""
    from generated import _support

    if _LIBRARY:
        return _LIBRARY[0]
    mj = mj or load_mujoco()
    include = Path(mj.__file__).resolve().parent / "include"
    flags = (*_support.CFLAGS, f"-I{include}", f'-DCOMPLIANT_MUJOCO="{mj.__version__}"')
    try:
        lib = _support.cached_library("mujoco_spring", SOURCE_DIR, ("mujoco_spring.c",),
                                      "the MuJoCo spring callback", flags=flags)
    except _support.CompilerNotFound as exc:
        raise _support.BuildError(f"the MuJoCo spring callback: {exc}; set $CC, or use spring='tendon' (a linear "
                                  f"SAFT)") from None
    handle = _support._LOADED.get(str(lib)) or ctypes.CDLL(str(lib))
    _support._LOADED[str(lib)] = handle
    if not getattr(handle, "_configured", False):
        P, INT = ctypes.c_void_p, ctypes.c_int
        for name, restype, argtypes in (("spring_add", INT, [P, P, P, INT, P, P]), ("spring_remove", INT, [P]),
                                        ("spring_status", INT, [P]), ("spring_set_previous", None, [P])):
            fn = getattr(handle, name)
            fn.restype, fn.argtypes = restype, argtypes
        handle._configured = True
    _LIBRARY[:] = [handle]
    return handle


def _register(mj, plant) -> None:
    lib = spring_library(mj)
    fn = getattr(_support_library(plant.fns), f"{plant.name}_flexibility_torque")
    idx = [np.ascontiguousarray(a, dtype=np.intc) for a in (plant.qpos_index, plant.dof_index)]
    plant._keep = (plant.pv, *idx)  # the C registry points at these
    with _LOCK:
        if not _REGISTERED:
            prev = _foreign_callback(mj, plant.name)
            _PREVIOUS[:] = [prev]
            lib.spring_set_previous(None if prev is None else ctypes.cast(prev, ctypes.c_void_p))
            mj.set_mjcb_passive(lib.spring_passive)
        status = lib.spring_add(plant.model._address, ctypes.cast(fn, ctypes.c_void_p), plant.pv.ctypes.data,
                                plant.fns.module.LINKS, idx[0].ctypes.data, idx[1].ctypes.data)
        if status < 0:
            if not _REGISTERED:
                _restore(mj, lib)
            raise RuntimeError(f"{plant.name}: the spring registry is full (64 open plants) or the arm has more than "
                               f"32 joints; close plants you no longer step")
        _REGISTERED.add(plant.model._address)


def _foreign_callback(mj, name: str):
    """The passive callback installed by someone else (None, or a C function this one can chain to)."""
    prev = mj.get_mjcb_passive()
    if prev is not None and not isinstance(prev, ctypes._CFuncPtr):
        raise RuntimeError(f"{name}: another passive-force callback (a Python callable, {prev!r}) is installed; "
                           "MuJoCo has one global callback, its compiler cannot run a Python one (every compile "
                           "fails), and C cannot chain to it: remove it (mujoco.set_mjcb_passive(None)) or give it "
                           "as a ctypes function")
    return prev


def _restore(mj, lib) -> None:
    mj.set_mjcb_passive(_PREVIOUS[0] if _PREVIOUS else None)
    lib.spring_set_previous(None)
    _PREVIOUS.clear()


def _unregister(mj, plant) -> None:
    lib = spring_library(mj)
    with _LOCK:
        if plant.model._address in _REGISTERED:
            lib.spring_remove(plant.model._address)
            _REGISTERED.discard(plant.model._address)
            if not _REGISTERED:
                _restore(mj, lib)


def _support_library(fns):
    from generated import _support

    return _support.load_library(fns.module)


# ------------------------------------------------------------------------------------------------ the URDF


def _chain_joints(root: ET.Element, base: str, tip: str, model: str) -> tuple[list[str], list[str]]:
    """(the moving joints base -> tip in order, the links on the way from the root to the base)."""
    parent = {j.find("child").get("link"): j for j in root.findall("joint")}
    path, at = [], tip
    while at != base:
        j = parent.get(at)
        if j is None:
            raise _input_error(model, f"the tip link {tip!r} is not below the base link {base!r} in the URDF; give "
                                      f"the base and tip the arm was generated with")
        path.append(j)
        at = j.find("parent").get("link")
    above = []
    while at in parent:
        j = parent[at]
        if j.get("type") != "fixed":
            raise _input_error(model, f"the base link {base!r} moves in the URDF (joint {j.get('name')!r}); "
                                      f"runtime.mujoco needs a base fixed to the URDF's root")
        at = j.find("parent").get("link")
        above.append(at)
    return [j.get("name") for j in reversed(path) if j.get("type") in MOVING], above


def _held(root: ET.Element, name: str, locked: dict) -> float:
    """The value an off-chain joint is held at: locked, its mimicked joint's (multiplier, offset), or 0."""
    j = next(e for e in root.findall("joint") if e.get("name") == name)
    mimic = j.find("mimic")
    if mimic is None:
        return float(locked.get(name, 0.0))
    return float(mimic.get("multiplier", "1")) * _held(root, mimic.get("joint"), locked) + \
        float(mimic.get("offset", "0"))


def _input_error(model: str, text: str):
    from generated._support import ModelInputError

    return ModelInputError(f"{model}: {text}")


def urdf_source(model: str, urdf=None, base=None, tip=None, locked=None):
    """(URDF text, base, tip, locked) of a generated URDF arm: the catalog's, or those given."""
    if urdf is None:
        if model not in URDF_ARMS:
            raise _input_error(model, f"runtime.mujoco builds its scene from the arm's URDF; {model!r} has none "
                                      f"known (the built-in URDF arms: {', '.join(URDF_ARMS)}); for an arm of "
                                      f"urdf_arm(...) give urdf=, base=, tip= (and locked=) as it was generated")
        fname, base0, tip0, locked0 = URDF_ARMS[model]
        text = resources.files("symbolic.spatial").joinpath("data", fname).read_text()
        return text, base or base0, tip or tip0, dict(locked0 if locked is None else locked)
    if base is None or tip is None:
        raise _input_error(model, "with urdf= give base= and tip= (the links the arm was generated with)")
    text = Path(urdf).read_text() if isinstance(urdf, Path) or "<" not in str(urdf) else str(urdf)
    return text, base, tip, dict(locked or {})


# ------------------------------------------------------------------------------------------------ the plant


class MujocoPlant:
    """The MuJoCo scene of a generated URDF arm (a name, module or loaded functions): .spec, .model, .data.

    p: parameter overrides of the joints (K_i, B_i, D_theta_i, D_q_i) and g0; the links are the URDF's (a link
    parameter that differs is refused). period: MuJoCo's timestep (RK4). spring: "callback" (the generated
    flexibility torque) or "tendon" (linear SAFT: fixed tendon of stiffness K_i). table: height [m] of a table
    top (base frame) under the tip, with a sphere of tip_radius at the tip frame (MuJoCo's contact); None: no
    contact. urdf, base, tip, locked: for an arm not in URDF_ARMS."""

    def __init__(self, model, *, p=None, period: float = 1e-3, spring: str = "callback", table: float | None = None,
                 tip_radius: float = 0.01, table_xy=(0.0, 0.0), urdf=None, base=None, tip=None, locked=None,
                 backend: str = "c") -> None:
        from .simulate import _resolve

        self.fns = _resolve(model, backend)
        mod = self.fns.module
        self.name, n = mod.MODEL, mod.LINKS
        if spring not in SPRINGS:
            raise mod.ModelInputError(f"{self.name}: spring must be one of {SPRINGS}, got {spring!r}")
        if not (isinstance(period, (int, float)) and math.isfinite(period) and period > 0):
            raise mod.ModelInputError(f"{self.name}: period must be a finite number > 0 (s), got {period!r}")
        if mod.TYPOLOGY != "arm" or any(m.startswith("theta_c") for m in mod.STATE) or \
                len(mod.MOTORS) != n or "pd_regulator" not in mod.FUNCTIONS:
            raise mod.ModelInputError(f"{self.name}: runtime.mujoco takes URDF arms with one SAFT motor per joint "
                                      f"(e.g. {', '.join(URDF_ARMS)}); this model is a {mod.TYPOLOGY} with "
                                      f"motors {list(mod.MOTORS)}")
        self.mj = mj = load_mujoco()
        if not _REGISTERED:
            _foreign_callback(mj, self.name)
        text, base, tip, locked = urdf_source(self.name, urdf, base, tip, locked)
        self.pv = self.fns.param_vector(p)
        self._check_links(p)
        self.params = dict(zip(mod.PARAMS, self.pv.tolist()))
        self.period, self.spring_kind, self.table = float(period), spring, table
        self.base, self.tip = base, tip
        self.spec = self._scene(mj, text, base, tip, locked, table, tip_radius, table_xy)
        self.model = self.spec.compile()
        self.data = mj.MjData(self.model)
        m = self.model
        jid = [mj.mj_name2id(m, mj.mjtObj.mjOBJ_JOINT, nm) for nm in (*self.joints, *self.rotors)]
        self.qpos_index = np.array([m.jnt_qposadr[j] for j in jid])
        self.dof_index = np.array([m.jnt_dofadr[j] for j in jid])
        self.link_dofs, self.rotor_dofs = self.dof_index[:n], self.dof_index[n:]
        self.tip_site = mj.mj_name2id(m, mj.mjtObj.mjOBJ_SITE, "tip")
        self.base_site = mj.mj_name2id(m, mj.mjtObj.mjOBJ_SITE, "base")
        self.tip_geom = mj.mj_name2id(m, mj.mjtObj.mjOBJ_GEOM, "tip") if table is not None else -1
        mj.mj_forward(m, self.data)
        if not (np.allclose(self.data.site_xpos[self.base_site], 0, atol=1e-12) and
                np.allclose(self.data.site_xmat[self.base_site], np.eye(3).ravel(), atol=1e-12)):
            raise mod.ModelInputError(f"{self.name}: the base link {base!r} is not at the URDF root's frame; "
                                      f"runtime.mujoco needs base = the root (or fixed to it at the identity)")
        self._closed = False
        if spring == "callback":
            _register(mj, self)

    # -- scene

    def _check_links(self, p) -> None:
        """The links come from the URDF: p may change the joint parameters and g0, not a link's inertia."""
        mod = self.fns.module
        names = list(mod.PARAMS)
        for i, name in enumerate(names):
            if name.split("_")[0] in LINK_PARAMS and name.rsplit("_", 1)[-1].isdigit() and \
                    self.pv[i] != mod.PARAMS[name]:
                raise mod.ModelInputError(
                    f"{self.name}: p sets the link parameter {name} = {self.pv[i]:g} (URDF: {mod.PARAMS[name]:g}); "
                    f"the MuJoCo scene takes the links from the URDF: change the URDF (a payload as a link) instead")
        bad = parameter_vector(self.fns, p)  # finite, and in range:
        if bad is not None and (why := self.fns.parameters.problem(bad)):
            raise mod.ModelInputError(f"{self.name}: {why}")

    def _scene(self, mj, text, base, tip, locked, table, tip_radius, table_xy):
        n = self.fns.module.LINKS
        root = ET.fromstring(text)
        for link in root.findall("link"):  # meshes are not shipped; MuJoCo needs no geometry for the dynamics
            for tag in ("visual", "collision"):
                for el in link.findall(tag):
                    link.remove(el)
        self.joints, _ = _chain_joints(root, base, tip, self.name)
        if len(self.joints) != n:
            raise _input_error(self.name, f"the URDF chain {base} -> {tip} has {len(self.joints)} moving joints "
                                          f"({', '.join(self.joints)}), the model {n}; give its URDF, base and tip")
        spec = mj.MjSpec.from_string(ET.tostring(root, encoding="unicode"))
        spec.modelname = f"{self.name}_mujoco"
        spec.compiler.inertiafromgeom = mj.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
        spec.compiler.fusestatic = True
        for eq in list(spec.equalities):  # the importer's <mimic> couplings: off-chain joints are held instead
            spec.delete(eq)
        P = self.params
        for j in list(spec.joints):
            if j.name in self.joints:
                i = self.joints.index(j.name) + 1
                j.limited = mj.mjtLimited.mjLIMITED_FALSE
                j.actfrclimited = mj.mjtLimited.mjLIMITED_FALSE
                j.damping[0], j.frictionloss, j.armature, j.stiffness[0] = P[f"D_q_{i}"], 0.0, 0.0, 0.0
                continue
            value, body = _held(root, j.name, locked), j.parent  # an off-chain joint: its body held at value
            axis = np.asarray(j.axis, dtype=float) / np.linalg.norm(j.axis)
            if np.any(np.asarray(j.pos) != 0) and j.type != mj.mjtJoint.mjJNT_SLIDE:
                raise _input_error(self.name, f"joint {j.name!r} is off the body origin; not supported")
            R = np.zeros(9)
            mj.mju_quat2Mat(R, np.asarray(body.quat, dtype=float))
            if j.type == mj.mjtJoint.mjJNT_SLIDE:
                body.pos = np.asarray(body.pos) + R.reshape(3, 3) @ axis * value
            else:
                dq, out = np.zeros(4), np.zeros(4)
                mj.mju_axisAngle2Quat(dq, axis, value)
                mj.mju_mulQuat(out, np.asarray(body.quat, dtype=float), dq)
                body.quat = out
            spec.delete(j)
        spec.body(base).add_site(name="base", pos=[0, 0, 0], group=4)
        tip_body = spec.body(tip)
        tip_body.add_site(name="tip", pos=[0, 0, 0], size=[0.005, 0, 0])
        self.rotors = [f"rotor_{i}" for i in range(1, n + 1)]
        world = spec.worldbody
        for i, name in enumerate(self.rotors, 1):  # beside the arm, out of its way; their geoms collide with nothing
            B = P[f"B_{i}"]
            r = world.add_body(name=name, pos=[-0.6, 0.15 * (i - (n + 1) / 2), 0.05], mass=1.0, inertia=[B, B, B],
                               explicitinertial=True)
            r.ipos, r.iquat = [0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]  # the centre of mass on the hinge axis
            r.add_joint(name=name, type=mj.mjtJoint.mjJNT_HINGE, axis=[0, 0, 1], damping=[P[f"D_theta_{i}"]] + [0] * 2)
            r.add_geom(type=mj.mjtGeom.mjGEOM_CYLINDER, size=[0.04, 0.02, 0], contype=0, conaffinity=0,
                       rgba=[0.3, 0.3, 0.8, 1])
            r.add_geom(type=mj.mjtGeom.mjGEOM_BOX, size=[0.035, 0.004, 0.021], contype=0, conaffinity=0,
                       rgba=[0.9, 0.9, 0.9, 1])  # a marker: the rotor's angle is visible in the viewer
            a = spec.add_actuator(name=f"motor_{i}", target=name, trntype=mj.mjtTrn.mjTRN_JOINT)
            a.set_to_motor()
            a.gear[0], a.ctrllimited, a.forcelimited = 1.0, mj.mjtLimited.mjLIMITED_FALSE, mj.mjtLimited.mjLIMITED_FALSE
            if self.spring_kind == "tendon":
                t = spec.add_tendon(name=f"spring_{i}", stiffness=[P[f"K_{i}"]] + [0] * 2, springlength=[0, 0])
                t.wrap_joint(self.joints[i - 1], 1.0)
                t.wrap_joint(name, -1.0)
        if self.spring_kind == "tendon":
            self._check_linear()
        if table is not None:
            tip_body.add_geom(name="tip", type=mj.mjtGeom.mjGEOM_SPHERE, size=[tip_radius, 0, 0],
                              rgba=[0.8, 0.2, 0.2, 1])
            world.add_geom(name="table", type=mj.mjtGeom.mjGEOM_BOX, size=[0.3, 0.3, 0.01],
                           pos=[table_xy[0], table_xy[1], table - 0.01], rgba=[0.6, 0.5, 0.4, 1])
        spec.option.integrator = mj.mjtIntegrator.mjINT_RK4
        spec.option.timestep = self.period
        spec.option.gravity = [0.0, 0.0, -P["g0"]]
        return spec

    def _check_linear(self) -> None:
        """A tendon spring stands for tau_e = K (q - theta) only: checked on the generated flexibility torque."""
        n, rng = self.fns.module.LINKS, np.random.default_rng(0)
        K = np.array([self.params[f"K_{i}"] for i in range(1, n + 1)])
        for _ in range(3):
            x = rng.uniform(-0.5, 0.5, 4 * n)
            if not np.allclose(self.fns.flexibility_torque(x, p=self.pv), K * (x[:n] - x[n:2 * n]), rtol=1e-12,
                               atol=1e-9):
                raise _input_error(self.name, "spring='tendon' stands for a linear SAFT, tau_e = K (q - theta), "
                                              "which this model's flexibility torque is not; use spring='callback'")

    # -- the spring

    # -- state and stepping

    def state(self) -> np.ndarray:
        """x = (q, theta, dq, dtheta) of the generated model from MuJoCo's qpos and qvel."""
        return np.concatenate([self.data.qpos[self.qpos_index], self.data.qvel[self.dof_index]])

    def set_state(self, x, time: float = 0.0) -> None:
        x = np.asarray(x, dtype=float)
        nx = len(self.fns.module.STATE)
        if x.shape != (nx,) or not np.all(np.isfinite(x)):
            raise self.fns.module.ModelInputError(f"{self.name}: x must be {nx} finite numbers in the order of "
                                                  f"STATE, got shape {x.shape}")
        self.mj.mj_resetData(self.model, self.data)
        self.data.qpos[self.qpos_index] = x[:nx // 2]
        self.data.qvel[self.dof_index] = x[nx // 2:]
        self.data.time = time
        self.mj.mj_forward(self.model, self.data)

    def step(self, u) -> None:
        """u on the motor actuators, held over one period (MuJoCo's RK4 step)."""
        self._alive()
        self.data.ctrl[:] = u
        self.mj.mj_step(self.model, self.data)
        self._spring_status()

    def _spring_status(self) -> None:
        if self.spring_kind == "callback" and (status := spring_library(self.mj).spring_status(self.model._address)):
            raise self.fns.module.EvaluationError(
                f"{self.name}: the generated flexibility_torque failed (status {status}) inside MuJoCo's step at t = "
                f"{self.data.time:.6g} s: a non-finite state or parameter")

    def forward(self) -> None:
        self._alive()
        self.mj.mj_forward(self.model, self.data)
        self._spring_status()

    def _alive(self) -> None:
        if self._closed:
            raise RuntimeError(f"{self.name}: this MuJoCo plant is closed (its spring is unregistered); make a new one")

    # -- contact and kinematics, after forward()

    def contact_torques(self) -> np.ndarray:
        """Joint torques of the constraints (contacts; no limits or equalities are left) on the link dofs."""
        return self.data.qfrc_constraint[self.link_dofs].copy()

    def contact_jt_f(self) -> np.ndarray:
        """sum over contacts of J_p^T f: each contact's force (mj_contactForce, to world axes) mapped by the
        translational Jacobian (mj_jac) of the arm body at the contact point, link dofs."""
        mj, m, d = self.mj, self.model, self.data
        out = np.zeros(len(self.link_dofs))
        f6, jacp = np.zeros(6), np.zeros((3, m.nv))
        for k in range(d.ncon):
            c = d.contact[k]
            mj.mj_contactForce(m, d, k, f6)
            f = c.frame.reshape(3, 3).T @ f6[:3]  # contact frame rows -> world; the force on geom2
            for geom, sign in ((c.geom2, 1.0), (c.geom1, -1.0)):
                body = m.geom_bodyid[geom]
                if body:
                    mj.mj_jac(m, d, jacp, None, c.pos, body)
                    out += sign * (jacp[:, self.link_dofs].T @ f)
        return out

    def tip_position(self) -> np.ndarray:
        return self.data.site_xpos[self.tip_site].copy()

    def body_masses(self) -> np.ndarray:
        """The mass of each link's MuJoCo body (fixed bodies fused into it by MuJoCo), in joint order."""
        mj, m = self.mj, self.model
        return np.array([m.body_mass[m.jnt_bodyid[mj.mj_name2id(m, mj.mjtObj.mjOBJ_JOINT, j)]] for j in self.joints])

    # -- files and lifetime

    def xml(self) -> str:
        """The scene as MJCF (MuJoCo's writer, 6 significant digits: for the viewer, `python -m mujoco.viewer
        --mjcf=FILE`; the spring is the callback's, so the file's rotors are unsprung unless spring='tendon')."""
        return self.spec.to_xml()

    def save(self, path) -> Path:
        path = Path(path)
        path.write_text(self.xml())
        return path

    def close(self) -> None:
        """Unregister the spring; the callback found before the first plant is back once the last closes."""
        if not self._closed:
            self._closed = True
            if self.spring_kind == "callback":
                _unregister(self.mj, self)

    def __enter__(self) -> "MujocoPlant":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # noqa: BLE001 - interpreter shutdown
            pass


# ------------------------------------------------------------------------------------------ the closed loop


def simulate_mujoco(plant: MujocoPlant, t_final: float, x0, controller=None, *, residual: float | None = None,
                    contact: bool = False) -> SimulationResult:
    """Run `controller` (u = controller(t, x), None: zero torque) on the MuJoCo plant from x0, sampled at the
    plant's period (zero-order hold), as simulate(mode='sampled') does for our own model: inputs[k] is held over
    [t_k, t_k+1). residual: K_I [1/s] of the discrete momentum residual (8.9-8.10) of MuJoCo's state, in
    signals['residual']; contact: MuJoCo's joint torques of the contact at each sample, signals['tau_contact']
    (qfrc_constraint) and signals['tau_contact_jtf'] (J^T f), and signals['tip'] (tip position)."""
    fns, mod = plant.fns, plant.fns.module
    h = plant.period
    n = round(t_final / h)
    if n < 1 or abs(n * h - t_final) > 1e-9 * t_final:
        raise mod.ModelInputError(f"{plant.name}: t_final = {t_final!r} must be a whole number (>= 1) of periods "
                                  f"({h:g} s)")
    times = np.arange(n + 1) * h
    nx, nu, links = len(mod.STATE), len(mod.INPUT), mod.LINKS
    X, U = np.zeros((n + 1, nx)), np.zeros((n + 1, nu))
    plant.set_state(x0)
    if hasattr(controller, "reset"):
        controller.reset(0.0, np.asarray(x0, dtype=float))
    res = None if residual is None else MomentumResidual(fns, residual, h, p=plant.pv)
    R, TC, TJ, TIP = np.zeros((n + 1, links)), np.zeros((n + 1, links)), np.zeros((n + 1, links)), np.zeros((n + 1, 3))
    t0 = time.perf_counter()
    for k in range(n + 1):
        x = plant.state()
        X[k] = x
        u = np.zeros(nu) if controller is None else np.asarray(controller(times[k], x), dtype=float)
        U[k] = u
        if res is not None:
            if k == 0:
                res.reset(x)
            R[k] = res.update(x, u)
        if contact:
            plant.forward()  # the data of x_k (mj_step leaves its last RK4 stage's)
            TC[k], TJ[k], TIP[k] = plant.contact_torques(), plant.contact_jt_f(), plant.tip_position()
        if k < n:
            plant.step(u)
    wall = time.perf_counter() - t0
    Y = fns.batch("outputs", X, p=plant.pv, threads=1)
    info = {"mode": "mujoco", "backend": fns.backend, "model": plant.name, "control_period_s": h,
            "spring": plant.spring_kind, "wall_time_s": wall}
    out = SimulationResult(plant.name, times, X, U, Y, None, mod.STATE, mod.INPUT, mod.OUTPUT, (), info)
    if res is not None:
        out.signals["residual"] = R
    if contact:
        out.signals.update(tau_contact=TC, tau_contact_jtf=TJ, tip=TIP)
    return out
