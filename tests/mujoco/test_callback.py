"""runtime.mujoco's passive callback: global in MuJoCo, so in a file of its own (no plant of another test open)."""

from __future__ import annotations

import ctypes

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")  # the test extra pins it: CI never skips

import generated  # noqa: E402
from runtime import mujoco as rm  # noqa: E402
from runtime.scenarios import arms  # noqa: E402


def test_callback_restored_and_chained():
    """A C callback installed before is called for other models while plants are open, and is back after close;
    a Python one is refused (it cannot be chained, and MuJoCo's compiler cannot run it)."""
    assert not rm._REGISTERED and mujoco.get_mjcb_passive() is None
    calls = []
    before = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_void_p)(lambda m, d: calls.append(1))
    other = mujoco.MjModel.from_xml_string("<mujoco><worldbody><body><joint/><geom size='.1'/></body>"
                                           "</worldbody></mujoco>")
    mujoco.set_mjcb_passive(before)
    try:
        f = generated.load("ur5_saft")
        with rm.MujocoPlant(f) as a, rm.MujocoPlant(f) as b:
            assert mujoco.get_mjcb_passive() is not before
            mujoco.mj_forward(other, mujoco.MjData(other))
            assert calls
            a.close()
            x0 = arms.static_equilibrium(f, np.full(6, 0.3))  # b keeps its spring after a closed
            b.set_state(x0)
            b.step(np.zeros(6))
            assert np.abs(b.state() - f.rk4(x0, np.zeros(6), [1e-3, 1.0])).max() < 1e-12
        assert mujoco.get_mjcb_passive() is before
        with pytest.raises(RuntimeError, match="closed"):
            a.step(np.zeros(6))
        mujoco.set_mjcb_passive(lambda m, d: None)
        with pytest.raises(RuntimeError, match="Python callable"):
            rm.MujocoPlant(f)
    finally:
        mujoco.set_mjcb_passive(None)
