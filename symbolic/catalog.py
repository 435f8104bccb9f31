"""The built-in models by name: the 1-dof actuators of symbolic.models, the planar arms of symbolic.spatial.planar,
then the URDF arms of symbolic.spatial.catalog. It sits above both packages: spatial builds on models, and models
knows nothing of spatial."""

from __future__ import annotations

import difflib
from typing import Callable

from .models import ACTUATORS, Model, ModelDefinitionError
from .spatial.catalog import panda_saft, ur5_saft
from .spatial.planar import arm2_elastic, arm2_vsa2, arm3_elastic

#: Built-in models by name, in catalog order.
BUILTIN: dict[str, Callable[[], Model]] = {
    **ACTUATORS,
    "arm2_elastic": arm2_elastic,
    "arm3_elastic": arm3_elastic,
    "arm2_vsa2": arm2_vsa2,
    "panda_saft": panda_saft,
    "ur5_saft": ur5_saft,
}


class UnknownModel(ModelDefinitionError, KeyError):
    """A model name that is not in the catalog (or not in a generated package)."""

    __str__ = Exception.__str__  # the message, not KeyError's repr of it


def did_you_mean(name: str, names) -> str:
    """' (did you mean X?)' for the closest of names (difflib), else ''."""
    close = difflib.get_close_matches(name, list(names), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def get(name: str) -> Model:
    try:
        factory = BUILTIN[name]
    except KeyError:
        raise UnknownModel(f"unknown model {name!r}{did_you_mean(name, BUILTIN)}; built-in models: "
                           f"{', '.join(BUILTIN)}") from None
    return factory()


__all__ = ["BUILTIN", "UnknownModel", "did_you_mean", "get"]
