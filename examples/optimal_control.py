"""Optimal control with the generated CasADi functions: a VSA-II rest-to-rest move with a stiffness profile.

Problem (direct multiple shooting, N intervals of length h = T / N, torques held over each interval):

    min  h sum_k [ w_tau |u_k|^2 + w_sigma (sigma(x_k) - sigma_d(t_k))^2 ] + w_sigma (sigma(x_N) - sigma_d(T))^2
    s.t. x_{k+1} = rk4(... rk4(x_k, u_k, (h / (C S), S)) ...)   C chained calls of the generated RK4,
                                                              S substeps each
         x_0 = rest at q = 0, pre-loaded to sigma_d(0);  x_N = rest at q = q_final (all rates zero)
         at the end of every chained call: range_margin >= margin (the four-bar stops, 4.1),
         phi1 > 0 > phi2 (the pre-load side), sigma <= sigma_max;  |u_k| <= u_max

The path constraints hold inside the intervals too, after each of the C chained calls: with constraints at
the nodes only, the optimizer finds motor swings between nodes that reach the four-bar stops, where sigma
and the RK4 error blow up.

sigma_d(t) = sigma_0 - (sigma_0 - sigma_mid) sin^2(pi t / T): stiff at rest, soft while moving, the
"stiff when slow, soft when fast" idea of (6.16) written as a function of time. Everything model-specific
comes from generated/vsa2 (rk4, stiffness, range_margin, PARAMS); ipopt ships with the casadi wheel.

Most of the torque holds the pre-load: the torque-only optimum (the baseline) drops the stiffness to near
its minimum k (R/L - 1)^2. Neither optimum moves the link on a smooth path: nothing in the cost asks for
one, and both use the elastic oscillation of the link.

The optimal torques are then replayed in the simulator (runtime.simulate, continuous mode: an adaptive
DOP853 integrator, independent of the RK4 used by the optimizer) with a zero-order hold.

    .venv/bin/python examples/optimal_control.py [N] [--plot FILE.png]
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np
from scipy.optimize import brentq

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import generated  # noqa: E402
from generated.vsa2 import casadi_functions  # noqa: E402
from runtime import simulate  # noqa: E402

MODEL = "vsa2"


@dataclass
class Problem:
    """Data of the rest-to-rest problem; SI units (rad, s, N m, N m/rad)."""

    N: int = 40
    T: float = 2.0  # [s] fixed final time
    q_final: float = math.pi / 4  # [rad]
    sigma_0: float = 3.5  # [N m/rad] stiffness at rest (both ends)
    sigma_mid: float = 2.0  # [N m/rad] stiffness at mid-motion
    w_tau: float = 1.0  # [1/(N m)^2 s] torque weight
    w_sigma: float = 1.0  # [1/(N m/rad)^2 s] stiffness-deviation weight
    checkpoints: int = 4  # chained rk4 calls per interval, with the path constraints after each
    substeps: int = 4  # RK4 steps per call (the generated rk4 allows 1..16)
    u_max: float = 2.0  # [N m] torque bound
    sigma_max: float = 8.0  # [N m/rad] stiffness bound: keeps the motor-spring modes slow for the RK4 step
    margin: float = 0.1  # [rad] distance kept from the four-bar stops

    def __post_init__(self) -> None:
        if not (isinstance(self.N, int) and self.N >= 2):
            raise ValueError(f"N must be an integer >= 2 (number of shooting intervals), got {self.N!r}")
        if not (isinstance(self.checkpoints, int) and self.checkpoints >= 1):
            raise ValueError(f"checkpoints must be an integer >= 1, got {self.checkpoints!r}")
        if not (1 <= self.substeps <= 16):
            raise ValueError(f"substeps must be in 1..16 (the generated rk4 unrolls 16), got {self.substeps!r}")
        if not (self.T > 0 and self.u_max > 0 and min(self.w_tau, self.w_sigma) >= 0):
            raise ValueError("T and u_max must be > 0, the weights >= 0")

    @property
    def h(self) -> float:
        return self.T / self.N

    def sigma_d(self, t):
        return self.sigma_0 - (self.sigma_0 - self.sigma_mid) * np.sin(np.pi * np.asarray(t) / self.T) ** 2


@dataclass
class Solution:
    problem: Problem
    success: bool
    status: str
    time: np.ndarray  # (N + 1,) shooting nodes
    states: np.ndarray  # (N + 1, 6) optimizer's states at the nodes
    inputs: np.ndarray  # (N, 2) torque held over [t_k, t_k+1)
    stiffness: np.ndarray  # (N + 1,) sigma(x_k)
    cost: float
    info: dict = field(default_factory=dict)

    def stiffness_deviation(self) -> float:
        """RMS of sigma(x_k) - sigma_d(t_k) over the nodes [N m/rad]."""
        return rms(self.stiffness - self.problem.sigma_d(self.time))


def rms(a) -> float:
    return float(np.sqrt(np.mean(np.square(a))))


def rest_state(f, q: float, sigma: float) -> np.ndarray:
    """Symmetric pre-load phi1 = -phi2 = pre at link angle q with device stiffness sigma, at rest."""
    lo, hi = 1e-3, 2 * math.asin(1 / f.module.PARAMS["R_over_L"]) - 1e-3  # inside the stop phi_max (4.1)

    def x_of(pre):
        return np.array([q, q - pre, q + pre, 0.0, 0.0, 0.0])

    s_lo, s_hi = f.stiffness(x_of(lo)), f.stiffness(x_of(hi))
    if not s_lo < sigma < s_hi:
        raise ValueError(f"{MODEL}: stiffness {sigma} N m/rad is outside the reachable range ({s_lo:.4g}, {s_hi:.4g})")
    return x_of(brentq(lambda pre: f.stiffness(x_of(pre)) - sigma, lo, hi, xtol=1e-14))


def initial_guess(prob: Problem, f) -> tuple[np.ndarray, np.ndarray]:
    """Constant pre-load moved along a linear q(t): every node has the stiffness sigma_0; static torques."""
    X = np.array([rest_state(f, 0.0, prob.sigma_0) for _ in range(prob.N + 1)])
    shift = np.linspace(0.0, prob.q_final, prob.N + 1)
    X[:, :3] += shift[:, None]
    X[:, 3:] = prob.q_final / prob.T
    X[0, 3:] = X[-1, 3:] = 0.0
    U = -f.batch("flexibility_torque", X[:-1])  # the torques that hold the motors: B theta_i'' = tau_i + tau_e,i
    return X, U


def solve(prob: Problem, x_guess=None, u_guess=None, print_level: int = 0) -> Solution:
    """Solve the multiple-shooting NLP with ipopt; see the module docstring."""
    f = generated.load(MODEL)  # numeric functions: boundary states and the guess
    fns = casadi_functions.build()  # named casadi.Function: rk4(x, u, step, tau_ext, p), stiffness(x, p), ...
    rk4, stiffness, margin = fns["rk4"], fns["stiffness"], fns["range_margin"]
    p = ca.DM(f.param_vector())  # nominal PARAMS in their order
    step = ca.DM([prob.h / (prob.checkpoints * prob.substeps), prob.substeps])
    x_start = rest_state(f, 0.0, float(prob.sigma_d(0.0)))
    if x_guess is None or u_guess is None:
        x_guess, u_guess = initial_guess(prob, f)
    if x_guess.shape != (prob.N + 1, 6) or u_guess.shape != (prob.N, 2):
        raise ValueError(f"guess shapes must be ({prob.N + 1}, 6) and ({prob.N}, 2), got "
                         f"{x_guess.shape} and {u_guess.shape}")

    opti = ca.Opti()
    X = opti.variable(6, prob.N + 1)
    U = opti.variable(2, prob.N)
    times = np.linspace(0.0, prob.T, prob.N + 1)
    sig_d = prob.sigma_d(times)
    cost = 0
    for k in range(prob.N):
        x = X[:, k]
        for _ in range(prob.checkpoints):
            x, _ = rk4(x, U[:, k], step, 0.0, p)  # second output: step checks, valid by construction
            opti.subject_to(margin(x, p) >= prob.margin)
            opti.subject_to(stiffness(x, p) <= prob.sigma_max)
            # each pair stays on its side of zero deflection, phi1 > 0 > phi2, as pre-loaded (A regular, 6.9)
            opti.subject_to(x[0] - x[1] >= prob.margin)
            opti.subject_to(x[2] - x[0] >= prob.margin)
        opti.subject_to(X[:, k + 1] == x)
        opti.subject_to(opti.bounded(-prob.u_max, U[:, k], prob.u_max))
        cost += prob.h * (prob.w_tau * ca.sumsqr(U[:, k]) + prob.w_sigma * (stiffness(X[:, k], p) - sig_d[k]) ** 2)
    cost += prob.w_sigma * (stiffness(X[:, -1], p) - sig_d[-1]) ** 2
    opti.subject_to(X[:, 0] == x_start)
    opti.subject_to(X[0, -1] == prob.q_final)
    opti.subject_to(X[3:, -1] == 0)  # rest: link and motor rates zero
    opti.minimize(cost)
    opti.set_initial(X, x_guess.T)
    opti.set_initial(U, u_guess.T)
    # NaN at trial points outside the four-bar range (inside an RK4 interval) make ipopt backtrack: expected
    opti.solver("ipopt", {"print_time": False, "show_eval_warnings": False, "expand": True},
                {"print_level": print_level, "sb": "yes", "tol": 1e-10,
                 "constr_viol_tol": 1e-10, "max_iter": 500})
    try:
        sol = opti.solve()
        values, success = sol.value, True
    except RuntimeError:  # not converged: keep the last iterate for diagnosis
        values, success = opti.debug.value, False
    stats = opti.stats()
    Xs, Us = np.asarray(values(X)).T, np.atleast_2d(np.asarray(values(U))).T.reshape(prob.N, 2)
    sig = np.array([float(stiffness(x, p)) for x in Xs])
    return Solution(prob, success and stats["success"], stats["return_status"], times, Xs, Us, sig,
                    float(values(cost)), {"iterations": stats["iter_count"], "x_start": x_start})


def replay(sol: Solution, rtol: float = 1e-10, atol: float = 1e-10):
    """The optimal torques, zero-order hold, on runtime.simulate (continuous, DOP853); result at the nodes."""
    prob, U = sol.problem, sol.inputs

    def zoh(t, x):
        return U[min(int(t / prob.h), prob.N - 1)]

    # max_step = h / 4: the integrator never steps over a torque jump without sampling the interval
    return simulate(MODEL, timepts=sol.time, x0=sol.states[0], controller=zoh, rtol=rtol, atol=atol,
                    max_step=prob.h / 4)


def rk4_replay(sol: Solution, refine: int = 1) -> np.ndarray:
    """The optimal torques on the generated C rk4 in a loop, `refine` times the optimizer's number of RK4
    steps per interval: the states at the nodes."""
    f = generated.load(MODEL)
    prob = sol.problem
    step = [prob.h / (prob.checkpoints * prob.substeps * refine), prob.substeps]
    X = [sol.states[0]]
    for u in sol.inputs:
        x = X[-1]
        for _ in range(refine * prob.checkpoints):
            x = f.rk4(x, u, step)
        X.append(x)
    return np.array(X)


def run(N: int = 40, print_level: int = 0) -> dict:
    """Solve at size N, the torque-only baseline, and the replay; a dict of the figures of merit."""
    prob = Problem(N=N)
    sol = solve(prob, print_level=print_level)
    base = solve(Problem(N=N, w_sigma=0.0), print_level=print_level)  # torques only: stiffness left free
    f = generated.load(MODEL)
    x_guess, _ = initial_guess(prob, f)
    guess_dev = rms(f.batch("stiffness", x_guess) - prob.sigma_d(sol.time))
    rep = replay(sol)
    target = np.array([prob.q_final, 0.0, 0.0, 0.0])
    final = rep.states[-1][[0, 3, 4, 5]]
    return {
        "N": N, "success": sol.success, "status": sol.status, "iterations": sol.info["iterations"],
        "solution": sol, "baseline": base, "replay": rep,
        "stiffness_rms": sol.stiffness_deviation(),
        "baseline_stiffness_rms": base.stiffness_deviation(),  # torque-optimal move
        "guess_stiffness_rms": guess_dev,  # constant-stiffness move (the initial guess)
        "replay_max_state_error": float(np.abs(rep.states - sol.states).max()),
        "replay_final_error": float(np.abs(final - target).max()),
        # discretization error of the optimizer's RK4, by step doubling on the optimal inputs
        "rk4_step_doubling": float(np.abs(rk4_replay(sol, 2) - sol.states).max()),
    }


def plot(r: dict, path: str | Path) -> Path:
    """q, sigma against sigma_d and the torques of the optimum, the torque-only baseline and the replay."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sol, base, rep = r["solution"], r["baseline"], r["replay"]
    fig, ax = plt.subplots(1, 3, figsize=(13, 3.2))
    ax[0].plot(sol.time, sol.states[:, 0], "o-", label="optimal")
    ax[0].plot(rep.time, rep.states[:, 0], "--", label="replay (DOP853)")
    ax[0].plot(base.time, base.states[:, 0], ":", label="torque-only")
    ax[0].set(xlabel="t [s]", ylabel="q [rad]")
    ax[1].plot(sol.time, sol.stiffness, "o-", label="optimal")
    ax[1].plot(base.time, base.stiffness, ":", label="torque-only")
    ax[1].plot(sol.time, sol.problem.sigma_d(sol.time), "k--", label="sigma_d")
    ax[1].set(xlabel="t [s]", ylabel="sigma [N m/rad]")
    for j, name in enumerate(("tau1", "tau2")):
        ax[2].step(sol.time[:-1], sol.inputs[:, j], where="post", label=name)
    ax[2].set(xlabel="t [s]", ylabel="[N m]")
    for a in ax:
        a.grid(True)
        a.legend()
    fig.suptitle(f"vsa2 rest-to-rest, N = {r['N']}")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def main(argv: list[str]) -> int:
    args = argv[1:]
    out = None
    if "--plot" in args:
        i = args.index("--plot")
        if i + 1 >= len(args):
            raise SystemExit("optimal_control.py: --plot needs a file name")
        out = args[i + 1]
        del args[i:i + 2]
    try:
        N = int(args[0]) if args else 40
    except ValueError:
        raise SystemExit(f"optimal_control.py: N must be an integer, got {args[0]!r}") from None
    r = run(N)
    sol = r["solution"]
    print(f"vsa2 rest-to-rest 0 -> {sol.problem.q_final:.4f} rad in {sol.problem.T} s, N = {N}: "
          f"ipopt {r['status']} in {r['iterations']} iterations, cost {sol.cost:.6g}")
    print(f"  stiffness deviation (RMS): optimal {r['stiffness_rms']:.4f}, "
          f"torque-only {r['baseline_stiffness_rms']:.4f}, "
          f"constant pre-load guess {r['guess_stiffness_rms']:.4f} N m/rad")
    print(f"  max |u| {np.abs(sol.inputs).max():.4f} N m (torque-only: {np.abs(r['baseline'].inputs).max():.4f})")
    print(f"  replay (DOP853, ZOH): max state error vs optimizer {r['replay_max_state_error']:.2e}, "
          f"final error vs target {r['replay_final_error']:.2e}; RK4 step doubling {r['rk4_step_doubling']:.2e}")
    if out:
        print(f"  plot: {plot(r, out)}")
    return 0 if r["success"] else 1


if __name__ == "__main__":
    raise SystemExit(main(sys.argv))
