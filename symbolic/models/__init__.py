"""The public constructors for user models and the built-in 1-dof actuators and analytic arms (the catalog of all
built-in models, URDF arms included, is symbolic.catalog)."""

from __future__ import annotations

from typing import Callable

from .antagonistic import antagonistic, avsa_cubic, vsa2
from .arms import Arm, arm, arm2_elastic, arm2_vsa2, arm3_elastic, elastic_arm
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
    "ACTUATORS", "Arm", "PHI", "arm", "arm2_elastic", "arm2_vsa2", "arm3_elastic", "elastic_arm",
    "TAU", "TAU_EXT", "THETA_C", "Model", "ModelDefinitionError", "Parameter",
    "antagonistic", "awas", "avsa_cubic", "saft", "saft_cubic", "saft_elastic", "serial", "vsa2",
]
