"""The generated models in python-control: the model as a NonlinearIOSystem, and its exact linearization.

    from runtime.control_systems import equilibrium_input, linearize, nonlinear_system
    sys = nonlinear_system("vsa2")                 # x' = f(x, u), y = h(x): named states, inputs, outputs, params
    x0 = vsa2.NOMINAL_STATE; u0 = equilibrium_input("vsa2", x0)
    lin = linearize("vsa2", x0, u0)                # control.StateSpace(A, B, C, D) from the exact Jacobians
    K, S, E = control.lqr(lin, Q, R)

A, B are the generated dynamics_jacobian ([df/dx | df/du], forward mode in C, casadi's AD in casadi), C the
generated outputs_jacobian (dy/dx: the stiffness output of a VSA is nonlinear in x) and D = 0 (no output
depends on u). Needs python-control (the `control` extra: pip install "compliant-codegen[control]").
"""

from __future__ import annotations

import numpy as np

from .simulate import _resolve

EXTRA = "control"


def _control():
    try:
        import control
    except ImportError:
        raise ImportError(f"runtime.control_systems needs python-control: install the {EXTRA!r} extra "
                          f"(pip install '.[{EXTRA}]', or pip install control)") from None
    return control


def _params(fns, p) -> dict:
    """The parameters as a dict by name (the form python-control passes around): PARAMS overridden by p (None,
    a dict of some, or a full vector), checked by the model."""
    return dict(zip(fns.parameters.names, fns.parameters.checked(p).tolist()))


def _external(fns, tau_ext):
    mod = fns.module
    if tau_ext is None:
        return 0.0 if len(mod.EXTERNAL) == 1 else np.zeros(len(mod.EXTERNAL))
    return tau_ext


def nonlinear_system(model, p=None, tau_ext=None, name: str | None = None, backend: str = "c"):
    """The model as a control.NonlinearIOSystem: updfcn the generated dynamics (tau_ext held, default 0),
    outfcn the generated outputs; states, inputs and outputs named as STATE, INPUT, OUTPUT; params the model's
    parameters by name (PARAMS overridden by p), which python-control's params= can override per call."""
    ct = _control()
    fns = _resolve(model, backend)
    mod = fns.module
    ext = _external(fns, tau_ext)
    fns.dynamics(np.array(mod.NOMINAL_STATE), np.zeros(len(mod.INPUT)), p=p, tau_ext=ext)  # refuse bad p, tau_ext now

    def vector(params):
        return fns.parameters.checked(params)

    def updfcn(t, x, u, params):
        return fns.dynamics(x, u, p=vector(params), tau_ext=ext)

    def outfcn(t, x, u, params):
        return fns.outputs(x, p=vector(params))

    return ct.nlsys(updfcn, outfcn, states=list(mod.STATE), inputs=list(mod.INPUT), outputs=list(mod.OUTPUT),
                    params=_params(fns, p), name=name or mod.MODEL)


def linearize(model, x0, u0, p=None, tau_ext=None, name: str | None = None, backend: str = "c"):
    """control.StateSpace (A, B, C, D) of the model at (x0, u0) from the exact Jacobians (not differences):
    A = df/dx, B = df/du (dynamics_jacobian), C = dy/dx (outputs_jacobian), D = 0; signals named as the
    model's. (x0, u0) need not be an equilibrium: the linearization is then that of the deviations."""
    ct = _control()
    fns = _resolve(model, backend)
    mod = fns.module
    nx = len(mod.STATE)
    J = fns.dynamics_jacobian(x0, u0, p=p, tau_ext=_external(fns, tau_ext))
    C = fns.outputs_jacobian(x0, p=p)
    D = np.zeros((len(mod.OUTPUT), len(mod.INPUT)))
    return ct.ss(J[:, :nx], J[:, nx:], C, D, states=list(mod.STATE), inputs=list(mod.INPUT),
                 outputs=list(mod.OUTPUT), name=name or f"{mod.MODEL}_linearized")


def equilibrium_input(model, x, p=None, tau_ext=None, tol: float = 1e-9, backend: str = "c") -> np.ndarray:
    """The motor torques u0 that make x an equilibrium, f(x, u0) = 0 (e.g. the VSA-II at its nominal pre-load:
    u0 holds the springs' torques). The dynamics is affine in u, f = f(x, 0) + B u with B = df/du exact, so u0
    is the least-squares solution; refused (ModelInputError, naming the state entries) where no u makes x one:
    nonzero velocities, or a link torque that the motors cannot hold at rest at these positions."""
    fns = _resolve(model, backend)
    mod = fns.module
    x = np.asarray(x, dtype=float)
    nx, nu = len(mod.STATE), len(mod.INPUT)
    ext = _external(fns, tau_ext)
    zero = np.zeros(nu)
    f0 = fns.dynamics(x, zero, p=p, tau_ext=ext)
    B = fns.dynamics_jacobian(x, zero, p=p, tau_ext=ext)[:, nx:]
    u0 = np.linalg.lstsq(B, -f0, rcond=None)[0]
    r = fns.dynamics(x, u0, p=p, tau_ext=ext)
    scale = max(1.0, float(np.abs(f0).max()))
    bad = np.flatnonzero(np.abs(r) > tol * scale)
    if bad.size:
        what = ", ".join(f"d{mod.STATE[i]}/dt = {r[i]:.3g}" for i in bad)
        raise mod.ModelInputError(
            f"{mod.MODEL}: x is not an equilibrium for any motor torques ({what} at the best u = {u0}); give a "
            f"state at rest (zero velocities) whose link torques balance gravity and tau_ext, e.g. "
            f"{mod.MODEL}.NOMINAL_STATE")
    return u0
