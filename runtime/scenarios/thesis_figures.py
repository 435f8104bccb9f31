"""Thesis figures that are maps of the models rather than runs: Fig. 6.1 (det A of the VSA-II over its
deflections) and Fig. 7.1 (the trigonometric equation (7.36) of the cubic antagonistic joint and its roots)."""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import generated

from ..simulate import with_unit


def _write_csv(path: Path, cols: dict) -> None:
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow([with_unit(c) if "[" not in c else c for c in cols])
        w.writerows(np.column_stack(list(cols.values())).tolist())


@dataclass
class DetAMap:
    """det A(x) of (6.9) on a grid of deflections theta_i - q (q = 0, at rest): det[i, j] at (d1[i], d2[j])."""

    model: str
    d1: np.ndarray
    d2: np.ndarray
    det: np.ndarray

    def metrics(self) -> dict:
        D1, D2 = np.meshgrid(self.d1, self.d2, indexing="ij")
        diag, off = np.isclose(D1, D2), np.abs(D1 - D2) >= 0.1
        return {"model": self.model, "grid": [len(self.d1), len(self.d2)],
                "deflection_range_rad": [float(self.d1.min()), float(self.d1.max())],
                "det_A_max_abs": float(np.abs(self.det).max()),
                "det_A_on_diagonal_max_abs": float(np.abs(self.det[diag]).max()),
                "det_A_off_diagonal_min_abs": float(np.abs(self.det[off]).min()),
                "det_A_sign_theta1_below_theta2": float(np.sign(self.det[D1 < D2 - 0.05]).mean())}

    def write(self, folder: Path, plots: bool, title: str) -> tuple[dict, list[Path]]:
        D1, D2 = np.meshgrid(self.d1, self.d2, indexing="ij")
        _write_csv(folder / "det_A.csv", {"theta1 - q [rad]": D1.ravel(), "theta2 - q [rad]": D2.ravel(),
                                          "det_A": self.det.ravel()})
        paths = []
        if plots:
            from .figures import plot_det_A

            paths = plot_det_A(self, folder, title)
        return self.metrics(), paths


def det_A_map(model: str = "vsa2", n: int = 97) -> DetAMap:
    """det A over theta_i - q in [-1, 1] rad, inside the four-bar stops |phi| < 1.2165 rad of the VSA-II (det A
    grows without bound towards them)."""
    f = generated.load(model)
    d = np.linspace(-1.0, 1.0, n)
    D1, D2 = np.meshgrid(d, d, indexing="ij")
    X = np.zeros((D1.size, 6))
    X[:, 1], X[:, 2] = D1.ravel(), D2.ravel()
    A = f.batch("decoupling_matrix", X).reshape(-1, 2, 2)
    return DetAMap(model, d, d, np.linalg.det(A).reshape(n, n))


def vsa2_det_A() -> DetAMap:
    """VSA-II: det A of (6.9) over the deflections theta1 - q and theta2 - q, zero only where theta1 = theta2
    (Fig. 6.1)."""
    return det_A_map("vsa2")


@dataclass
class TrigEquation:
    """(7.36) over alpha: lhs(alpha), the level a1/(K R), and the roots given by the emitted closed form."""

    K: float
    K_c: float
    sigma_t: float
    a1: float
    R: float
    alpha: np.ndarray
    lhs: np.ndarray
    level: float
    roots: np.ndarray  # the closed-form solution and its mirror (phi10 <-> phi20)
    x0_closed: np.ndarray
    x0_newton: np.ndarray

    def metrics(self) -> dict:
        phi10, phi20 = self.R * math.cos(self.roots[0]), self.R * math.sin(self.roots[0])
        return {"model": "avsa_cubic", "K_Nm_per_rad": self.K, "K_c_Nm_per_rad3": self.K_c,
                "sigma_t_Nm_per_rad": self.sigma_t, "a1_Nm": self.a1, "R_rad": self.R, "level": self.level,
                "alpha_roots_rad": [float(a) for a in self.roots], "phi10_rad": phi10, "phi20_rad": phi20,
                "closed_form_vs_newton_max": float(np.abs(self.x0_closed - self.x0_newton).max())}

    def write(self, folder: Path, plots: bool, title: str) -> tuple[dict, list[Path]]:
        _write_csv(folder / "trig_equation.csv", {"alpha [rad]": self.alpha, "lhs_7_36": self.lhs})
        paths = []
        if plots:
            from .figures import plot_trig_equation

            paths = plot_trig_equation(self, folder, title)
        return self.metrics(), paths


def trig_lhs(alpha, K: float, sigma_t: float) -> np.ndarray:
    """Left-hand side of (7.36): cos a + sin a + (sigma_t - 2K)/(3K) (cos^3 a + sin^3 a)."""
    c, s = np.cos(alpha), np.sin(alpha)
    return c + s + (sigma_t - 2 * K) / (3 * K) * (c**3 + s**3)


def trig_equation(sigma_t: float = 0.3, a1: float = 0.01, n: int = 721) -> TrigEquation:
    """Fig. 7.1 for the cubic antagonistic joint (K = 0.1 N m/rad, K_c = 0.5 N m/rad^3: the thesis' 100 N mm/rad
    and 500 N mm/rad^3), a1 = 10 N mm [T], sigma_t = 0.3 N m/rad [A: lost in the text; the middle of (2K, 4K)].
    The loaded joint is pre-loaded symmetrically (phi1 = -phi2, so sigma_t is its stiffness and its springs carry
    no net torque) at the q where gravity is a1; its gravity-free state comes from the emitted closed form and,
    for comparison, from Newton."""
    f = generated.load("avsa_cubic")
    P = f.module.PARAMS
    K, K_c = P["K"], P["K_c"]
    p0 = math.sqrt((sigma_t / 2 - K) / (3 * K_c))
    q = math.asin(a1 / (P["m"] * P["g0"] * P["d"]))
    x = np.array([q, q - p0, q + p0, 0.0, 0.0, 0.0])
    x0, _ = f.gravity_free_state_closed_form(x)
    x0_newton, _ = f.gravity_free_state(x, guess=x[1:3])
    phi10, phi20 = q - x0[1], q - x0[2]
    R = math.sqrt((sigma_t - 2 * K) / (3 * K_c))
    alpha = np.linspace(0.0, 2 * math.pi, n)
    root = math.atan2(phi20, phi10) % (2 * math.pi)
    mirror = math.atan2(phi10, phi20) % (2 * math.pi)
    return TrigEquation(K, K_c, sigma_t, a1, R, alpha, trig_lhs(alpha, K, sigma_t), a1 / (K * R),
                        np.array([root, mirror]), x0, x0_newton)


def avsa_cubic_trig_equation() -> TrigEquation:
    """Cubic antagonistic joint: the trigonometric equation (7.36) of the gravity-free state, K = 100 N mm/rad,
    K_c = 500 N mm/rad^3, a1 = 10 N mm, and its roots from the emitted closed form (Fig. 7.1)."""
    return trig_equation()
