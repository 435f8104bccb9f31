"""Springs from the VSA literature, as users write them, through the whole toolchain (issue 23 sec. 3).

Each spring is a user model (saft, antagonistic, serial): it generates in both backends; its energy equals
scipy's quadrature of tau_e as the user wrote it; its flexibility torque, stiffness and the chain of
linearizing coordinates equal finite differences; feedback linearization tracks a matched reference.
All models share one generated package (one generate call, one module-scoped fixture)."""

from __future__ import annotations

import functools
import importlib
import re
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import sympy as sp
from scipy.integrate import quad
from scipy.optimize import brentq

from conftest import lane_functions, lanes_expected, random_args, rel_err
from generated import _support
from symbolic import models, pipeline
from symbolic.spatial import planar
from symbolic.models import PHI, THETA_C
from symbolic.models.base import COMPLEX_PARTS, antiderivative

K, a, c, phi_0 = sp.symbols("K a c phi_0")
SAFT_P = {"M": 8.333e-3, "B": 0.05, "D_q": 1e-4, "D_theta": 1e-3, "K": 1.0, "a": 2.0, "c": 0.5, "phi_0": 0.02,
          "m": 0.1, "d": 0.25, "g0": 9.81}
AVSA_P = {**SAFT_P, "M": 0.05}
SERIAL_P = {**SAFT_P, "B_c": 1e-3, "D_theta_c": 1e-3}

#: the laws, as users write them: tau_e(phi) or ("potential", U(phi)); KINKS: where they are not smooth
EXP = K / a * (sp.exp(a * PHI) - 1)
SINH = K / a * sp.sinh(a * PHI)  # qbmove's transmission
TANH = K / a * sp.tanh(a * PHI)  # saturating
POLY7 = K * PHI + a * PHI**3 + c * PHI**5 + K * PHI**7 / 7  # odd polynomial of degree 7
RATIONAL = K * PHI / (1 + c * PHI**2)  # softening
PIECEWISE = sp.Piecewise((K * PHI, sp.Abs(PHI) <= phi_0), (a * K * PHI - sp.sign(PHI) * (a - 1) * K * phi_0, True))
MAXLAW = K * PHI + (a - 1) * K * (sp.Max(PHI - phi_0, 0) + sp.Min(PHI + phi_0, 0))  # the same, with Max and Min
SIGMOID = K * PHI + c / a * (sp.log(1 + sp.exp(a * PHI)) - sp.log(2))  # stiffness K + c / (1 + exp(-a phi))
COSH_POT = K / a**2 * (sp.cosh(a * PHI) - 1) + c * PHI**4 / 4  # given by its potential
ABS_POT = K * (sp.exp(a * sp.Abs(PHI)) - 1 - a * sp.Abs(PHI))  # smooth at 0, written with Abs: sigma(0) = K a^2
LEVER = (1 + c * THETA_C) ** 2  # serial: a lever of length 1 + c theta_c scales the spring

SAFTS = {"exp": EXP, "sinh": SINH, "tanh": TANH, "poly7": POLY7, "rational": RATIONAL, "piecewise": PIECEWISE,
         "max": MAXLAW, "sigmoid": SIGMOID, "cosh_potential": ("potential", COSH_POT),
         "abs_potential": ("potential", ABS_POT)}
# (two exponential springs are not here: sigma = a tau_e + K each, so the device stiffness is a (tau_e1 + tau_e2)
# + 2K, fixed by the link's load; A(x) is singular everywhere, as generation says)
ANTAGONISTIC = {"sinh": (SINH, SINH), "sigmoid": (SIGMOID, SIGMOID),
                "pair": (TANH, ("potential", ABS_POT)), "poly_rational": (POLY7, RATIONAL)}
SERIAL = {"exp": LEVER * EXP, "sinh": LEVER * SINH, "abs_potential": ("potential", LEVER * ABS_POT)}
KINKS = {"piecewise": (-0.02, 0.02), "max": (-0.02, 0.02), "abs_potential": (0.0,)}
NO_ENERGY = {"saft_sigmoid", "avsa_sigmoid"}  # int of log(1 + exp(a phi)) is a polylog: no closed form


def _kw(law):
    return {"potential": law[1]} if isinstance(law, tuple) else {"tau_e": law}


@functools.lru_cache(maxsize=None)
def zoo_models() -> dict:
    """Every zoo model, built on first use (the antiderivatives take tens of seconds: not at collection, which
    every pytest-xdist worker does)."""
    out = {}
    for name, law in SAFTS.items():
        out[f"saft_{name}"] = models.saft(f"saft_{name}", params=SAFT_P, **_kw(law))
    for name, laws in ANTAGONISTIC.items():
        taus = tuple(None if isinstance(t, tuple) else t for t in laws)
        pots = tuple(t[1] if isinstance(t, tuple) else None for t in laws)
        kw = {"tau_e": taus} if all(p is None for p in pots) else {"tau_e": taus, "potential": pots}
        out[f"avsa_{name}"] = models.antagonistic(f"avsa_{name}", params=AVSA_P, preload=0.4, **kw)
    for name, law in SERIAL.items():
        out[f"serial_{name}"] = models.serial(f"serial_{name}", params=SERIAL_P, **_kw(law))
    assert list(out) == NAMES, (list(out), NAMES)  # the names the tests are parametrized with
    return out


def _laws(name):
    """The user's laws of model `name`: a list of (kind, expr) per transmission."""
    kind, key = name.split("_", 1)
    laws = {"saft": lambda: [SAFTS[key]], "avsa": lambda: list(ANTAGONISTIC[key]), "serial": lambda: [SERIAL[key]]}
    return [law if isinstance(law, tuple) else ("tau_e", law) for law in laws[kind]()]


NAMES = [f"saft_{n}" for n in SAFTS] + [f"avsa_{n}" for n in ANTAGONISTIC] + [f"serial_{n}" for n in SERIAL]
PKG = "spring_zoo_pkg"
#: the models built with the SIMD lanes, whose batches are checked against their single calls: one of each kind,
#: and between them every vector libm function that any zoo model's lanes call (checked). The others are built
#: without the lanes (tests/generated/test_lanes.py tests them on the built-ins), two thirds less compiling each.
LANES = ("saft_sinh", "saft_piecewise", "avsa_pair", "serial_exp")


@pytest.fixture(scope="module")
def zoo(tmp_path_factory):
    """Every model generated into one package, both backends loaded; and the generate messages."""
    tmp = tmp_path_factory.mktemp("zoo")
    messages = []
    mp = pytest.MonkeyPatch()
    mp.setenv("COMPLIANT_BUILD_DIR", str(tmp / "build"))
    pipeline.generate(list(zoo_models().values()), out_dir=tmp / PKG, progress=messages.append)
    sys.path.insert(0, str(tmp))
    try:
        mods = {n: importlib.import_module(f"{PKG}.{n}") for n in zoo_models()}
        c = {n: mods[n].load("c") for n in LANES}
        mp.setenv(_support.NO_LANES_ENV, "1")
        c.update({n: m.load("c") for n, m in mods.items() if n not in LANES})
        yield {n: (c[n], m.load("casadi")) for n, m in mods.items()}, messages
    finally:
        sys.path.remove(str(tmp))
        for key in [k for k in sys.modules if k == PKG or k.startswith(PKG + ".")]:
            del sys.modules[key]
        mp.undo()


def _numeric(expr, variables, params):
    """The user's expression as a numpy function of the variables, parameters at their nominal values."""
    subs = {sp.Symbol(k): v for k, v in params.items()}
    return sp.lambdify(variables, expr.xreplace(subs), modules="numpy")


def _torque(kind, law, params):
    """tau_e(theta_c, phi) from what the user wrote: the law, or a central difference of the potential."""
    f = _numeric(law, (THETA_C, PHI), params)
    if kind == "tau_e":
        return f
    h = 1e-5
    return lambda tc, ph: (f(tc, ph + h) - f(tc, ph - h)) / (2 * h)


def _deflections(name, x):
    """(theta_c, phi) per transmission at state x."""
    if name.startswith("avsa"):
        return [(0.0, x[0] - x[1]), (0.0, x[0] - x[2])]
    return [(x[2] if name.startswith("serial") else 0.0, x[0] - x[1])]


def _params(name):
    return AVSA_P if name.startswith("avsa") else SERIAL_P if name.startswith("serial") else SAFT_P


def _states(name, fns, n=12):
    """States from the model's domain, away from the kinks of its laws (finite differences hold there)."""
    X = fns.module.sample_states(4 * n, seed=7)
    far = [x for x in X if all(abs(ph - k) > 2e-3 for _, ph in _deflections(name, x) for k in KINKS.get(
        name.split("_", 1)[1], ()))]
    return np.array(far[:n])


def test_every_spring_generates_in_both_backends_and_they_agree(zoo):
    fns, _ = zoo
    for name, (c_fns, ca_fns) in fns.items():
        assert c_fns.backend == "c" and ca_fns.backend == "casadi"
        m = len(c_fns.module.INPUT)
        for x in _states(name, c_fns):
            v = np.linspace(0.3, -0.2, m)
            for f in ("stiffness", "flexibility_torque", "drift", "decoupling_matrix", "linearizing_coordinates"):
                assert np.allclose(getattr(c_fns, f)(x), getattr(ca_fns, f)(x), rtol=1e-11, atol=1e-13), (name, f)
            assert np.allclose(c_fns.fbl(x, v), ca_fns.fbl(x, v), rtol=1e-10, atol=1e-12), name
            try:  # a saturating spring (tanh) cannot carry tau_e + g(q) everywhere: both backends say so
                x0c, _ = c_fns.gravity_free_state(x)
            except c_fns.module._support.CheckError:
                with pytest.raises(c_fns.module._support.CheckError):
                    ca_fns.gravity_free_state(x)
            else:
                assert np.allclose(x0c, ca_fns.gravity_free_state(x)[0], rtol=1e-10, atol=1e-12), name
            if name not in NO_ENERGY:
                assert np.allclose(c_fns.energy(x), ca_fns.energy(x), rtol=1e-11, atol=1e-13), name


def _lane_calls(mod) -> set[str]:
    """The vector libm functions (cm_v<name>) that the model's C calls, declarations left out."""
    src = (Path(mod.__file__).parent / f"{mod.MODEL}.c").read_text()
    return set(re.findall(r"cm_v(\w+)\(", "\n".join(ln for ln in src.splitlines() if not ln.startswith("double "))))


def test_lane_batches_of_the_lanes_builds_equal_their_single_calls(zoo):
    """The LANES models' batches (8 rows at a time in AVX2 lanes where the machine has them) against one call per
    row through the same library: the same statuses, the outputs within 1e-12 of each row's largest (libmvec is
    within 4 ulp of libm)."""
    fns, _ = zoo
    calls = {n: _lane_calls(c.module) for n, (c, _) in fns.items()}
    assert set().union(*calls.values()) <= set().union(*(calls[n] for n in LANES)), calls
    assert {n.split("_")[0] for n in LANES} == {n.split("_")[0] for n in NAMES}
    lanes_here = lanes_expected(_support._platform_flags())  # the module's $COMPLIANT_NO_LANES left out
    assert not any(fns[n][0].lanes for n in NAMES if n not in LANES)
    for name in LANES:
        c = fns[name][0]
        assert c.lanes == lanes_here, name
        for k, fname in enumerate(lane_functions(c.module)):
            fn, sig = c._functions[fname], c.module.FUNCTIONS[fname]
            args = SimpleNamespace(args=[SimpleNamespace(name=a, symbols=range(size)) for a, size in sig.args])
            rows = [np.ascontiguousarray(a) for a in random_args(c.module, args, 61, seed=k)]  # 61: a padded group
            pv = c.param_vector()
            out, status, _ = fn.kernel.batch(1, *rows, pv)
            single = [fn.kernel.status(*[r[i] for r in rows], pv) for i in range(61)]
            assert [s for s, _ in single] == list(status), (name, fname)
            ok = status == 0
            assert ok.sum() >= 30, (name, fname, status)
            want = np.array([o for _, o in single]).reshape(out.shape)
            assert rel_err(out[ok], want[ok]) <= 1e-12, (name, fname)


def test_no_complex_parts_and_no_case_split_on_parameters():
    """The energy is integrated over the reals: no re/im/arg, and a Piecewise only where the user's law has
    cases in phi (Piecewise, Max, Abs), never one on a parameter (a != 0 for exp(a phi))."""
    for name, model in zoo_models().items():
        U = model.potential
        assert (U is None) == (name in NO_ENERGY), name
        if U is None:
            continue
        assert not U.has(*COMPLEX_PARTS), (name, U)
        state = set(model.state)
        for pw in U.atoms(sp.Piecewise):
            assert all(cond == sp.true or cond.free_symbols & state for _, cond in pw.args), (name, pw)
        assert not (U.atoms(sp.Piecewise) and name.split("_", 1)[1] not in ("piecewise", "max")), (name, U)


def test_exponential_law_integrates_without_a_case_on_a():
    """The issue's example: int_0^phi K/a (exp(a s) - 1) ds, once a Piecewise on a != 0 over complex symbols."""
    U = antiderivative(EXP, PHI)
    assert U is not None and not U.has(sp.Piecewise, *COMPLEX_PARTS)
    assert sp.simplify(sp.diff(U, PHI) - EXP) == 0 and U.subs(PHI, 0) == 0


def test_margins_of_exponential_laws_are_real():
    """|A| of the regularity checks and |step| of Newton, for an exponential spring: sympy's Abs of plain symbols
    gave exp(re(a q - a theta)), which no backend prints (`expression node re (re(theta))`)."""
    from symbolic.derive.gravity import build, newton_step
    from symbolic.derive.lie import singularity_margin

    q, th, M, B = sp.symbols("q theta M B")
    e = K * sp.exp(a * (q - th)) / (M * B)
    for A in (sp.Matrix([[e]]), sp.Matrix([[e, 2 * e], [e * sp.exp(q), -e]])):
        margin = singularity_margin(A)
        assert not margin.has(*COMPLEX_PARTS), margin
        sub = {q: 0.3, th: -0.1, K: 1.0, a: 2.0, M: 0.5, B: 0.25}
        assert float(margin.subs(sub)) > 0
    _, step, _ = newton_step(build(zoo_models()["saft_exp"]))
    assert not step.has(*COMPLEX_PARTS), step


def test_energy_equals_the_quadrature_of_the_users_torque(zoo):
    fns, _ = zoo
    for name, (c_fns, _) in fns.items():
        if name in NO_ENERGY:
            assert "energy" not in c_fns.module.FUNCTIONS, name
            continue
        P = _params(name)
        laws = [_torque(kind, law, P) for kind, law in _laws(name)]
        for x in _states(name, c_fns):
            spring = sum(quad(lambda s, f=f, tc=tc: f(tc, s), 0.0, ph, epsabs=1e-14, epsrel=1e-13,
                              points=[k for k in KINKS.get(name.split("_", 1)[1], ()) if min(0, ph) < k < max(0, ph)]
                              or None)[0] for f, (tc, ph) in zip(laws, _deflections(name, x)))
            gravity = P["m"] * P["g0"] * P["d"] * (1 - np.cos(x[0]))
            potential = c_fns.energy(x)[1]
            assert abs(potential - (spring + gravity)) <= 1e-8 * max(1.0, abs(potential)), (name, x, potential)


def test_torque_and_stiffness_equal_finite_differences_of_the_users_law(zoo):
    fns, _ = zoo
    h = 1e-6
    for name, (c_fns, _) in fns.items():
        P = _params(name)
        laws = [_torque(kind, law, P) for kind, law in _laws(name)]
        for x in _states(name, c_fns):
            defl = _deflections(name, x)
            tau = [f(tc, ph) for f, (tc, ph) in zip(laws, defl)]
            tol = 1e-8 if all(kind == "tau_e" for kind, _ in _laws(name)) else 1e-6  # a potential: differenced
            assert np.allclose(c_fns.flexibility_torque(x)[: len(tau)], tau, rtol=tol, atol=tol), name
            sigma = sum((f(tc, ph + h) - f(tc, ph - h)) / (2 * h) for f, (tc, ph) in zip(laws, defl))
            assert abs(c_fns.stiffness(x) - sigma) <= 1e-4 * max(1.0, abs(sigma)), (name, x)


def test_derivatives_along_the_dynamics_equal_finite_differences(zoo):
    """z_{k+1} = dz_k/dt along x' = f(x) + G u (6.1), the last one b + A u (6.2), and the stiffness gradient:
    each against central differences of the generated functions."""
    fns, _ = zoo
    rng = np.random.default_rng(5)
    for name, (c_fns, _) in fns.items():
        mod = c_fns.module
        m, npos = len(mod.INPUT), len(mod.STATE) // 2
        for x in _states(name, c_fns, n=6):
            u = rng.uniform(-0.05, 0.05, m)
            dx = c_fns.dynamics(x, u)
            h = 1e-6 / max(1.0, np.abs(dx).max())
            dz = (c_fns.linearizing_coordinates(x + h * dx) - c_fns.linearizing_coordinates(x - h * dx)) / (2 * h)
            z = c_fns.linearizing_coordinates(x)
            top = c_fns.drift(x) + c_fns.decoupling_matrix(x).reshape(m, m) @ u
            want, i = [], 0
            for k, r in enumerate(mod.RELATIVE_DEGREES):
                want += list(z[i + 1: i + r]) + [top[k]]
                i += r
            scale = np.abs(want) + np.abs(z).max() * 1e-3 + 1e-9
            assert np.all(np.abs(dz - want) <= 1e-4 * scale), (name, dz, want)
            grad = [(c_fns.stiffness(x + e) - c_fns.stiffness(x - e)) / (2 * 1e-6)
                    for e in np.eye(len(x))[:npos] * 1e-6]
            assert np.allclose(c_fns.stiffness_gradient(x), grad, rtol=1e-5, atol=1e-6), name


def test_smooth_potential_written_with_abs_has_its_stiffness_at_zero(zoo):
    """K (exp(a|phi|) - 1 - a|phi|) has sigma = K a^2 exp(a|phi|): K a^2 at phi = 0, where d^2/dphi^2 of |phi|
    forms once gave K a^2 sign(phi)^2 = 0 and generation was refused (A(x) singular at the nominal state)."""
    fns, _ = zoo
    P = SAFT_P
    for name in ("saft_abs_potential", "serial_abs_potential"):
        for f in fns[name]:
            x = np.zeros(len(f.module.STATE))
            assert f.stiffness(x) == pytest.approx(P["K"] * P["a"] ** 2, rel=1e-14), name
            assert abs(f.decoupling_matrix(x).ravel()[0]) > 0
    model = zoo_models()["saft_abs_potential"]
    assert not model.stiffness.has(sp.sign), model.stiffness


def test_no_closed_form_energy_is_said_once_per_model(zoo):
    _, messages = zoo
    said = [m for m in messages if "no `energy` function" in m]
    assert sorted(m.split(":")[0].strip() for m in said) == sorted(NO_ENERGY), said


def _reference(c_fns):
    """q_d: 0.3 -> 0.6 rad, centred at t = 0.5 s; the link torque stays above phi_0 K, so that a piecewise spring
    stays on its stiff piece (across the kink its stiffness jumps, dddq with it, and no law tracks exactly).
    VSAs: q_d 0.3 -> 0.35 rad and sigma_d "stiff when slow" from the stiffness of a state that carries the
    reference's torque at t = 0 (the motors of the nominal pre-load shifted together), so that the matched state
    exists; larger motions at constant stiffness take some of these devices to where A(x) is singular (det A
    changes sign inside their domain: the sigmoid, the tanh-exponential pair), which no law can pass."""
    from runtime import Logistic, StiffWhenSlow

    mod = c_fns.module
    if len(mod.RELATIVE_DEGREES) == 1:
        return Logistic(0.3, 0.3, 4.0, 8.0), None
    q_d = Logistic(0.3, 0.05, 4.0, 8.0)
    P, n = mod.PARAMS, len(mod.STATE)
    q, dq, ddq = q_d.derivatives(0.0, 2)
    need = -(P["M"] * ddq + P["D_q"] * dq + P["m"] * P["g0"] * P["d"] * np.sin(q))
    links = 2 if mod.MODEL.startswith("avsa") else 1  # transmissions on the link: theta1, theta2 or theta

    def state(shift):
        x = np.array(mod.NOMINAL_STATE, float)
        x[0], x[n // 2] = q, dq
        x[1: 1 + links] += q - shift  # every deflection grows by shift
        return x

    shift = brentq(lambda s: c_fns.flexibility_torque(state(s))[:links].sum() - need, -0.5, 0.5, xtol=1e-14)
    sigma0, c_sigma = float(c_fns.stiffness(state(shift))), 1e-3
    return q_d, StiffWhenSlow(q_d, sigma0 * (1 + c_sigma * dq), c_sigma)


@pytest.mark.parametrize("name", sorted(NAMES))
def test_feedback_linearization_tracks_a_matched_reference(zoo, name):
    from runtime import FeedbackLinearization, matched_state, simulate

    c_fns = zoo[0][name][0]
    q_d, sigma_d = _reference(c_fns)
    ctrl = FeedbackLinearization(c_fns, q_d, sigma_d, position_poles=(-5, -5, -10, -10))
    r = simulate(c_fns, 1.0, matched_state(ctrl), ctrl)
    assert r.time[-1] == pytest.approx(1.0)
    assert np.abs(r["y_q"] - r["q_d"]).max() < 1e-10, name  # measured: <= 3e-13
    if sigma_d is not None:
        assert np.abs(r["y_sigma"] - r["sigma_d"]).max() < 1e-10, name


@pytest.mark.parametrize("law, message", [
    (EXP, "singular at the nominal state"),  # sigma_i = a tau_ei + K: the load fixes the device stiffness
    (PIECEWISE, "no relative degree"),  # a stiffness constant almost everywhere
    (MAXLAW, "no relative degree"),
])
def test_antagonistic_devices_that_no_law_linearizes_are_refused_with_the_reason(law, message):
    from symbolic.derive.lie import DerivationError, derive

    with pytest.raises(DerivationError, match=rf"model 'avsa_bad': .*{message}"):
        derive(models.antagonistic("avsa_bad", params=AVSA_P, preload=0.4, tau_e=law))


def test_an_arm_of_exponential_springs_generates_in_both_backends(tmp_path, monkeypatch):
    """The arm path has margins and Newton steps of its own (symbolic/spatial/functions.py): with |.| over
    assumption-free symbols they became im(theta) for an exponential spring, and generation failed."""
    monkeypatch.setenv("COMPLIANT_BUILD_DIR", str(tmp_path / "build"))
    P = {**SAFT_P, "K": 50.0}  # stiff enough to hold the links: K/a (exp(a phi) - 1) > -K/a for any gravity torque
    joint = models.saft("j_exp", params=P, tau_e=EXP)
    arm = planar.arm("arm2_exp", links=[{"m": 1.0, "l": 0.3, "d": 0.15, "I": 0.01},
                                        {"m": 0.5, "l": 0.3, "d": 0.15, "I": 0.005}], joints=[joint, joint])
    pipeline.generate([arm], out_dir=tmp_path / "exp_arm_pkg", progress=lambda _: None)
    monkeypatch.syspath_prepend(str(tmp_path))
    mod = importlib.import_module("exp_arm_pkg.arm2_exp")
    c, ca = mod.load("c"), mod.load("casadi")
    for x in mod.sample_states(5, seed=3):
        np.testing.assert_allclose(c.dynamics(x, np.zeros(2)), ca.dynamics(x, np.zeros(2)), rtol=1e-12, atol=1e-12)
        twin_c, twin_ca = c.gravity_free_state(x)[0], ca.gravity_free_state(x)[0]
        np.testing.assert_allclose(twin_c, twin_ca, rtol=1e-12, atol=1e-12)
        # the gravity-free state (7.11, 7.21): tau_e(q - theta_bar) - tau_e(q - theta) = g(q)
        def tau_e(phi):
            return P["K"] / P["a"] * np.expm1(P["a"] * phi)

        q = x[:2]
        np.testing.assert_allclose(tau_e(q - twin_c[2:4]) - tau_e(q - x[2:4]), c.gravity_torque(x), rtol=1e-9,
                                   atol=1e-9)
    for key in [k for k in sys.modules if k.startswith("exp_arm_pkg")]:
        del sys.modules[key]
