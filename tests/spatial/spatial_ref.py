"""Pinocchio references for the spatial arms: the same URDF cut to the same chain, built by Pinocchio itself."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from symbolic.spatial.catalog import URDF_DIR as URDF  # the package data the built-ins use

ROBOTS = {  # generated model -> (URDF file, base, tip, frames)
    "panda_saft": ("panda.urdf", "panda_link0", "panda_hand_tcp", ("panda_link4", "panda_hand_tcp")),
    "ur5_saft": ("ur5.urdf", "base_link", "tool0", ("tool0",)),
}


def chain_urdf(path: Path, base: str, tip: str) -> str:
    """The URDF text with only the links and joints on the path base -> tip (what the generator keeps)."""
    root = ET.parse(path).getroot()
    parent = {j.find("child").get("link"): j for j in root.findall("joint")}
    links, joints, at = {base}, set(), tip
    while at != base:
        j = parent[at]
        joints.add(j.get("name"))
        links.add(at)
        at = j.find("parent").get("link")
    for el in list(root):
        if (el.tag == "link" and el.get("name") not in links) or (el.tag == "joint" and el.get("name") not in joints):
            root.remove(el)
    return ET.tostring(root, encoding="unicode")


def pin_model(name: str):
    pin = pytest.importorskip("pinocchio")
    fname, base, tip, _ = ROBOTS[name]
    return pin.buildModelFromXML(chain_urdf(URDF / fname, base, tip))


def states(f, n: int, seed: int) -> np.ndarray:
    """Random states: joint angles over +-pi, rates +-3 rad/s, the motor side from the model's own sampler."""
    rng = np.random.default_rng(seed)
    x = f.module.sample_states(n, seed=seed)
    N = f.module.LINKS
    half = x.shape[1] // 2
    x[:, :N] = rng.uniform(-np.pi, np.pi, (n, N))
    x[:, half:half + N] = rng.uniform(-3, 3, (n, N))
    return x


def rel(a, b) -> float:
    """Largest difference relative to the largest reference entry."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


def flat(out) -> np.ndarray:
    """A generated function's result as one flat array (the array parts of a tuple result, in order)."""
    if isinstance(out, tuple):
        return np.concatenate([np.ravel(o) for o in out if isinstance(o, np.ndarray)])
    return np.ravel(out)
