"""Physical ranges of the parameters, read from their SI units: what the C prologue and the Python binding
refuse before evaluating (a negative mass or stiffness gives finite but meaningless results)."""

from __future__ import annotations

from ..models.base import ModelDefinitionError, Parameter

POSITIVE_UNITS = ("kg", "N/m")  # masses, linear springs; also every "N m/rad..." stiffness
NONNEGATIVE_UNITS = ("m", "kg m^2", "N m s/rad")  # lengths, inertias (a point mass has none about its COM), damping


def bound(unit: str) -> str | None:
    """'>' (must be > 0), '>=' (must be >= 0) or None (any finite value) for a parameter of this unit."""
    if unit in POSITIVE_UNITS or unit.startswith("N m/rad"):
        return ">"
    if unit in NONNEGATIVE_UNITS:
        return ">="
    return None


def bounds(model: str, params: tuple[Parameter, ...]) -> dict[str, str]:
    """name -> '>' or '>=' for the bounded parameters, in parameter order; the nominal values must obey them."""
    out = {p.name: b for p in params if (b := bound(p.unit))}
    for p in params:
        if p.name in out and not (p.value > 0.0 if out[p.name] == ">" else p.value >= 0.0):
            raise ModelDefinitionError(
                f"model {model!r}: parameter {p.name!r} [{p.unit}] = {p.value!r} must be {out[p.name]} 0 "
                "(a mass or stiffness is > 0; a length, inertia or damping >= 0); fix its nominal value"
            )
    return out
