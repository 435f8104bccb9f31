"""Built-in spatial arms: the Franka Panda and the UR5 of example-robot-data, with elastic (SAFT) joints.

Joint data [A]: the thesis has no data for these robots. Stiffness of the order of harmonic-drive joints
(10^4 N m/rad on the four large joints, 5 10^3 on the wrist), motor inertias reflected through the gear of
the order of 0.5 / 0.2 kg m^2, light motor and link damping. Every function is generated, feedback linearization
included (q^[4] through the Newton-Euler rates and linear solves with M(q), symbolic.derive.arms); the C of each is
compact: the shared program emitted once (symbolic.backends.blocks).
"""

from __future__ import annotations

from pathlib import Path

from ..models.base import Parameter
from ..models.arms import Arm
from .model import urdf_arm

URDF_DIR = Path(__file__).resolve().parent / "data"  # package data: the URDFs and their licenses


def _saft(K: float, B: float) -> dict:
    def a(name, value, unit, note):
        return Parameter(name, value, unit, "A", note)

    return {"model": "saft_elastic", "params": {
        "K": a("K", K, "N m/rad", "joint stiffness, of the order of a harmonic drive"),
        "B": a("B", B, "kg m^2", "motor inertia reflected to the link side"),
        "D_theta": a("D_theta", 0.5, "N m s/rad", "motor damping"),
        "D_q": a("D_q", 0.05, "N m s/rad", "link friction"),
    }}


def panda_saft() -> Arm:
    """Franka Panda (7 revolute joints, panda_link0 -> panda_hand_tcp) with elastic joints."""
    act = {f"panda_joint{i}": _saft(1e4 if i <= 4 else 5e3, 0.5 if i <= 4 else 0.2) for i in range(1, 8)}
    return urdf_arm("panda_saft", URDF_DIR / "panda.urdf", "panda_link0", "panda_hand_tcp", act,
                    frames=("panda_link4", "panda_hand_tcp"), q_range=(-1.5, 1.5),
                    description="Franka Panda (example-robot-data URDF) with elastic joints (SAFT, tau_e = K phi)")


def ur5_saft() -> Arm:
    """Universal Robots UR5 (6 revolute joints, base_link -> tool0) with elastic joints."""
    act = {"*": _saft(1e4, 0.5)}
    return urdf_arm("ur5_saft", URDF_DIR / "ur5.urdf", "base_link", "tool0", act, frames=("tool0",),
                    description="UR5 (example-robot-data URDF) with elastic joints (SAFT, tau_e = K phi)")
