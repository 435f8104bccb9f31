"""A serial chain from a URDF file (parsed by yourdfpy), cut from a base link to a tip link.

Links joined by fixed joints are lumped into the moving body that carries them (mass, centre of mass and
inertia tensor combined); their frames stay available as named frames. Links off the base-tip path are
dropped (a tree is cut to the chain). Every refusal names the link or joint and the fix.
"""

from __future__ import annotations

import io
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..models.base import ModelDefinitionError

MOVING = {"revolute": "revolute", "continuous": "revolute", "prismatic": "prismatic"}
EXACT_TOL = 1e-15  # rotation entries this close to 0 or +-1 are taken exact (cos(pi/2) = 6e-17 in rpy origins)


@dataclass(frozen=True)
class Body:
    """One moving body: the joint that moves it and its lumped inertia, all in the body (child link) frame."""

    joint: str  # URDF joint name
    link: str  # URDF child link name
    kind: str  # "revolute" | "prismatic"
    origin: np.ndarray  # 4x4, parent body frame -> joint frame (fixed joints before it folded in)
    axis: np.ndarray  # unit axis in the joint frame
    mass: float
    com: np.ndarray  # centre of mass in the body frame
    inertia: np.ndarray  # 3x3 about the centre of mass, body axes
    limits: tuple[float, float] | None = None  # URDF position limits (revolute, prismatic)


@dataclass(frozen=True)
class Chain:
    name: str  # the robot name in the URDF
    base: str
    tip: str
    bodies: tuple[Body, ...]
    # frame name (a link on the chain) -> (index of the moving body carrying it, 0 = base; 4x4 offset in it)
    frames: dict[str, tuple[int, np.ndarray]] = field(default_factory=dict)


def _exact(T: np.ndarray) -> np.ndarray:
    T = np.array(T, dtype=float)
    R = T[:3, :3]
    for target in (0.0, 1.0, -1.0):
        R[np.abs(R - target) < EXACT_TOL] = target
    return T


def _load(source, robot: str):
    try:
        import yourdfpy
    except ImportError as exc:  # pragma: no cover - a dependency of the package
        raise ModelDefinitionError("URDF arms need yourdfpy: pip install yourdfpy") from exc
    text = None
    if isinstance(source, Path) or (isinstance(source, str) and "<" not in source):
        path = Path(source)
        if not path.is_file():
            raise ModelDefinitionError(f"arm {robot!r}: URDF file {str(path)!r} does not exist; give the path of "
                                       f"a .urdf file or its XML text")
        text = path.read_text()
    else:
        text = str(source)
    try:
        return yourdfpy.URDF.load(io.BytesIO(text.encode()), build_scene_graph=False, load_meshes=False,
                                  load_collision_meshes=False)
    except Exception as exc:  # yourdfpy raises lxml and its own errors; keep the message
        raise ModelDefinitionError(f"arm {robot!r}: the URDF could not be parsed: {exc}") from exc


def _lump(parts: list[tuple[float, np.ndarray, np.ndarray]]) -> tuple[float, np.ndarray, np.ndarray]:
    """Mass, centre of mass and inertia about it of rigidly joined parts (m, c, I_c), all in one frame."""
    m = sum(p[0] for p in parts)
    if m <= 0:
        return 0.0, np.zeros(3), np.zeros((3, 3))
    c = sum(p[0] * p[1] for p in parts) / m
    inertia = np.zeros((3, 3))
    for mi, ci, Ii in parts:
        r = ci - c
        inertia += Ii + mi * (r @ r * np.eye(3) - np.outer(r, r))  # parallel axis theorem
    return m, c, inertia


def _inertial(robot: str, link) -> tuple[float, np.ndarray, np.ndarray]:
    inl = link.inertial
    if inl is None or inl.mass is None:
        raise ModelDefinitionError(
            f"arm {robot!r}: link {link.name!r} has no <inertial> (mass, origin, inertia); give it one in the "
            f"URDF (a massless link between joints: <mass value=\"0\"/> and a zero <inertia/>)")
    m = float(inl.mass)
    T = np.eye(4) if inl.origin is None else np.array(inl.origin, dtype=float)
    Ic = np.zeros((3, 3)) if inl.inertia is None else np.array(inl.inertia, dtype=float)
    if not (np.isfinite(m) and np.all(np.isfinite(T)) and np.all(np.isfinite(Ic))):
        raise ModelDefinitionError(f"arm {robot!r}: link {link.name!r} has a non-finite mass, origin or inertia")
    if m < 0:
        raise ModelDefinitionError(f"arm {robot!r}: link {link.name!r} has a negative mass {m} kg")
    R = T[:3, :3]
    Ic = R @ Ic @ R.T  # inertia about the centre of mass, link axes
    eig = np.linalg.eigvalsh((Ic + Ic.T) / 2)
    if eig[0] < -1e-12 * max(1.0, abs(eig[-1])) or not np.allclose(Ic, Ic.T, rtol=0, atol=1e-15):
        raise ModelDefinitionError(f"arm {robot!r}: link {link.name!r} has an inertia tensor that is not symmetric "
                                   f"positive semi-definite (eigenvalues {eig}); check ixx..izz in its URDF")
    return m, T[:3, 3].copy(), Ic


def load_chain(source, base: str, tip: str, robot: str | None = None) -> Chain:
    """The serial chain base -> tip of a URDF (a file path or the XML text); `robot` names it in messages."""
    name = robot or str(source)[:40]
    urdf = _load(source, name)
    robot = robot or urdf.robot.name
    links = {ln.name: ln for ln in urdf.robot.links}
    for what, ln in (("base", base), ("tip", tip)):
        if ln not in links:
            raise ModelDefinitionError(f"arm {robot!r}: the {what} link {ln!r} is not in the URDF; its links are "
                                       f"{', '.join(sorted(links))}")
    parent_joint = {j.child: j for j in urdf.robot.joints}
    path = []  # joints from tip back to base
    at = tip
    while at != base:
        j = parent_joint.get(at)
        if j is None:
            raise ModelDefinitionError(f"arm {robot!r}: the tip link {tip!r} cannot be reached from the base link "
                                       f"{base!r} (the chain from {tip!r} ends at {at!r}); choose a base that is an "
                                       f"ancestor of the tip")
        path.append(j)
        at = j.parent
    path.reverse()
    if not path:
        raise ModelDefinitionError(f"arm {robot!r}: base and tip are the same link {base!r}: the chain has no joint")

    bodies: list[Body] = []
    frames: dict[str, tuple[int, np.ndarray]] = {base: (0, np.eye(4))}
    pending = np.eye(4)  # parent body frame -> current link frame, across fixed joints
    # the inertia parts of the current moving body, in its frame
    parts: list[tuple[float, np.ndarray, np.ndarray]] = []
    current: dict | None = None

    def close():
        if current is None:
            return
        m, c, inertia = _lump(parts)
        if m <= 0:
            raise ModelDefinitionError(
                f"arm {robot!r}: link {current['link']!r}, moved by joint {current['joint']!r}, has zero mass "
                f"(with the links fixed to it): M(q) would be singular; give it a mass and inertia in the URDF")
        bodies.append(Body(current["joint"], current["link"], current["kind"], current["origin"], current["axis"],
                           m, c, inertia, current["limits"]))

    for j in path:
        T = _exact(np.eye(4) if j.origin is None else j.origin)
        kind = j.type
        if kind == "fixed":
            pending = pending @ T
            frames[j.child] = (len(bodies) + (current is not None), pending.copy())
            if current is not None:
                m, c, inertia = _inertial(robot, links[j.child])
                R, p = pending[:3, :3], pending[:3, 3]
                parts.append((m, R @ c + p, R @ inertia @ R.T))
            continue
        if kind not in MOVING:
            raise ModelDefinitionError(f"arm {robot!r}: joint {j.name!r} has type {kind!r}; supported: revolute, "
                                       f"continuous, prismatic, fixed (a floating or planar base is not a serial arm)")
        axis = np.array([1.0, 0.0, 0.0] if j.axis is None else j.axis, dtype=float)
        norm = float(np.linalg.norm(axis))
        if not norm > 0 or not np.isfinite(norm):
            raise ModelDefinitionError(f"arm {robot!r}: joint {j.name!r} has the axis {list(axis)}: give a non-zero "
                                       f"<axis xyz=...>")
        close()
        limits = None
        if j.limit is not None and j.type != "continuous" and j.limit.lower is not None and j.limit.upper is not None:
            limits = (float(j.limit.lower), float(j.limit.upper))
        current = {"joint": j.name, "link": j.child, "kind": MOVING[kind], "origin": pending @ T,
                   "axis": axis / norm, "limits": limits}
        pending = np.eye(4)
        parts = [_inertial(robot, links[j.child])]
        frames[j.child] = (len(bodies) + 1, np.eye(4))
    close()
    if not bodies:
        raise ModelDefinitionError(f"arm {robot!r}: the chain {base!r} -> {tip!r} has only fixed joints: nothing moves")
    return Chain(robot, base, tip, tuple(bodies), frames)
