"""Model catalog: the built-in models and the public constructors for user models."""

from __future__ import annotations

from typing import Callable

from .antagonistic import antagonistic, avsa_cubic, vsa2
from .arms import Arm, arm, arm2_elastic, arm2_vsa2, arm3_elastic, elastic_arm
from .base import PHI, TAU, TAU_EXT, THETA_C, Model, ModelDefinitionError, Parameter
from .saft import saft, saft_cubic, saft_elastic
from .serial import awas, serial

def panda_saft() -> Model:
    """Franka Panda from its URDF with elastic joints (symbolic.spatial.catalog)."""
    from ..spatial.catalog import panda_saft as build

    return build()


def ur5_saft() -> Model:
    """UR5 from its URDF with elastic joints (symbolic.spatial.catalog)."""
    from ..spatial.catalog import ur5_saft as build

    return build()


#: Built-in models by name, in catalog order.
BUILTIN: dict[str, Callable[[], Model]] = {
    "saft_elastic": saft_elastic,
    "saft_cubic": saft_cubic,
    "avsa_cubic": avsa_cubic,
    "vsa2": vsa2,
    "awas": awas,
    "arm2_elastic": arm2_elastic,
    "arm3_elastic": arm3_elastic,
    "arm2_vsa2": arm2_vsa2,
    "panda_saft": panda_saft,
    "ur5_saft": ur5_saft,
}


class UnknownModel(ModelDefinitionError, KeyError):
    """A model name that is not in the catalog (or not in a generated package)."""

    __str__ = Exception.__str__  # the message, not KeyError's repr of it


def get(name: str) -> Model:
    try:
        return BUILTIN[name]()
    except KeyError:
        raise UnknownModel(f"unknown model {name!r}; built-in models: {', '.join(BUILTIN)}") from None


__all__ = [
    "Arm", "BUILTIN", "PHI", "arm", "arm2_elastic", "arm2_vsa2", "arm3_elastic", "elastic_arm",
    "TAU", "TAU_EXT", "THETA_C", "Model", "ModelDefinitionError", "Parameter", "UnknownModel",
    "antagonistic", "awas", "avsa_cubic", "get", "saft", "saft_cubic", "saft_elastic", "serial", "vsa2",
]
