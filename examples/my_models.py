"""A user-defined actuator: a SAFT with an exponential (progressive) spring.

Generate its controllers into a package of your own (docs/guide/own-actuator.md):
    .venv/bin/python codegen.py generate --models-file examples/my_models.py --out my_controllers
"""

import sympy as sp

from symbolic.models import PHI, TAU, Parameter, saft

K, a = sp.symbols("K a")

saft_exp = saft(
    "saft_exp",
    params=[
        Parameter("M", 8.333e-3, "kg m^2", "T", "link inertia, as saft_elastic (thesis 7.5)"),
        Parameter("B", 0.05, "kg m^2", "T", "motor inertia"),
        Parameter("D_q", 1e-4, "N m s/rad", "T", "link damping"),
        Parameter("D_theta", 1e-3, "N m s/rad", "T", "motor damping"),
        Parameter("K", 0.1, "N m/rad", "U", "stiffness at zero deflection"),
        Parameter("a", 3.0, "1/rad", "U", "growth rate of the stiffness with the deflection"),
        Parameter("m", 0.1, "kg", "T", "link mass"),
        Parameter("d", 0.25, "m", "T", "centre of mass distance"),
        Parameter("g0", 9.81, "m/s^2", "T", "gravity acceleration"),
    ],
    # U_e = K/a^2 (cosh(a phi) - 1): tau_e = (K/a) sinh(a phi), sigma = K cosh(a phi)
    potential=K / a**2 * (sp.cosh(a * PHI) - 1),
    # optional closed-form deflection for a torque TAU: the gravity-free state without Newton (7.21).
    # phi = asinh(a TAU / K) / a, written with log (the backends have no asinh) and odd in TAU, so that
    # it has no cancellation for negative torques
    inverse=sp.sign(TAU) * sp.log(a * sp.Abs(TAU) / K + sp.sqrt((a * TAU / K) ** 2 + 1)) / a,
    description="SAFT with an exponential spring, tau_e = (K/a) sinh(a phi)",
)

MODELS = [saft_exp]
