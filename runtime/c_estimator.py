"""ctypes binding of the C stiffness estimator (runtime/c/estimator.{h,c}): the chapter 9 estimator of
runtime/stiffness_estimation.py, one sample or a whole recording per C call.

    est = CStiffnessEstimator(generated.load("vsa2"), {"q": 4096, "theta1": 4096, "theta2": 4096})
    sigma = est.update(z, tau)                 # as StiffnessEstimator.update, modes "residual" and "sensor"
    out = est.run(Z, TAU)                      # N samples in one C call: dict of arrays

Reliability, as the Python estimator: sizes (n, m, channels, transmissions, motor indices) are checked here
before any C call, and again in C without integer overflow; an update with a non-finite input, or finite inputs
whose filter, residual, regressor, RLS or stiffness result is not finite, raises EstimatorError and leaves the
state exactly as it was (run() reports the failing sample with the rows before it).

The library is compiled on first use into the cache of the generated models (generated._support.build_dir()):
its name carries the hash of estimator.c, estimator.h and the flags, and a .sha256 of the
library is checked before every load. One object per thread (it keeps preallocated buffers).

The compiled estimation loop (runtime/c/estimation_loop.c): plant_run, the plant under a tabulated excitation;
estimation_runs, rows of encoders + noise + this estimator in both modes along one motion, in one C call.
"""

from __future__ import annotations

import ctypes
import math
from ctypes import c_double, c_int, c_long, c_void_p
from pathlib import Path

import numpy as np

from generated._support import CFLAGS, BuildError, CompilerNotFound, cached_library_path, load_cached, optimized

from .estimation import EstimatorError
from .stiffness_estimation import EstimatorSettings, check_model

SOURCE_DIR = Path(__file__).resolve().parent / "c"
SOURCES = ("estimator.c", "estimator.h")
# -O3: its small loops (the n = 4 instance, est_update) unroll and vectorize, 30 % faster than -O2 with the same
# results (no fast-math: the rounding is the same); portable, unlike -march=native
FLAGS = optimized(CFLAGS)
MAX_CHANNELS, MAX_TRANSMISSIONS, MAX_PARAMS = 4, 2, 32  # EST_MAX_* of estimator.h (sizes checked at load)
ERR_Z, ERR_TAU, ERR_SENSOR = 1, 2, 3  # a non-finite input (EST_ERR_* of estimator.h)
# a non-finite result from finite inputs (EST_ERR_NONFINITE_*): the block that refused the update
NONFINITE_BLOCKS = {4: "Kalman filter", 5: "residual", 6: "regressor", 7: "RLS", 8: "stiffness output"}
ERR_NONFINITE = 4

# ------------------------------------------------------------------------- struct mirrors (estimator.h)


class _Config(ctypes.Structure):
    _fields_ = [("period", c_double), ("K_I", c_double), ("n", c_int), ("m", c_int), ("P0", c_double),
                ("c", c_double), ("use_factor", c_int), ("factor", c_double), ("V_a", c_double),
                ("V_max", c_double), ("V_min", c_double), ("alpha", c_double), ("hold", c_int),
                ("n_channels", c_int), ("counts", c_double * MAX_CHANNELS), ("n_transmissions", c_int),
                ("motor", c_int * MAX_TRANSMISSIONS), ("B", c_double * MAX_TRANSMISSIONS),
                ("D", c_double * MAX_TRANSMISSIONS), ("link", c_int), ("serial", c_int), ("theta_c", c_int)]


class _Mkkf(ctypes.Structure):
    _fields_ = [(n, c_double) for n in ("T", "w_s", "V_max", "V_min", "alpha", "q11", "q12", "q22",
                                        "s_sat", "x", "v", "p11", "p12", "p22")]


class _Residual1(ctypes.Structure):
    _fields_ = [*[(n, c_double) for n in ("B", "D", "K_I", "T", "a", "b")], ("hold", c_int), ("started", c_int),
                *[(n, c_double) for n in ("integral", "tau_prev", "r_prev", "value")]]


class _Residual2(ctypes.Structure):
    _fields_ = [("den", c_double * 2), ("num_theta", c_double * 3), ("num_tau", c_double * 3), ("started", c_int),
                ("theta_h", c_double * 2), ("tau_h", c_double * 2), ("r_h", c_double * 2), ("value", c_double)]


class _Rls(ctypes.Structure):
    _fields_ = [("n", c_int), ("use_factor", c_int), ("c", c_double), ("factor", c_double), ("a", c_double),
                ("alpha", c_double * MAX_PARAMS), ("P", c_double * (MAX_PARAMS * MAX_PARAMS)),
                ("P0", c_double * (MAX_PARAMS * MAX_PARAMS))]


class _State(ctypes.Structure):
    _fields_ = [("cfg", _Config), ("n_rls", c_int), ("size", c_int), ("started", c_int),
                ("kf", _Mkkf * MAX_CHANNELS), ("res", _Residual1 * MAX_TRANSMISSIONS),
                ("rls", _Rls * MAX_TRANSMISSIONS), ("pos", c_double * MAX_CHANNELS),
                ("vel", c_double * MAX_CHANNELS), ("residual", c_double * MAX_TRANSMISSIONS),
                ("pw", (c_double * (2 * MAX_PARAMS)) * MAX_TRANSMISSIONS), ("lc", c_double * MAX_PARAMS),
                ("trans", (c_double * 4) * MAX_TRANSMISSIONS), ("sigma", c_double)]


_STRUCTS = (_State, _Config, _Mkkf, _Residual1, _Residual2, _Rls)  # est_sizeof(0 .. 5)
_P, _D, _I = c_void_p, c_double, c_int
_SIGNATURES = {  # name: (restype, argtypes)
    "est_strerror": (ctypes.c_char_p, [_I]),
    "est_sizeof": (c_long, [_I]),
    "est_mkkf_init": (_I, [_P, _D, _D, _D, _D, _D, _D]),
    "est_mkkf_reset": (None, [_P, _D, _D]),
    "est_mkkf_variance": (_D, [_P, _D]),
    "est_mkkf_update": (_I, [_P, _D, _P, _P]),
    "est_residual1_init": (_I, [_P, _D, _D, _D, _D, _I]),
    "est_residual1_reset": (None, [_P]),
    "est_residual1_update": (_I, [_P, _D, _D, _D, _P]),
    "est_residual2_init": (_I, [_P, _D, _D, _D, _D, _D]),
    "est_residual2_reset": (None, [_P]),
    "est_residual2_update": (_I, [_P, _D, _D, _P]),
    "est_rls_init": (_I, [_P, _I, _D, _D, _I, _D]),
    "est_rls_init_matrix": (_I, [_P, _I, _P, _D, _I, _D]),
    "est_rls_reset": (None, [_P]),
    "est_rls_update": (_I, [_P, _P, _D]),
    "est_odd_regressor": (_I, [_I, _D, _P]),
    "est_odd_derivatives": (_I, [_I, _P, _D, _P]),
    "est_separable_regressor": (_I, [_I, _I, _D, _D, _P]),
    "est_separable_derivatives": (_I, [_I, _I, _P, _D, _D, _P]),
    "est_init": (_I, [_P, _P]),
    "est_reset": (None, [_P]),
    "est_update": (_I, [_P, _P, _P, _P]),
    "est_update_outputs": (_I, [_P, _P, _P, _P, _P]),
    "est_outputs": (None, [_P, _P]),
    "est_output_size": (_I, [_P]),
    "est_stiffness": (_D, [_P]),
    "est_update_packed": (_I, [_P, _P]),
    "est_update_packed_sensor": (_I, [_P, _P]),
    "est_run": (_I, [_P, c_long, _P, _P, _P, _P, _P, _P, _P, _P]),
    "est_run_pair": (_I, [_P, _P, c_long, _P, _P, _P, _P, _P, _P, _P]),
    "est_run_group": (_I, [_P, _P, _I, c_long, _P, _P, _P, _P, _P, _P]),
}
# the io buffer of est_update_packed: z, tau, tau_e_sensor, then the outputs (EST_IO_* of estimator.h)
IO_Z, IO_TAU, IO_SENSOR = 0, MAX_CHANNELS, 2 * MAX_CHANNELS
IO_OUT = 2 * MAX_CHANNELS + MAX_TRANSMISSIONS
IO_SIZE = IO_OUT + 1 + 5 * MAX_TRANSMISSIONS + 2 * MAX_CHANNELS

# ------------------------------------------------------------------------------------ build and load


def library_path() -> Path:
    """Where the estimator library of the current C source lives (built or not)."""
    return cached_library_path("estimator", SOURCE_DIR, SOURCES, FLAGS)


def load_library(rebuild: bool = False) -> ctypes.CDLL:
    """The compiled estimator: from the cache if intact, else (re)built; argtypes set once here."""
    try:
        handle = load_cached("estimator", SOURCE_DIR, SOURCES, "C stiffness estimator", rebuild, flags=FLAGS)
    except CompilerNotFound as exc:
        raise BuildError(f"C stiffness estimator: {exc}; set $CC, or use the Python "
                         "runtime.stiffness_estimation.StiffnessEstimator") from None
    if getattr(handle, "_configured", False):
        return handle
    for name, (restype, argtypes) in _SIGNATURES.items():
        fn = getattr(handle, name)
        fn.restype, fn.argtypes = restype, argtypes
    sizes = [(s.__name__, ctypes.sizeof(s)) for s in _STRUCTS] + [("EST_IO_OUT", IO_OUT), ("EST_IO_SIZE", IO_SIZE)]
    for i, (what, size) in enumerate(sizes):
        if handle.est_sizeof(i) != size:
            raise BuildError(f"C stiffness estimator: {what} is {size} in runtime/c_estimator.py but "
                             f"{handle.est_sizeof(i)} in estimator.h: update the struct mirrors (or the EST_MAX_* "
                             "sizes) to match the header")
    handle._configured = True
    return handle


def strerror(status: int) -> str:
    return load_library().est_strerror(status).decode()


def _check(owner: str, status: int, detail: str = "") -> None:
    if status:
        raise EstimatorError(f"{owner}: {strerror(status)}{detail}")


def check_orders(owner: str, n, m=1, serial: bool = True) -> int:
    """The orders n, m as the C estimator takes them (Python ints: n m cannot overflow), checked before any C
    call or allocation; returns the RLS size (n m, or n when not serial)."""
    for name, v in (("n", n), ("m", m)):
        if not (isinstance(v, int) and not isinstance(v, bool)):
            raise EstimatorError(f"{owner}: order {name} must be an integer >= 1, got {v!r}")
        if v < 1:
            raise EstimatorError(f"{owner}: order {name} must be >= 1, got {v!r}; the default is {name} = "
                                 f"{getattr(DEFAULT_SETTINGS, name)}")
    size = n * m if serial else n
    if size > MAX_PARAMS or m > MAX_PARAMS:
        what = f"n m = {n} * {m} = {n * m}" if serial else f"n = {n}, m = {m}"
        raise EstimatorError(f"{owner}: too many RLS parameters: {what}, the C estimator takes 1 .. {MAX_PARAMS} "
                             "(EST_MAX_PARAMS in estimator.h, n m for a serial VSA); lower n (or m), or use the "
                             "Python runtime.stiffness_estimation.StiffnessEstimator, which has no size limit")
    return size


def _check_range(owner: str, what: str, value: int, lo: int, hi: int, fix: str) -> None:
    if not (isinstance(value, int) and lo <= value <= hi):
        raise EstimatorError(f"{owner}: {what} must be in {lo} .. {hi}, got {value!r}; {fix}")


def _doubles(a, size: int, owner: str, what: str) -> np.ndarray:
    arr = np.ascontiguousarray(a, dtype=float).reshape(-1)
    if arr.size != size:
        raise EstimatorError(f"{owner}: {what} must have {size} entries, got {arr.size}")
    return arr


# ---------------------------------------------------------------------------------- building blocks


class CKalmanFilter:
    """The MKKF (9.6)-(9.8) in C, one est_mkkf per channel; the API of estimation.KinematicKalmanFilter."""

    def __init__(self, period: float, counts_per_rev, *, V_a: float = 1e2, V_max: float = 1e-5,
                 V_min: float = 1e-7, alpha: float = 6.0) -> None:
        self.lib = load_library()
        counts = np.atleast_1d(np.asarray(counts_per_rev, dtype=float))
        self.ch = (_Mkkf * counts.size)()
        for i, n in enumerate(counts):
            _check("CKalmanFilter", self.lib.est_mkkf_init(ctypes.addressof(self.ch[i]), period, n, V_a, V_max,
                                                           V_min, alpha),
                   f" (period={period!r}, counts={n!r}, V_a={V_a!r}, V_max={V_max!r}, V_min={V_min!r}, "
                   f"alpha={alpha!r})")

    def _ptr(self, i: int) -> int:
        return ctypes.addressof(self.ch[i])

    def reset(self, position, velocity=0.0) -> None:
        pos = np.broadcast_to(np.asarray(position, dtype=float), (len(self.ch),))
        vel = np.broadcast_to(np.asarray(velocity, dtype=float), (len(self.ch),))
        for i in range(len(self.ch)):
            self.lib.est_mkkf_reset(self._ptr(i), pos[i], vel[i])

    def variance(self, speed) -> np.ndarray:
        s = np.broadcast_to(np.asarray(speed, dtype=float), (len(self.ch),))
        return np.array([self.lib.est_mkkf_variance(self._ptr(i), s[i]) for i in range(len(self.ch))])

    def update(self, z) -> tuple[np.ndarray, np.ndarray]:
        z = np.broadcast_to(np.asarray(z, dtype=float), (len(self.ch),))
        if not np.all(np.isfinite(z)):  # all channels or none
            raise EstimatorError(f"CKalmanFilter: {strerror(ERR_Z)}: z = {z.tolist()!r}")
        saved = bytes(self.ch)
        for i in range(len(self.ch)):
            status = self.lib.est_mkkf_update(self._ptr(i), z[i], None, None)
            if status:  # all channels or none: the channels before it back as they were
                ctypes.memmove(self.ch, saved, len(saved))
                _check("CKalmanFilter", status, f": z = {z.tolist()!r}")
        return self.position, self.velocity

    @property
    def position(self) -> np.ndarray:
        return np.array([c.x for c in self.ch])

    @property
    def velocity(self) -> np.ndarray:
        return np.array([c.v for c in self.ch])

    @property
    def covariance(self) -> np.ndarray:
        """(channels, 3): p11, p12, p22."""
        return np.array([(c.p11, c.p12, c.p22) for c in self.ch])


class CFlexibilityResidual:
    """The first-order residual (9.3) in C; the API of estimation.FlexibilityResidual."""

    def __init__(self, B: float, D: float, K_I: float, period: float, *, hold: bool = False) -> None:
        self.lib, self.s = load_library(), _Residual1()
        _check("CFlexibilityResidual", self.lib.est_residual1_init(ctypes.addressof(self.s), B, D, K_I, period,
                                                                   int(bool(hold))),
               f" (B={B!r}, D={D!r}, K_I={K_I!r}, period={period!r})")

    def reset(self) -> None:
        self.lib.est_residual1_reset(ctypes.addressof(self.s))

    def update(self, tau: float, theta: float, dtheta: float) -> float:
        _check("CFlexibilityResidual", self.lib.est_residual1_update(ctypes.addressof(self.s), tau, theta, dtheta,
                                                                     None),
               f": (tau, theta, dtheta) = ({tau!r}, {theta!r}, {dtheta!r})")
        return self.s.value

    @property
    def value(self) -> float:
        return self.s.value


class CSecondOrderResidual:
    """The second-order residual (9.4)-(9.5) in C; the API of estimation.SecondOrderResidual."""

    def __init__(self, B: float, D: float, K_1: float, K_2: float, period: float) -> None:
        self.lib, self.s = load_library(), _Residual2()
        _check("CSecondOrderResidual", self.lib.est_residual2_init(ctypes.addressof(self.s), B, D, K_1, K_2, period),
               f" (B={B!r}, D={D!r}, K_1={K_1!r}, K_2={K_2!r}, period={period!r})")

    def reset(self) -> None:
        self.lib.est_residual2_reset(ctypes.addressof(self.s))

    def update(self, tau: float, theta: float) -> float:
        _check("CSecondOrderResidual", self.lib.est_residual2_update(ctypes.addressof(self.s), tau, theta, None),
               f": (tau, theta) = ({tau!r}, {theta!r})")
        return self.s.value

    @property
    def value(self) -> float:
        return self.s.value


class CRLS:
    """RLS (9.11) with the stability factor (9.26)-(9.28) in C; the API of estimation.RLS (alpha0 = 0)."""

    def __init__(self, n: int, P0, *, c: float = 1.0, factor: float | None = None) -> None:
        check_orders("CRLS", n)
        self.lib, self.s, self.n = load_library(), _Rls(), n
        P = np.asarray(P0, dtype=float)
        use, f = (0, 1.0) if factor is None else (1, float(factor))
        if P.ndim == 0:
            status = self.lib.est_rls_init(ctypes.addressof(self.s), n, float(P), float(c), use, f)
        else:
            if P.shape != (n, n):
                raise EstimatorError(f"CRLS: P(0) must be a positive scalar or a symmetric ({n}, {n}) matrix, "
                                     f"got shape {P.shape}")
            P = np.ascontiguousarray(P)
            status = self.lib.est_rls_init_matrix(ctypes.addressof(self.s), n, P.ctypes.data, float(c), use, f)
        _check("CRLS", status, f" (n={n!r}, c={c!r}, factor={factor!r})")
        self._F = np.zeros(n)

    def reset(self) -> None:
        self.lib.est_rls_reset(ctypes.addressof(self.s))

    def update(self, F, y: float) -> np.ndarray:
        """One sample; a non-finite F, y or result (a new alpha, P or a(k), e.g. for F = 1e200) raises
        EstimatorError and leaves alpha, P and a exactly as they were."""
        self._F[:] = _doubles(F, self.n, "CRLS", "the regressor F")
        status = self.lib.est_rls_update(ctypes.addressof(self.s), self._F.ctypes.data, float(y))
        if status == ERR_Z:
            raise EstimatorError(f"CRLS: non-finite regressor F = {self._F.tolist()!r}; alpha and P are left as they "
                                 "were")
        _check("CRLS", status, f": F = {self._F.tolist()!r}, y = {y!r}")
        return self.alpha

    @property
    def alpha(self) -> np.ndarray:
        return np.array(self.s.alpha[: self.n])

    @property
    def P(self) -> np.ndarray:
        return np.array(self.s.P[: self.n * self.n]).reshape(self.n, self.n)

    @property
    def a(self) -> float:
        return self.s.a


def _basis(owner: str, n: int, m: int, size: int, coef=None):
    check_orders(owner, n, m)  # before anything of size n m is allocated
    c = None if coef is None else _doubles(coef, size, owner, "the parameter vector")
    return c, np.zeros(size)


def odd_regressor(n: int, phi: float) -> np.ndarray:
    """(phi, phi^3, ..., phi^(2n-1)) (9.14), in C; EstimatorError for a non-finite phi or result."""
    _, F = _basis("odd_regressor", n, 1, n)
    _check("odd_regressor", load_library().est_odd_regressor(n, phi, F.ctypes.data), f" (n={n!r})")
    return F


def odd_derivatives(n: int, alpha, phi: float) -> np.ndarray:
    """(tau_e, sigma, dsigma/dphi, d2sigma/dphi2) of the odd polynomial (9.15)-(9.16), (9.35)-(9.38), in C."""
    a, _ = _basis("odd_derivatives", n, 1, n, alpha)
    out = np.zeros(4)
    _check("odd_derivatives", load_library().est_odd_derivatives(n, a.ctypes.data, phi, out.ctypes.data),
           f" (n={n!r})")
    return out


def separable_regressor(n: int, m: int, theta_c: float, phi: float) -> np.ndarray:
    """kron((1, theta_c, ..., theta_c^(m-1)), (phi, ..., phi^(2n-1))) (9.23), in C."""
    _, F = _basis("separable_regressor", n, m, n * m)
    _check("separable_regressor", load_library().est_separable_regressor(n, m, theta_c, phi, F.ctypes.data),
           f" (n={n!r}, m={m!r})")
    return F


def separable_derivatives(n: int, m: int, eta, theta_c: float, phi: float) -> np.ndarray:
    """(tau_e, sigma, dsigma/dphi, d2sigma/dphi2) of the separable basis (9.22), (9.24), in C."""
    e, _ = _basis("separable_derivatives", n, m, n * m, eta)
    out = np.zeros(4)
    _check("separable_derivatives", load_library().est_separable_derivatives(n, m, e.ctypes.data, theta_c, phi,
                                                                             out.ctypes.data),
           f" (n={n!r}, m={m!r})")
    return out


# ------------------------------------------------------------------------------------ the estimator

DEFAULT_SETTINGS = EstimatorSettings()
_CONFIG_FIELDS = {  # est_init status -> the EstimatorSettings field it names
    10: "period", 11: "K_I", 12: "n", 13: "m", 14: "n", 15: "P0", 16: "c", 17: "factor", 18: "V_a", 19: "V_max",
    20: "V_min", 21: "V_min", 22: "alpha",
}


class CStiffnessEstimator:
    """The estimator of stiffness_estimation.StiffnessEstimator, in C: update(z, tau, tau_e_sensor=None) per
    sample, or run(Z, TAU, TAU_E) over a recording; then .stiffness, .transmissions(), .state, .residual.

    Modes "residual" and "sensor". tau: the model's motor torques (INPUT order); transmission i uses tau[i],
    as in the Python estimator. A non-finite input, or finite inputs whose filter, residual, regressor, RLS or
    stiffness result is not finite (an absurd reading such as theta1 = -1e40), raises EstimatorError naming the
    block and the inputs and leaves the state exactly as it was. Settings outside the C sizes (n, m,
    EST_MAX_PARAMS) are refused in Python before any C call.
    """

    def __init__(self, fns, counts_per_rev: dict[str, int], settings: EstimatorSettings = DEFAULT_SETTINGS,
                 mode: str = "residual", p: dict | None = None) -> None:
        mod = fns.module
        self.fns, self.mode, self.settings, self.p = fns, mode, settings, p
        self.name = name = mod.MODEL
        check_model(mod, mode)
        if mode == "model":
            raise EstimatorError(f"{name}: mode 'model' feeds the RLS the model's flexibility torque at the filtered "
                                 "state, which the C estimator does not evaluate; use the Python "
                                 "runtime.stiffness_estimation.StiffnessEstimator for MODEL mode, or mode 'sensor' "
                                 "or 'residual' here")
        nq = len(mod.STATE) // 2
        self.positions = tuple(mod.STATE[:nq])
        missing = [s for s in self.positions if s not in counts_per_rev]
        if missing:
            raise EstimatorError(f"{name}: counts_per_rev needs every position encoder "
                                 f"({', '.join(self.positions)}); missing {', '.join(missing)}")
        s = settings
        self.serial = mod.TYPOLOGY == "serial"
        check_orders(f"{name}: EstimatorSettings", s.n, s.m, self.serial)
        unknown = [k for k in (p or {}) if k not in mod.PARAMS]
        if unknown:
            raise EstimatorError(f"{name}: unknown parameter(s) {', '.join(map(repr, unknown))}; known parameters: "
                                 f"{', '.join(mod.PARAMS)}")
        params = {**mod.PARAMS, **(p or {})}
        self.motors = [self.positions.index(m) for m in mod.DEFLECTIONS.values()]
        # every size and index of est_config in range before C sees it (C checks them again, without overflow)
        _check_range(name, "the number of encoder channels", nq, 2, MAX_CHANNELS, "the C estimator takes the link "
                     "and up to three motor encoders (EST_MAX_CHANNELS)")
        _check_range(name, "the number of transmissions", len(self.motors), 1, 1 if self.serial else MAX_TRANSMISSIONS,
                     "the C estimator takes one or two (EST_MAX_TRANSMISSIONS), one for a serial VSA")
        for i, motor in enumerate(self.motors):
            _check_range(name, f"the motor channel of transmission {i}", motor, 1, nq - 1,
                         "channel 0 is the link q: check the model's DEFLECTIONS")
        if self.serial:
            _check_range(name, "the theta_c channel", self.positions.index("theta_c"), 1, nq - 1,
                         "channel 0 is the link q: check the model's STATE")
        cfg = _Config(period=s.period, K_I=s.K_I, n=s.n, m=s.m, P0=s.P0, c=s.c, use_factor=s.factor is not None,
                      factor=1.0 if s.factor is None else s.factor, V_a=s.V_a, V_max=s.V_max, V_min=s.V_min,
                      alpha=s.alpha, hold=int(bool(s.hold)), n_channels=nq, n_transmissions=len(self.motors),
                      link=0, serial=int(self.serial), theta_c=self.positions.index("theta_c") if self.serial else 0)
        for i, ch in enumerate(self.positions):
            cfg.counts[i] = counts_per_rev[ch]
        for i, motor in enumerate(mod.DEFLECTIONS.values()):
            B, D = mod.MOTORS[motor]
            cfg.motor[i], cfg.B[i], cfg.D[i] = self.motors[i], params[B], params[D]
        self.lib = load_library()
        self._st = _State()
        self._ptr = ctypes.addressof(self._st)
        status = self.lib.est_init(self._ptr, ctypes.addressof(cfg))
        if status:
            raise EstimatorError(self._config_error(status, cfg, mod))
        self.n_channels, self.n_transmissions = nq, len(self.motors)
        self.n_inputs = len(mod.INPUT)
        # one ctypes buffer per call (est_update_packed): inputs in, outputs out; numpy views for the getters
        self._io = (c_double * IO_SIZE)()
        self._io_np = np.ctypeslib.as_array(self._io)
        self._out = self._io_np[IO_OUT: IO_OUT + self.lib.est_output_size(self._ptr)]
        self._z_slots = slice(IO_Z, IO_Z + nq)
        self._tau_slots = slice(IO_TAU, IO_TAU + min(self.n_inputs, MAX_CHANNELS))
        self._te_slots = slice(IO_SENSOR, IO_SENSOR + self.n_transmissions)
        self._update_fn = self.lib.est_update_packed_sensor if mode == "sensor" else self.lib.est_update_packed
        self._update_args = (self._ptr, ctypes.addressof(self._io))
        self.lib.est_outputs(self._ptr, self._out.ctypes.data)

    def _config_error(self, status: int, cfg: _Config, mod) -> str:
        field = _CONFIG_FIELDS.get(status)
        if field is not None:
            return f"{self.name}: EstimatorSettings.{field} = {getattr(self.settings, field)!r}: {strerror(status)}"
        if status == 24:  # counts
            return (f"{self.name}: counts_per_rev = {[cfg.counts[i] for i in range(cfg.n_channels)]!r} "
                    f"({', '.join(self.positions)}): {strerror(status)}")
        if status in (27, 28):  # B, D
            params = {**mod.PARAMS, **(self.p or {})}
            names = dict.fromkeys(n for m in mod.DEFLECTIONS.values() for n in mod.MOTORS[m])
            values = ", ".join(f"{n} = {params[n]!r}" for n in names)
            return f"{self.name}: motor parameters {values} (inertia, damping): {strerror(status)}"
        return f"{self.name}: {strerror(status)}"

    # ----------------------------------------------------------------------------------- per sample

    def reset(self) -> None:
        """Residuals and RLS restart; the filters restart at the next reading."""
        self.lib.est_reset(self._ptr)
        self.lib.est_outputs(self._ptr, self._out.ctypes.data)

    def _copy_tau(self, tau) -> None:
        """Not exactly the model's torques: as the Python estimator, all of them checked, one per transmission used."""
        try:
            t = np.asarray(tau, dtype=float).reshape(-1)
        except (ValueError, TypeError):
            t = np.zeros(0)
        if t.size < self.n_transmissions:
            raise EstimatorError(f"{self.name}: tau must hold the motor torques ({', '.join(self.fns.module.INPUT)}), "
                                 f"at least one per transmission; got {tau!r}")
        if not np.all(np.isfinite(t)):
            raise EstimatorError(f"{self.name}: non-finite motor torque tau = {t.tolist()!r}; the estimator state is "
                                 "left as it was: check the sensor or the signal feeding it")
        used = t[: self.n_transmissions].tolist()
        self._io[IO_TAU: IO_TAU + MAX_CHANNELS] = used + [0.0] * (MAX_CHANNELS - len(used))

    def update(self, z, tau, tau_e_sensor=None) -> float:
        """z: encoder positions (state order); tau: motor torques; tau_e_sensor: one torque-sensor reading per
        transmission (SENSOR mode, ignored otherwise). Returns the device-stiffness estimate."""
        io = self._io
        try:
            io[self._z_slots] = z
        except (ValueError, TypeError):
            raise EstimatorError(f"{self.name}: z must hold one encoder position per channel "
                                 f"({', '.join(self.positions)}); got {z!r}") from None
        try:
            io[self._tau_slots] = tau
        except (ValueError, TypeError):
            self._copy_tau(tau)
        if self.mode == "sensor":
            if tau_e_sensor is None:
                raise EstimatorError(f"{self.name}: SENSOR mode needs tau_e_sensor, one reading per transmission")
            try:
                io[self._te_slots] = tau_e_sensor
            except (ValueError, TypeError):
                raise EstimatorError(f"{self.name}: tau_e_sensor must hold one reading per transmission "
                                     f"({self.n_transmissions}); got {tau_e_sensor!r}") from None
        status = self._update_fn(*self._update_args)
        if status:
            v = self._io_np
            raise EstimatorError(self._input_error(status, v[self._z_slots], v[self._tau_slots], v[self._te_slots]))
        return io[IO_OUT]

    def _input_error(self, status: int, z, tau, te, where: str = "") -> str:
        mod = self.fns.module
        if status in NONFINITE_BLOCKS:  # finite inputs, non-finite result: the block, then the inputs
            inputs = (f"z = ({', '.join(f'{n}={v!r}' for n, v in zip(self.positions, z.tolist()))}), tau = "
                      f"({', '.join(f'{n}={v!r}' for n, v in zip(mod.INPUT, tau.tolist()))})")
            if self.mode == "sensor":
                inputs += f", tau_e_sensor = {te.tolist()!r}"
            return (f"{self.name}{where}: the {NONFINITE_BLOCKS[status]} refused the sample {inputs}: "
                    f"{strerror(status)}; check the encoder and torque signals, or reset()")
        if status == ERR_Z:
            what = f"encoder reading z = ({', '.join(f'{n}={v!r}' for n, v in zip(self.positions, z.tolist()))})"
        elif status == ERR_TAU:
            what = (f"motor torque tau = ({', '.join(f'{n}={v!r}' for n, v in zip(mod.INPUT, tau.tolist()))})")
        elif status == ERR_SENSOR:
            what = f"torque-sensor reading tau_e_sensor = {te.tolist()!r}"
        else:
            return f"{self.name}{where}: {strerror(status)}"
        return (f"{self.name}{where}: non-finite {what}; the estimator state is left as it was: check the sensor "
                "or the signal feeding it")

    # -------------------------------------------------------------------------------------- getters

    @property
    def stiffness(self) -> float:
        return self._io[IO_OUT]

    def transmissions(self) -> np.ndarray:
        """Per transmission (tau_e, sigma, d sigma/d phi, d^2 sigma/d phi^2) from the current estimate."""
        return self._out[1: 1 + 4 * self.n_transmissions].reshape(self.n_transmissions, 4).copy()

    @property
    def state(self) -> np.ndarray:
        """Filtered (positions, velocities) in STATE order (a copy)."""
        k = 1 + 4 * self.n_transmissions
        return self._out[k: k + 2 * self.n_channels].copy()

    @property
    def residual(self) -> np.ndarray:
        k = 1 + 4 * self.n_transmissions + 2 * self.n_channels
        return self._out[k: k + self.n_transmissions].copy()

    def deflections(self) -> np.ndarray:
        x = self.state
        return np.array([x[0] - x[i] for i in self.motors])

    @property
    def alpha(self) -> list[np.ndarray]:
        """The RLS parameters: one vector per transmission (serial: one, in the order of (9.23))."""
        size = self._st.size
        return [np.array(self._st.rls[i].alpha[:size]) for i in range(self._st.n_rls)]

    # ------------------------------------------------------------------------------------------ batch

    def run(self, Z, TAU, TAU_E=None) -> dict[str, np.ndarray]:
        """N samples in one C call, continuing from the current state (as N update() calls). Z: (N, channels);
        TAU: (N, >= transmissions) motor torques; TAU_E: (N, transmissions) in SENSOR mode. Returns stiffness
        (N,), transmissions (N, transmissions, 4), state (N, 2 channels), residual (N, transmissions). A sample
        with a non-finite input or result raises EstimatorError with .step (its index) and .result (the rows
        before it); the state is then as after the sample before it, and no NaN row is returned."""
        Z = np.ascontiguousarray(Z, dtype=float)
        if Z.ndim != 2 or Z.shape[1] != self.n_channels:
            raise EstimatorError(f"{self.name}: Z must have shape (N, {self.n_channels}), columns "
                                 f"({', '.join(self.positions)}); got {Z.shape}")
        N, ntr = Z.shape[0], self.n_transmissions
        TAU = np.asarray(TAU, dtype=float)
        if TAU.ndim == 1 and ntr == 1:
            TAU = TAU[:, None]
        if TAU.ndim != 2 or TAU.shape[0] != N or TAU.shape[1] < ntr:
            raise EstimatorError(f"{self.name}: TAU must have shape (N, {self.n_inputs}) = ({N}, {self.n_inputs}), "
                                 f"columns ({', '.join(self.fns.module.INPUT)}); got {TAU.shape}")
        TAU = np.ascontiguousarray(TAU[:, :ntr])
        te_ptr = None
        if self.mode == "sensor":
            if TAU_E is None:
                raise EstimatorError(f"{self.name}: SENSOR mode needs TAU_E, shape (N, {ntr})")
            TAU_E = np.ascontiguousarray(TAU_E, dtype=float)
            if TAU_E.ndim == 1 and ntr == 1:
                TAU_E = TAU_E[:, None]
            if TAU_E.shape != (N, ntr):
                raise EstimatorError(f"{self.name}: TAU_E must have shape ({N}, {ntr}), got {TAU_E.shape}")
            te_ptr = TAU_E.ctypes.data
        res = {"stiffness": np.full(N, np.nan), "transmissions": np.full((N, ntr, 4), np.nan),
               "state": np.full((N, 2 * self.n_channels), np.nan), "residual": np.full((N, ntr), np.nan)}
        done = c_long(0)
        status = self.lib.est_run(self._ptr, N, Z.ctypes.data, TAU.ctypes.data, te_ptr, res["stiffness"].ctypes.data,
                                  res["transmissions"].ctypes.data, res["state"].ctypes.data,
                                  res["residual"].ctypes.data, ctypes.addressof(done))
        self.lib.est_outputs(self._ptr, self._out.ctypes.data)
        if status:
            k = done.value
            te = TAU_E[k] if te_ptr is not None else np.zeros(ntr)
            err = EstimatorError(self._input_error(status, Z[k], TAU[k], te, where=f".run sample {k}"))
            err.step, err.result = k, {key: v[:k] for key, v in res.items()}
            raise err
        return res


# ------------------------------------------------------------------------------------ the compiled loop

LOOP_SOURCES = ("estimation_loop.c",)


def loop_library() -> ctypes.CDLL:
    """runtime/c/estimation_loop.c, compiled into the cache of the generated models on first use."""
    try:
        lib = load_cached("estimation_loop", SOURCE_DIR, LOOP_SOURCES, "the compiled estimation loop")
    except CompilerNotFound as exc:
        raise BuildError(f"the compiled estimation loop: {exc}; set $CC, or run the Python loop "
                         "(runtime.scenarios.estimation.motion, measure and CStiffnessEstimator.run)") from None
    if not getattr(lib, "_configured", False):
        lib.el_plant.restype = c_int
        lib.el_plant.argtypes = [c_void_p, c_int, c_int, c_long, c_void_p, c_double, c_int, c_void_p, c_void_p,
                                 c_void_p]
        lib.el_runs.restype = c_long
        lib.el_runs.argtypes = [c_void_p, c_long, c_long, c_int, c_int, c_int] + [c_void_p] * 15
        lib._configured = True
    return lib


def plant_run(fns, x0, inputs, period: float, substeps: int, p=None) -> np.ndarray:
    """The states (N, nx) of simulate(fns, (N - 1) period, x0, u_k = inputs[k], mode="sampled", period,
    substeps, p=p) in one C call: inputs (N, nu) are held over each period (the last row is never applied).
    Raises EvaluationError (a failing rk4: its time and state) or ModelInputError."""
    from generated import _support

    from .collision import c_array

    mod = fns.module
    name, nx, nu = mod.MODEL, len(mod.STATE), len(mod.INPUT)
    U = np.ascontiguousarray(inputs, dtype=float)
    if U.ndim != 2 or U.shape[1] != nu or len(U) < 1:
        raise mod.ModelInputError(f"{name}: inputs must be (N, {nu}) rows ({', '.join(mod.INPUT)}), got {U.shape}")
    if not np.all(np.isfinite(U)):
        k = int(np.flatnonzero(~np.all(np.isfinite(U), axis=1))[0])
        raise mod.ModelInputError(f"{name}: inputs row {k} (t = {k * period:.6g} s) is not finite: "
                                  f"{U[k].tolist()!r}; give finite torques [N m]")
    if not (isinstance(substeps, (int, np.integer)) and substeps >= 1) or not period > 0:
        raise mod.ModelInputError(f"{name}: period must be > 0 s and substeps an integer >= 1, got {period!r}, "
                                  f"{substeps!r}")
    pv = fns.param_vector() if p is None else fns.parameters.checked(p)
    N = len(U)
    X = np.full((N, nx), np.nan)
    X[0] = np.asarray(x0, dtype=float)
    fix = "call runtime.c_estimator.plant_run"
    failed = c_long(-1)
    status = loop_library().el_plant(ctypes.cast(getattr(_support.load_library(mod), f"{name}_rk4"), c_void_p).value,
                                     nx, nu, N - 1, c_array(name, "inputs", U, (N, nu), fix=fix).ctypes.data,
                                     period / substeps, int(substeps),
                                     c_array(name, "p", np.ascontiguousarray(pv, dtype=float), (len(mod.PARAMS),),
                                             fix=fix).ctypes.data,
                                     c_array(name, "X", X, (N, nx), fix=fix).ctypes.data, ctypes.addressof(failed))
    if status:
        k = failed.value
        raise mod.EvaluationError(f"{name}: simulation stopped at t = {k * period:.6g} s, state "
                                  f"({', '.join(f'{s}={v:.6g}' for s, v in zip(mod.STATE, X[max(k, 0)]))}): rk4 "
                                  f"failed (status {status})")
    return X


def estimation_runs(fns, motion: tuple, counts, settings, tau_noise, sensor_noise, shift=None) -> dict:
    """Rows of the chapter-9 measurement and estimation along one true motion (time, states, inputs, stiffness,
    flexibility torques: runtime.scenarios.estimation.motion) in one C call: per row, encoders of counts[i]
    ({position: counts per revolution}; a position not named is read exactly), the commanded torques plus
    tau_noise[i] (N, nu), the torque sensor flexibility + sensor_noise[i] (N, transmissions), the encoder zero
    moved by shift[i] (nx / 2 angles, default 0), then CStiffnessEstimator(fns, counts[i], settings[i], mode).run
    for mode "residual" and "sensor". Equal to measure() and the two run() calls to rounding. Returns
    {"residual": (rows, N), "sensor": (rows, N), "errors": [per row, "" where both ran]}."""
    from .collision import c_array

    mod = fns.module
    name = mod.MODEL
    time, X, U, _, flex = motion
    N, nx, nu, nq = len(time), len(mod.STATE), len(mod.INPUT), len(mod.STATE) // 2
    rows = len(counts)
    ntr = flex.shape[1] if np.ndim(flex) == 2 else 0
    if len(settings) != rows:
        raise EstimatorError(f"{name}: settings must hold one EstimatorSettings per row ({rows}), got {len(settings)}")
    fix = "pass the motion of runtime.scenarios.estimation.motion"
    X = c_array(name, "the motion's states", np.ascontiguousarray(X, dtype=float), (N, nx), fix=fix)
    U = c_array(name, "the motion's inputs", np.ascontiguousarray(U, dtype=float), (N, nu), fix=fix)
    flex = c_array(name, "the motion's flexibility torques", np.ascontiguousarray(flex, dtype=float), (N, ntr),
                   fix=fix)
    res = np.zeros((rows, nq))
    for i, c in enumerate(counts):
        if unknown := [k for k in c if k not in mod.STATE[:nq]]:
            raise EstimatorError(f"{name}: counts row {i} names {', '.join(unknown)}, not a position "
                                 f"({', '.join(mod.STATE[:nq])})")
        if bad := {k: v for k, v in c.items() if not (isinstance(v, (int, np.integer)) and v >= 1)}:
            raise EstimatorError(f"{name}: counts row {i}: counts per revolution must be integers >= 1, got {bad!r}")
        res[i] = [2 * math.pi / c[s] if s in c else 0.0 for s in mod.STATE[:nq]]
    sh = np.zeros((rows, nq)) if shift is None else np.ascontiguousarray(shift, dtype=float)
    est = [(CStiffnessEstimator(fns, counts[i], settings[i], mode="residual"),
            CStiffnessEstimator(fns, counts[i], settings[i], mode="sensor")) for i in range(rows)]
    if est and est[0][0].n_transmissions != ntr:
        raise EstimatorError(f"{name}: the motion has {ntr} flexibility torques, the estimator "
                             f"{est[0][0].n_transmissions} transmissions")
    ptr = (c_void_p * max(rows, 1))
    residual = ptr(*[e[0]._ptr for e in est])
    sensor = ptr(*[e[1]._ptr for e in est])
    ins = [c_array(name, "the encoder resolutions", res, (rows, nq), fix="give counts as one dict per row"),
           c_array(name, "shift", sh, (rows, nq), fix=f"give shift as (rows, {nq}) angles [rad]"),
           c_array(name, "tau_noise", np.asarray(tau_noise, dtype=float), (rows, N, nu),
                   fix=f"give tau_noise as a C-contiguous float64 (rows, N, {nu}) array"),
           c_array(name, "sensor_noise", np.asarray(sensor_noise, dtype=float), (rows, N, ntr),
                   fix=f"give sensor_noise as a C-contiguous float64 (rows, N, {ntr}) array")]
    Z, TAU, TE = np.zeros((N, nq)), np.zeros((rows, N, ntr)), np.zeros((rows, N, ntr))
    stiffness = np.full((rows, 2, N), np.nan)
    status = np.zeros((rows, 2), dtype=np.dtype(c_int))
    done = np.zeros((rows, 2), dtype=np.dtype(c_long))
    lib = loop_library()
    if lib.el_runs(ctypes.cast(load_library().est_run_group, c_void_p).value, rows, N, nx, nu, ntr, X.ctypes.data,
                   U.ctypes.data, flex.ctypes.data, *(a.ctypes.data for a in ins), ctypes.addressof(residual),
                   ctypes.addressof(sensor), Z.ctypes.data, TAU.ctypes.data, TE.ctypes.data, stiffness.ctypes.data,
                   status.ctypes.data, done.ctypes.data) < 0:
        raise EstimatorError(f"{name}: the compiled estimation loop refused the sizes (nx {nx}, nu {nu}, "
                             f"transmissions {ntr}, N {N})")
    errors = []
    for i in range(rows):
        why = ""
        for m in range(2):  # RESIDUAL, then SENSOR
            if status[i, m] and not why:
                k = int(done[i, m])
                z = np.floor((X[k, :nq] + sh[i]) / np.where(res[i] > 0, res[i], 1.0)) * res[i]
                z = np.where(res[i] > 0, z, X[k, :nq] + sh[i]) - sh[i]
                why = est[i][m]._input_error(int(status[i, m]), z, U[k, :ntr] + tau_noise[i][k, :ntr],
                                             flex[k] + sensor_noise[i][k], where=f".run sample {k}")
        errors.append(why)
    return {"residual": stiffness[:, 0], "sensor": stiffness[:, 1], "errors": errors}
