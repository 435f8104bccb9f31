"""Recursive rigid-body algorithms of a serial chain in sympy, every per-body quantity an intermediate symbol.

Body i (1..N) has its frame at its joint (URDF child link frame); E_i is the rotation body i -> body i-1 and
p_i the position of its origin in body i-1. Quantities are in body coordinates (Featherstone's convention,
with 3-vectors): the recursive Newton-Euler algorithm gives inverse dynamics, nonlinear effects C dq + g and
g (base acceleration -g, the usual trick); the composite-rigid-body algorithm gives M(q) column by column;
forward kinematics and geometric Jacobians are in the base frame. Nothing is expanded: the op count grows
like N (RNEA) and N^2 (CRBA) as in the numeric algorithms.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import sympy as sp

from .program import Program
from .urdf import Chain


def num(x: float) -> sp.Expr:
    """A URDF constant: exact integers stay exact (so 1 - 1 cancels), others are doubles."""
    x = float(x)
    return sp.Integer(int(x)) if x == int(x) and abs(x) < 2**31 else sp.Float(x)


def const(a) -> sp.Matrix:
    """Chain data as a sympy matrix: URDF numbers (num), or sympy entries as they are (a planar arm's l_i)."""
    if isinstance(a, sp.MatrixBase):
        return sp.Matrix(a)
    a = np.atleast_2d(np.asarray(a, dtype=float))
    return sp.Matrix(a.shape[0], a.shape[1], [num(v) for v in a.ravel()])


def cross(a, b) -> sp.Matrix:
    return sp.Matrix([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def skew(a) -> sp.Matrix:
    return sp.Matrix([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])


@dataclass(frozen=True)
class Inertia:
    """A body's inertia symbols: mass, centre of mass (body frame), inertia about the centre of mass."""

    m: sp.Symbol
    c: sp.Matrix  # 3x1
    Ic: sp.Matrix  # 3x3 symmetric


class Recursions:
    def __init__(self, chain: Chain, q, dq, inertia: list[Inertia], g0: sp.Symbol, prog: Program):
        self.chain, self.q, self.dq, self.inertia, self.g0, self.P = chain, q, dq, inertia, g0, prog
        self.n = len(chain.bodies)
        P = prog
        self.axis = [const(b.axis).reshape(3, 1) for b in chain.bodies]
        self.E, self.p = [], []  # E_i, p_i per body (index 0 = body 1)
        for i, b in enumerate(chain.bodies):
            R0, p0 = const(b.origin[:3, :3]), const(b.origin[:3, 3]).reshape(3, 1)
            a = self.axis[i]
            if b.kind == "revolute":
                c, s = P.let(f"c{i + 1}", sp.cos(q[i])), P.let(f"s{i + 1}", sp.sin(q[i]))
                rot = c * sp.eye(3) + s * skew(a) + (1 - c) * (a * a.T)  # Rodrigues
                self.E.append(P.mat(f"E{i + 1}_", R0 * rot))
                self.p.append(p0)
            else:
                self.E.append(R0)
                self.p.append(P.vec(f"p{i + 1}_", p0 + R0 * a * q[i]))
            self.p[-1] = sp.Matrix(self.p[-1])
        # spatial inertia about the body origin: m, h = m c, I_o = I_c - m [c]x^2
        self.h = [P.vec(f"h{i + 1}_", b.m * b.c) for i, b in enumerate(inertia)]
        self.Io = [P.mat(f"Io{i + 1}_", b.Ic - b.m * skew(b.c) * skew(b.c)) for i, b in enumerate(inertia)]
        self._world = None

    # --- kinematics -------------------------------------------------------------------------------------
    def world(self):
        """Rotation W_i (body i -> base) and origin o_i (base frame) of every body, index 0 = the base."""
        if self._world is None:
            P = self.P
            W, o = [sp.eye(3)], [sp.zeros(3, 1)]
            for i in range(self.n):
                o.append(sp.Matrix(P.vec(f"o{i + 1}_", o[i] + W[i] * self.p[i])))
                W.append(P.mat(f"W{i + 1}_", W[i] * self.E[i]))
            self._world = W, o
        return self._world

    def frame_pose(self, name: str) -> tuple[sp.Matrix, sp.Matrix]:
        """(position 3x1, rotation 3x3) of a named frame in the base frame."""
        k, T = self.chain.frames[name]
        W, o = self.world()
        R_off, p_off = const(T[:3, :3]), const(T[:3, 3]).reshape(3, 1)
        return o[k] + W[k] * p_off, W[k] * R_off

    def frame_jacobian(self, name: str, pos: sp.Matrix) -> sp.Matrix:
        """Geometric Jacobian (6 x N: linear velocity of the frame origin, then angular velocity; base axes)."""
        k, _ = self.chain.frames[name]
        W, o = self.world()
        J = sp.zeros(6, self.n)
        for j in range(k):
            z = W[j + 1] * self.axis[j]  # the joint axis in the base frame
            if self.chain.bodies[j].kind == "revolute":
                J[:3, j] = cross(z, pos - o[j + 1])
                J[3:, j] = z
            else:
                J[:3, j] = z
        return J

    def com_height(self) -> sp.Expr:
        """sum m_i z_com,i: U_g = g0 times this (base z up, gravity -g0 e_z)."""
        W, o = self.world()
        return sp.Add(*[b.m * (o[i + 1] + W[i + 1] * b.c)[2] for i, b in enumerate(self.inertia)])

    # --- dynamics ---------------------------------------------------------------------------------------
    def rnea(self, dq, ddq, gravity: bool, tag: str) -> list[sp.Expr]:
        """tau = M(q) ddq + C(q, dq) dq + g(q) (with gravity) by Newton-Euler; zeros in dq, ddq are pruned. The
        program binds each expression once (Program.let), so passes with the same dq share their velocities and
        momenta, and a second call with the same arguments returns the same symbols."""
        P, n = self.P, self.n
        w, dw = sp.zeros(3, 1), sp.zeros(3, 1)
        acc = sp.Matrix([0, 0, self.g0]) if gravity else sp.zeros(3, 1)  # base acceleration -g
        forces = []
        for i in range(n):
            E, p, a = self.E[i], self.p[i], self.axis[i]
            Et = E.T
            w_new = sp.Matrix(P.vec(f"w{i + 1}{tag}_", Et * w + (a * dq[i] if self.chain.bodies[i].kind == "revolute"
                                                                   else sp.zeros(3, 1))))
            # the parent's origin acceleration carried to this origin, parent axes (bound: cheap rates)
            lin = sp.Matrix(P.vec(f"v{i + 1}{tag}_", acc + cross(dw, p) + cross(w, cross(w, p)))) \
                if any(e != 0 for e in (*acc, *dw, *w)) else sp.zeros(3, 1)
            if self.chain.bodies[i].kind == "revolute":
                acc_new = Et * lin
                dw_new = Et * dw + cross(w_new, a * dq[i]) + a * ddq[i]  # (E^T w) x a dq = w_i x a dq
            else:
                dw_new = Et * dw
                acc_new = Et * lin + 2 * cross(w_new, a * dq[i]) + a * ddq[i]
            w = w_new
            dw = sp.Matrix(P.vec(f"dw{i + 1}{tag}_", dw_new))
            acc = sp.Matrix(P.vec(f"a{i + 1}{tag}_", acc_new))
            m, h, Io = self.inertia[i].m, sp.Matrix(self.h[i]), self.Io[i]
            # net force and moment about the body origin: f = m a + dw x h + w x (w x h), n = I_o dw + w x I_o w
            # + h x a
            # w x h and I_o w bound: their rates are then cheap (linear in w)
            wh, Iw = sp.Matrix(P.vec(f"wh{i + 1}{tag}_", cross(w, h))), sp.Matrix(P.vec(f"Iw{i + 1}{tag}_", Io * w))
            f = m * acc + cross(dw, h) + cross(w, wh)
            nm = Io * dw + cross(w, Iw) + cross(h, acc)
            forces.append((sp.Matrix(P.vec(f"f{i + 1}{tag}_", f)), sp.Matrix(P.vec(f"n{i + 1}{tag}_", nm))))
        tau = [None] * n
        F, N = sp.zeros(3, 1), sp.zeros(3, 1)
        for i in reversed(range(n)):
            f, nm = forces[i]
            if i + 1 < n:  # the child's force and moment, in this body's frame
                E, p = self.E[i + 1], self.p[i + 1]
                RF = E * F
                f, nm = f + RF, nm + E * N + cross(p, RF)
            F, N = sp.Matrix(P.vec(f"F{i + 1}{tag}_", f)), sp.Matrix(P.vec(f"N{i + 1}{tag}_", nm))
            a = self.axis[i]
            tau[i] = P.let(f"tau{i + 1}{tag}", (a.T * (N if self.chain.bodies[i].kind == "revolute" else F))[0])
        return tau

    def crba(self) -> sp.Matrix:
        """M(q) by composite rigid bodies: composite (m, h, I_o) from the tip, then each column's force up."""
        P, n = self.P, self.n
        comp = [None] * n
        mc, hc, Ic = sp.S.Zero, sp.zeros(3, 1), sp.zeros(3, 3)
        for i in reversed(range(n)):
            body = self.inertia[i]
            m_i, h_i, Io_i = body.m, sp.Matrix(self.h[i]), self.Io[i]
            if i + 1 < n:  # child composite into this frame: h' = E h + m p, I' = E I E^T - [p][Eh] - [Eh][p] - m [p]^2
                E, p = self.E[i + 1], self.p[i + 1]
                Eh = sp.Matrix(P.vec(f"Eh{i + 2}_", E * hc))
                sp_, sh = skew(p), skew(Eh)
                m_i = m_i + mc
                h_i = h_i + Eh + mc * p
                Io_i = Io_i + E * Ic * E.T - sp_ * sh - sh * sp_ - mc * sp_ * sp_
            mc = P.let(f"mc{i + 1}", m_i)
            hc = sp.Matrix(P.vec(f"hc{i + 1}_", h_i))
            Ic = P.mat(f"Ic{i + 1}_", Io_i)
            comp[i] = (mc, hc, Ic)
        M = sp.zeros(n, n)
        for j in range(n):
            mc, hc, Ic = comp[j]
            a = self.axis[j]
            if self.chain.bodies[j].kind == "revolute":  # S = (w = a, v = 0): F = (I_o a, a x h)
                N, F = Ic * a, cross(a, hc)
            else:  # S = (0, a): F = (h x a, m a)
                N, F = cross(hc, a), mc * a
            N, F = sp.Matrix(P.vec(f"cN{j + 1}_{j + 1}_", N)), sp.Matrix(P.vec(f"cF{j + 1}_{j + 1}_", F))
            for i in range(j, -1, -1):
                if i < j:
                    E, p = self.E[i + 1], self.p[i + 1]
                    RF = E * F
                    N, F = sp.Matrix(P.vec(f"cN{i + 1}_{j + 1}_", E * N + cross(p, RF))), \
                        sp.Matrix(P.vec(f"cF{i + 1}_{j + 1}_", RF))
                ai = self.axis[i]
                e = (ai.T * (N if self.chain.bodies[i].kind == "revolute" else F))[0]
                M[i, j] = M[j, i] = P.let(f"M{i + 1}_{j + 1}", e)
        return M
