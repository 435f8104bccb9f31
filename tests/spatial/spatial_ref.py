"""Pinocchio references for the spatial arms: Pinocchio's model of the WHOLE URDF (pin.buildModelFromUrdf), reduced
to the chain by pin.buildReducedModel with every other movable joint locked at its held value, never a model cut
by our own rules. Its world frame is the URDF's root link; the quantities are returned in our conventions (the
base link's frame, gravity along -z of the base, q as joint angles: a continuous joint's (cos, sin) pair is built
here)."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from symbolic.spatial.catalog import URDF_DIR as URDF  # the package data the built-ins use

ROBOTS = {  # generated model -> (URDF file, base, tip, frames)
    "panda_saft": ("panda.urdf", "panda_link0", "panda_hand_tcp", ("panda_link4", "panda_hand_tcp")),
    "ur5_saft": ("ur5.urdf", "base_link", "tool0", ("tool0",)),
}
MOVABLE = ("revolute", "continuous", "prismatic")


def path_joints(root: ET.Element, base: str, tip: str) -> list[str]:
    """The names of the joints on the path base -> tip (the definition of the chain, nothing lumped)."""
    parent = {j.find("child").get("link"): j for j in root.findall("joint")}
    out, at = [], tip
    while at != base:
        j = parent[at]
        out.append(j.get("name"))
        at = j.find("parent").get("link")
    return out[::-1]


def held_values(root: ET.Element, locked: dict) -> dict[str, float]:
    """Every movable joint's held value: locked, or its <mimic> source's times multiplier plus offset, or 0."""
    joints = {j.get("name"): j for j in root.findall("joint")}

    def value(name):
        m = joints[name].find("mimic")
        if m is None:
            return float(locked.get(name, 0.0))
        return float(m.get("multiplier", "1")) * value(m.get("joint")) + float(m.get("offset", "0"))

    return {n: value(n) for n, j in joints.items() if j.get("type") in MOVABLE}


class Reference:
    """Pinocchio's reduced model of a URDF for the chain base -> tip (locked: joint -> value, rad or m)."""

    def __init__(self, path: Path, base: str, tip: str, locked: dict | None = None, g0: float = 9.81):
        pin = pytest.importorskip("pinocchio")
        self.pin = pin
        root = ET.parse(path).getroot()
        chain = path_joints(root, base, tip)
        held = held_values(root, locked or {})
        full = pin.buildModelFromUrdf(str(path))
        q_ref = pin.neutral(full)
        lock = []
        for jid in range(1, full.njoints):
            name, jm = full.names[jid], full.joints[jid]
            if name in chain:
                continue
            lock.append(jid)
            v = held.get(name, 0.0)
            if jm.nq == 2:  # continuous: (cos, sin)
                q_ref[jm.idx_q:jm.idx_q + 2] = (np.cos(v), np.sin(v))
            else:
                q_ref[jm.idx_q] = v
        self.model = pin.buildReducedModel(full, lock, q_ref)
        names = [self.model.names[i] for i in range(1, self.model.njoints)]
        assert names == [n for n in chain if n in names], (names, chain)  # the chain's movable joints, in order
        self.n = self.model.nv
        data = self.model.createData()
        pin.framesForwardKinematics(self.model, data, pin.neutral(self.model))
        # the base is above every chain joint: its placement in the world does not depend on q
        Twb = data.oMf[self.model.getFrameId(base)]
        self.Rwb, self.pwb = Twb.rotation.copy(), Twb.translation.copy()
        self.model.gravity.linear = self.Rwb @ np.array([0.0, 0.0, -g0])  # -g0 along z of the base
        self.data = self.model.createData()

    def q(self, angles) -> np.ndarray:
        """Pinocchio's configuration of joint angles / positions (continuous joints as (cos, sin))."""
        out = []
        for jid in range(1, self.model.njoints):
            v = angles[self.model.joints[jid].idx_v]
            out += [np.cos(v), np.sin(v)] if self.model.joints[jid].nq == 2 else [v]
        return np.array(out)

    def _base(self, J):
        """A world-aligned 6 x N Jacobian in base axes."""
        R = self.Rwb.T
        return np.vstack([R @ J[:3], R @ J[3:]])

    def quantities(self, q, dq, ddq, frames) -> dict:
        pin, model, data = self.pin, self.model, self.data
        qp = self.q(q)
        out = {"M": pin.crba(model, data, qp).copy(), "h": pin.nonLinearEffects(model, data, qp, dq).copy(),
               "g": pin.computeGeneralizedGravity(model, data, qp).copy(),
               "tau": pin.rnea(model, data, qp, dq, ddq).copy()}
        out["M"] = np.triu(out["M"]) + np.triu(out["M"], 1).T  # crba fills the upper triangle
        pin.framesForwardKinematics(model, data, qp)
        for fr in frames:
            fid = model.getFrameId(fr)
            T = data.oMf[fid]
            R, p = self.Rwb.T @ T.rotation, self.Rwb.T @ (T.translation - self.pwb)
            out[f"pose {fr}"] = np.hstack([R, p[:, None]])
            out[f"J {fr}"] = self.jacobian(q, fr)
        return out

    def jacobian(self, q, frame: str) -> np.ndarray:
        """Geometric Jacobian of a frame, base axes (Pinocchio's LOCAL_WORLD_ALIGNED rotated to the base)."""
        pin = self.pin
        J = pin.computeFrameJacobian(self.model, self.data, self.q(q), self.model.getFrameId(frame),
                                     pin.LOCAL_WORLD_ALIGNED)
        return self._base(J)

    def aba(self, q, dq, tau) -> np.ndarray:
        return self.pin.aba(self.model, self.data, self.q(q), dq, tau).copy()

    def coriolis_matrix(self, q, dq) -> np.ndarray:
        return self.pin.computeCoriolisMatrix(self.model, self.data, self.q(q), dq).copy()


def reference(name: str) -> Reference:
    fname, base, tip, _ = ROBOTS[name]
    return Reference(URDF / fname, base, tip)


def states(f, n: int, seed: int) -> np.ndarray:
    """Random states: joint angles over +-pi, rates +-3 rad/s, the motor side from the model's own sampler."""
    rng = np.random.default_rng(seed)
    x = f.module.sample_states(n, seed=seed)
    N = f.module.LINKS
    half = x.shape[1] // 2
    x[:, :N] = rng.uniform(-np.pi, np.pi, (n, N))
    x[:, half:half + N] = rng.uniform(-3, 3, (n, N))
    return x


def rel(a, b) -> float:
    """Largest difference relative to the largest reference entry."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


def flat(out) -> np.ndarray:
    """A generated function's result as one flat array (the array parts of a tuple result, in order)."""
    if isinstance(out, tuple):
        return np.concatenate([np.ravel(o) for o in out if isinstance(o, np.ndarray)])
    return np.ravel(out)
