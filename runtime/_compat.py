"""Calls that differ between the supported numpy versions (numpy >= 1.26, the one ROS 2 Jazzy ships, and 2.x)."""

from __future__ import annotations

import numpy as np


def trapezoid(y, x) -> float:
    """The trapezoidal integral of y over x: np.trapezoid (numpy 2), np.trapz before it (removed in numpy 2.x)."""
    integrate = getattr(np, "trapezoid", None) or np.trapz
    return float(integrate(y, x))
