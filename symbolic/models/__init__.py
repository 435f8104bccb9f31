"""The public constructors of 1-dof models (saft, antagonistic, serial), the built-in 1-dof actuators, and the Arm
class. Arms are built from chains in symbolic.spatial: planar ones by symbolic.spatial.planar.arm, URDF ones by
symbolic.spatial.model.urdf_arm; the catalog of all built-in models is symbolic.catalog. This package imports
nothing of symbolic.spatial (which builds on it)."""

from __future__ import annotations

from typing import Callable

from .antagonistic import antagonistic, avsa_cubic, vsa2
from .arms import Arm, rigid_joint
from .base import PHI, TAU, TAU_EXT, THETA_C, Model, ModelDefinitionError, Parameter
from .saft import saft, saft_cubic, saft_elastic
from .serial import awas, serial


#: The built-in 1-dof actuators by name (the joints an arm's actuation entries name), in catalog order. The
#: whole catalog, arms and URDF arms included, is symbolic.catalog.BUILTIN.
ACTUATORS: dict[str, Callable[[], Model]] = {
    "saft_elastic": saft_elastic,
    "saft_cubic": saft_cubic,
    "avsa_cubic": avsa_cubic,
    "vsa2": vsa2,
    "awas": awas,
}


__all__ = [
    "ACTUATORS", "Arm", "PHI", "rigid_joint",
    "TAU", "TAU_EXT", "THETA_C", "Model", "ModelDefinitionError", "Parameter",
    "antagonistic", "awas", "avsa_cubic", "saft", "saft_cubic", "saft_elastic", "serial", "vsa2",
]
