"""Thin runtime over the generated models: simulation, controllers, references, sensors, collision
detection and stiffness estimation. The thesis scenarios, their CLI and the figure layer are in
runtime.scenarios, apart from this library.

Imports numpy, scipy, matplotlib (figures only) and the generated package; never sympy.
"""

from .controllers import (
    FeedbackLinearization, GravityCancellation, PDGravityCancellation, matched_state, poles_to_gains,
    state_from_coordinates, stiffness_range,
)
from .references import Constant, Logistic, Reference, ReferenceInputError, StiffWhenSlow, UserReference
from .sensors import Sensors
from .simulate import SimulationError, SimulationResult, simulate

__all__ = [
    "Constant", "FeedbackLinearization", "GravityCancellation", "Logistic", "PDGravityCancellation", "Reference",
    "ReferenceInputError", "Sensors", "SimulationError", "SimulationResult", "StiffWhenSlow", "UserReference",
    "matched_state", "poles_to_gains", "simulate", "state_from_coordinates", "stiffness_range",
]
