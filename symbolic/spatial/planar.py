"""Planar arms: serial chains of links in the vertical x-z plane, each joint driven by a compliant actuator or rigid
(3.5, 3.12, 3.15), built as a chain (symbolic.spatial.urdf.Chain) like the URDF arms and derived the same way.

Link i has mass m_i, length l_i, centre-of-mass distance d_i from its joint and inertia I_i about its centre of
mass (model parameters). Joints about -y, so that with absolute angles a_k = q_1 + ... + q_k the centre of mass
of link k is sum_{j<k} l_j e(a_j) + d_k e(a_k), e(a) = (sin a, 0, -cos a): q = 0 hangs straight down, as for the
1-dof models. The gravity potential is zero at q = 0 for every arm (U_g = int_0^q g, as for the 1-dof models).
"""

from __future__ import annotations

import math
from typing import Mapping, Sequence

import numpy as np
import sympy as sp

from ..models.antagonistic import vsa2
from ..models.arms import Arm
from ..models.base import Model, ModelDefinitionError, Parameter
from ..models.saft import saft_elastic
from .model import chain_arm
from .recursion import Inertia
from .urdf import Body, Chain

LINK_FIELDS = {
    "m": ("kg", "link mass"),
    "l": ("m", "link length (joint to joint)"),
    "d": ("m", "distance of the centre of mass from the joint"),
    "I": ("kg m^2", "inertia about the centre of mass"),
}

PLANAR_AXIS = (0.0, -1.0, 0.0)  # joints about -y: positive q swings the links towards +x



def _link_value(arm: str, i: int, fields: Mapping, key: str) -> Parameter:
    unit, what = LINK_FIELDS[key]
    name = f"{key}_{i}"
    if key not in fields:
        raise ModelDefinitionError(
            f"arm {arm!r}: link {i} is missing {key!r} ({what} [{unit}]); give every link the fields "
            f"{', '.join(LINK_FIELDS)}, e.g. {{'m': 1.0, 'l': 0.5, 'd': 0.25, 'I': 0.02}}"
        )
    v = fields[key]
    p = v if isinstance(v, Parameter) else Parameter(name, float(v), unit, "U", what)
    p = Parameter(name, float(p.value), p.unit or unit, p.tag, p.note or what)
    if not math.isfinite(p.value):
        raise ModelDefinitionError(f"arm {arm!r}: link {i} field {key!r} = {p.value} is not finite")
    return p


def _check_link(arm: str, i: int, n: int, P: dict[str, Parameter]) -> None:
    """Each field >= 0; whether the links together have inertia about every joint is M(q)'s to say (a massless
    link, a point mass on a joint or coinciding joints are valid where M(q) stays positive definite)."""
    for key, what in (("m", "mass"), ("I", "inertia about the centre of mass"), ("d", "centre-of-mass distance"),
                      ("l", "length")):
        if P[key].value < 0:
            raise ModelDefinitionError(f"arm {arm!r}: link {i} field {key!r} ({what}) must be >= 0 "
                                       f"{LINK_FIELDS[key][0]}, got {P[key].value}")


def arm(
    name: str,
    *,
    links: Sequence[Mapping[str, Parameter | float]],
    joints: Sequence[Model],
    g0: Parameter | float | None = None,
    description: str = "",
    q_range: tuple[float, float] = (-1.5, 1.5),
) -> Arm:
    """An N-link planar arm; links[i] = {'m', 'l', 'd', 'I'} (Parameter or float, SI; floats are tagged U);
    joints[i]: the 1-dof actuator model driving joint i (saft, antagonistic, serial, or rigid_joint());
    g0: None for 9.81 m/s^2. q_range: the sampling box of each joint angle (tests, benchmarks). Frames: link_i
    at joint i, and tip at the end of the last link (pose_tip, jacobian_tip); tau_ext is one torque per joint."""
    n = len(links)
    if n < 1:
        raise ModelDefinitionError(f"arm {name!r}: needs at least one link, got none")
    if len(joints) != n:
        raise ModelDefinitionError(f"arm {name!r}: {n} links but {len(joints)} joints; give one actuator model "
                                   f"per joint (e.g. joints=[saft_elastic()] * {n})")
    params: list[Parameter] = []
    values = []
    for i, fields in enumerate(links, 1):
        if not isinstance(fields, Mapping):
            raise ModelDefinitionError(f"arm {name!r}: link {i} must be a mapping with fields "
                                       f"{', '.join(LINK_FIELDS)}, got {fields!r}")
        unknown = sorted(set(fields) - set(LINK_FIELDS))
        if unknown:
            raise ModelDefinitionError(f"arm {name!r}: link {i} has unknown fields {unknown}; the fields are "
                                       f"{', '.join(LINK_FIELDS)}")
        P = {k: _link_value(name, i, fields, k) for k in LINK_FIELDS}
        _check_link(name, i, n, P)
        params += P.values()
        values.append({k: P[k].value for k in LINK_FIELDS})
    if g0 is None:
        g0p = Parameter("g0", 9.81, "m/s^2", "T", "gravity acceleration; 0: gravity-free twin")
    else:
        g0p = g0 if isinstance(g0, Parameter) else Parameter("g0", float(g0), "m/s^2", "U", "gravity acceleration")
    params.append(Parameter("g0", g0p.value, "m/s^2", g0p.tag, g0p.note or "gravity acceleration; 0: gravity-free"))
    sym = {k: [sp.Symbol(f"{k}_{i}") for i in range(1, n + 1)] for k in LINK_FIELDS}
    inertia = [Inertia(sym["m"][i], sp.Matrix([0, 0, -sym["d"][i]]), sp.diag(0, sym["I"][i], 0)) for i in range(n)]
    return chain_arm(name, planar_chain(name, values, sym["l"]), inertia, params, joints, frames=("tip",),
                     contact_frame=None, description=description or f"{n}-link planar arm {name}", q_range=q_range)


def planar_chain(name: str, values: Sequence[Mapping[str, float]], lengths: Sequence[sp.Symbol]):
    """The planar arm as a chain: joint i about -y at the end of link i - 1 (origin (0, 0, -l_{i-1}), a symbol),
    link frames link_i at the joints, the frame tip at the end of the last link."""
    def shift(length) -> sp.Matrix:
        T = sp.eye(4)
        T[2, 3] = -length
        return T

    n = len(values)
    bodies = tuple(Body(f"joint_{i}", f"link_{i}", "revolute", sp.eye(4) if i == 1 else shift(lengths[i - 2]),
                        np.array(PLANAR_AXIS), v["m"], np.array([0.0, 0.0, -v["d"]]), np.diag([0.0, v["I"], 0.0]))
                   for i, v in enumerate(values, 1))
    frames = {"base": (0, sp.eye(4)), **{f"link_{i}": (i, sp.eye(4)) for i in range(1, n + 1)},
              "tip": (n, shift(lengths[-1]))}
    return Chain(name, "base", "tip", bodies, frames)


def _link(m: float, l_: float, d: float, inertia: float, what: str) -> dict[str, Parameter]:
    """Assumed link data [A]: the thesis simulates arms without printing their links."""
    return {
        "m": Parameter("m", m, "kg", "A", f"{what}: assumed, the thesis gives no multi-dof link data"),
        "l": Parameter("l", l_, "m", "A", f"{what}: assumed"),
        "d": Parameter("d", d, "m", "A", f"{what}: assumed, centre of mass at mid-length"),
        "I": Parameter("I", inertia, "kg m^2", "A", f"{what}: assumed, uniform rod m l^2 / 12"),
    }


def _rods(n: int, m: float = 0.1, l_: float = 0.5) -> list[dict[str, Parameter]]:
    """n uniform rods like the 1-dof SAFT link (0.1 kg, 0.5 m, M = m l^2 / 3 = 8.333e-3 kg m^2 about the joint)."""
    return [_link(m, l_, l_ / 2, m * l_**2 / 12, f"link {i}") for i in range(1, n + 1)]


def arm2_elastic() -> Arm:
    """2-link arm, elastic joints (tau_e = K phi) with the SAFT motor data of thesis 7.5."""
    return arm("arm2_elastic", links=_rods(2), joints=[saft_elastic()] * 2,
               g0=Parameter("g0", 9.81, "m/s^2", "T", "gravity acceleration; 0: gravity-free twin"),
               description="2-link planar arm with elastic joints (SAFT, tau_e = K phi), thesis 3.5-3.6")


def arm3_elastic() -> Arm:
    """3-link arm, elastic joints (tau_e = K phi) with the SAFT motor data of thesis 7.5."""
    return arm("arm3_elastic", links=_rods(3), joints=[saft_elastic()] * 3,
               g0=Parameter("g0", 9.81, "m/s^2", "T", "gravity acceleration; 0: gravity-free twin"),
               description="3-link planar arm with elastic joints (SAFT, tau_e = K phi), thesis 3.5-3.6")


def arm2_vsa2() -> Arm:
    """2-link arm, each joint a VSA-II (thesis 4.1) with its link data replaced by the arm's."""
    # light links: the twin needs tau_e + g within what the four-bars carry at the nominal pre-load
    links = [_link(m, 0.2, 0.1, m * 0.2**2 / 12, f"link {i}") for i, m in ((1, 0.1), (2, 0.05))]
    return arm("arm2_vsa2", links=links, joints=[vsa2()] * 2,
               g0=Parameter("g0", 9.81, "m/s^2", "T", "gravity acceleration; 0: gravity-free twin"),
               description="2-link planar arm with VSA-II joints (antagonistic), thesis 3.12 and 4.6")


def elastic_arm(n: int, name: str | None = None) -> Arm:
    """n-link elastic arm of uniform rods (benchmarks: N = 1..6)."""
    return arm(name or f"arm{n}_elastic", links=_rods(n), joints=[saft_elastic()] * n,
               description=f"{n}-link planar arm with elastic joints (SAFT, tau_e = K phi)")
