"""Chapter 9 scenarios (Sect. 9.6-9.7): open-loop sinusoids, realistic measurements, the stiffness
estimated in the three modes MODEL, SENSOR and RESIDUAL (9.31), scored by MSE and MSREP (9.32)-(9.33)."""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

import generated

from ..estimation import mse_msrep
from ..progress import track
from ..c_estimator import CStiffnessEstimator
from ..controllers import FeedbackLinearization, holding_torques
from ..estimated_fbl import EstimatedFBL
from ..references import Logistic, StiffWhenSlow
from ..sensors import Sensors
from ..simulate import SimulationError, simulate, with_unit
from ..stiffness_estimation import MODES, EstimatorSettings, StiffnessEstimator


@dataclass(frozen=True)
class Measurement:
    """Encoders (counts/rev per position state, floor to the last count) and zero-mean Gaussian noise on
    the commanded motor torques (9.29) and on a simulated torque sensor per transmission (9.30)."""

    counts_per_rev: dict
    torque_noise: float
    sensor_noise: float
    seed: int = 0
    encoder_offset: float = 0.0  # the encoders' zero, in counts: where the floor steps fall (vsa2_encoder_offsets)


@dataclass(frozen=True)
class Case:
    model: str
    duration: float
    x0: tuple
    amplitudes: tuple  # motor torque amplitudes [N m]
    frequencies: tuple  # [rad/s]
    measurement: Measurement
    settings: EstimatorSettings
    p: dict = field(default_factory=dict)
    window: float = 5.0  # MSE/MSREP over t >= window: after the learning phase
    substeps: int = 10
    hold: bool = False  # add the torques that hold x0 at rest (the co-contraction of a pre-loaded start)


def _vsa2() -> Case:
    # Sect. 9.6 [T]: T = 1 ms, K_I = 300, n = 4, P(0) = 1e6 I, c = 1e-5, alpha = 6, V_max = 1e-5; noise [A].
    # Encoders 4096 counts [O: printed 4059; vsa2_estimation_printed runs it, the same MSREP within 1.2 %].
    # Excitation [O: printed u_i = 10 sin(0.1 pi t), 10 sin(0.2 pi t) N mm from rest at 0; run by
    # vsa2_estimation_printed]: from phi = 0 it moves the stiffness 1.1 % (0.2813-0.2844 N m/rad) and a constant
    # beats every estimator, against the thesis' "significant" deformations. Here the motors start pre-loaded at
    # phi1 = -phi2 = 0.8 rad (the nominal co-contraction, 1.35 N m/rad) with the torques that hold it, plus
    # 50 N mm sinusoids at the thesis frequencies: sigma moves 0.99-1.78 N m/rad (80 %) over [5, 20] s,
    # |phi_i| <= 0.87 rad, inside the four-bar stops (1.2165 rad).
    enc = dict.fromkeys(("q", "theta1", "theta2"), 4096)
    return Case("vsa2", 20.0, (0.0, -0.8, 0.8, 0.0, 0.0, 0.0), (5e-2, 5e-2), (0.1 * math.pi, 0.2 * math.pi),
                Measurement(enc, torque_noise=1e-4, sensor_noise=5e-4), EstimatorSettings(), hold=True)


def _awas() -> Case:
    # Sect. 9.6: u = 0.3 sin(0.2 pi t) N m, r(0) = 70 mm, theta_c encoder 1024 counts [T]; q and theta
    # encoders 4096 [A]; K_I = 300, n = 6, m = 3 [T]; P(0), c as for the VSA-II [A]; g0 = 0 [A].
    # u_c = 12 sin(0.2 pi t) N mm [O: printed 8 sin(0.2 pi t) "N m"; awas_estimation_printed runs 8 N mm]: 8 N m
    # would drive the lever out of its range within a second with the B_c, D_theta_c of parameters.md; read in
    # N mm like the VSA-II torques [unit A], it moves r from 70 to 62 mm and sigma by only 26 %. 12 N mm: r from
    # 70 to 58 mm, sigma 115-165 N m/rad (44 %) over [5, 20] s, the deflection still of order 1e-3 rad (the poor
    # excitation the section is about).
    b = generated.load("awas").module.PARAMS["b"]
    enc = {"q": 4096, "theta": 4096, "theta_c": 1024}
    return Case("awas", 20.0, (0.0, 0.0, 0.03 / b, 0.0, 0.0, 0.0), (0.3, 12e-3), (0.2 * math.pi, 0.2 * math.pi),
                Measurement(enc, torque_noise=3e-3, sensor_noise=3e-3), EstimatorSettings(n=6, m=3),
                p={"g0": 0.0})


CASES = {"vsa2": _vsa2, "awas": _awas}


@dataclass
class Record:
    """The true motion and what the sensors gave, at every sample."""

    time: np.ndarray
    states: np.ndarray
    inputs: np.ndarray
    stiffness: np.ndarray  # actual device stiffness
    flexibility: np.ndarray  # actual flexibility torque per transmission
    encoders: np.ndarray
    torques: np.ndarray  # noisy commanded torques (9.29)
    sensed: np.ndarray  # noisy torque sensor (9.30)


def motion(case: Case) -> tuple:
    """The true open-loop motion: sinusoids at 1 kHz (zero-order hold, RK4 substeps) on the holding torques of
    x0 if case.hold. (time, states, inputs, stiffness, flexibility torque per transmission)."""
    f = generated.load(case.model)
    amp, freq, p = np.array(case.amplitudes), np.array(case.frequencies), case.p or None
    bias = holding_torques(f, np.asarray(case.x0, dtype=float), p=p) if case.hold else 0.0
    run = simulate(f, case.duration, case.x0, lambda t, x: bias + amp * np.sin(freq * t), mode="sampled",
                   period=case.settings.period, substeps=case.substeps, p=p)
    X = run.states
    flex = f.batch("flexibility_torque", X, p=p)[:, :len(f.module.DEFLECTIONS)]
    return run.time, X, run.inputs, f.batch("stiffness", X, p=p), flex


def measure(model: str, true_motion: tuple, meas: Measurement) -> Record:
    """What the sensors give along a motion: encoders (floor to the last count), noisy commanded torques (9.29)
    and a noisy torque sensor per transmission (9.30), the noise drawn from meas.seed."""
    mod = generated.load(model).module
    time, X, U, sigma, flex = true_motion
    encoder = Sensors(counts_per_rev=meas.counts_per_rev).bind(mod.MODEL, mod.STATE)
    nq = X.shape[1] // 2
    shift = np.zeros(X.shape[1])  # the zero moved by encoder_offset counts: read x + shift, report it - shift
    shift[:nq] = [meas.encoder_offset * 2 * math.pi / meas.counts_per_rev[n] for n in mod.STATE[:nq]]
    rng = np.random.default_rng(meas.seed)
    return Record(time, X, U, sigma, flex, np.array([encoder(x + shift)[:nq] - shift[:nq] for x in X]),
                  U + rng.normal(0.0, meas.torque_noise, U.shape),
                  flex + rng.normal(0.0, meas.sensor_noise, flex.shape))


def record(case: Case) -> Record:
    """The motion of the case and the measurements of each sample."""
    return measure(case.model, motion(case), case.measurement)


@dataclass
class EstimationRun:
    """One record estimated in several modes: stiffness estimates, flexibility-torque fits, residuals."""

    case: Case
    record: Record
    estimates: dict  # mode -> (N,) stiffness estimate
    fits: dict  # mode -> (N, transmissions) fitted flexibility torque f(phi, alpha)
    residual: np.ndarray  # (N, transmissions) residual r_e (RESIDUAL mode)
    velocity: np.ndarray  # (N, positions) filtered velocities (RESIDUAL mode)
    positions: np.ndarray  # (N, positions) MKKF positions (RESIDUAL mode)
    info: dict = field(default_factory=dict)

    @property
    def positions_names(self) -> list[str]:
        return list(self.case.measurement.counts_per_rev)

    def deflections(self) -> tuple[np.ndarray, np.ndarray]:
        """(true, MKKF) deflections phi_i = q - theta_i per transmission, each (N, transmissions) (Fig. 9.2)."""
        ntr = self.record.flexibility.shape[1]
        X, P = self.record.states, self.positions
        return X[:, :1] - X[:, 1:1 + ntr], P[:, :1] - P[:, 1:1 + ntr]

    def total_flexibility(self) -> dict:
        """Fig. 9.3: the flexibility torques of the model's transmissions summed (the thesis' "total flexibility
        torque of the VSA-II transmissions"): true, torque sensor, residual and RLS fit (RESIDUAL mode), each (N,)."""
        rec = self.record
        fit = self.fits.get("residual", next(iter(self.fits.values())))
        return {"true": rec.flexibility.sum(1), "sensor": rec.sensed.sum(1), "residual": self.residual.sum(1),
                "fit": fit.sum(1)}

    def numerical_velocity(self) -> np.ndarray:
        """Backward difference of the encoder readings, (z(k) - z(k-1))/T, 0 at k = 0: what the MKKF replaces
        (Fig. 9.6)."""
        z = self.record.encoders
        return np.vstack([np.zeros((1, z.shape[1])), np.diff(z, axis=0) / self.case.settings.period])

    def scores(self, start: float | None = None) -> dict:
        """(9.32)-(9.33) per mode over t >= start (default: the scoring window, after the learning phase; 0 gives
        the thesis' sum from k = 0), and for "constant": the best constant estimate, the mean of the true
        stiffness over the same samples, the baseline an estimator has to beat."""
        w = self.record.time >= (self.case.window if start is None else start)
        actual = self.record.stiffness[w]
        out = {m: mse_msrep(actual, e[w]) for m, e in self.estimates.items()}
        out["constant"] = mse_msrep(actual, np.full_like(actual, actual.mean()))
        return out

    def metrics(self) -> dict:
        out = {"model": self.case.model, "window_s": [self.case.window, self.case.duration]}
        for suffix, start in (("", None), ("_from_0", 0.0)):
            for m, (mse, msrep) in self.scores(start).items():
                out[f"{m}_mse{suffix}"], out[f"{m}_msrep_percent{suffix}"] = mse, msrep
        out["constant_over_residual_msrep"] = out["constant_msrep_percent"] / out.get("residual_msrep_percent", np.nan)
        rec = self.record
        nq, ntr = rec.states.shape[1] // 2, rec.flexibility.shape[1]
        w = rec.time >= self.case.window
        out["deflection_max_rad"] = float(np.abs(rec.states[:, :1] - rec.states[:, 1:1 + ntr]).max())
        out["stiffness_range"] = [float(rec.stiffness.min()), float(rec.stiffness.max())]
        lo, hi = rec.stiffness[w].min(), rec.stiffness[w].max()
        out["stiffness_variation_percent"] = float(100 * (hi - lo) / lo)  # over the scoring window
        out["velocity_error_rms"] = float(np.sqrt(np.mean((self.velocity - rec.states[:, nq:]) ** 2)))
        # Fig. 9.6: the (first, principal) motor's velocity, backward difference of its encoder against the MKKF
        true = rec.states[:, nq + 1]
        mkkf = float(np.sqrt(np.mean((self.velocity[:, 1] - true) ** 2)))
        numerical = float(np.sqrt(np.mean((self.numerical_velocity()[:, 1] - true) ** 2)))
        out["motor_velocity_error_rms"], out["motor_numerical_velocity_error_rms"] = mkkf, numerical
        out["numerical_over_mkkf_velocity_error"] = numerical / mkkf
        # Fig. 9.7: the RLS fit f(phi_hat, alpha) is evaluated at the MKKF deflection, so it carries about sigma
        # times the deflection error, which the raw residual (from momenta and torques) does not; for the AwAS
        # (phi ~ 1e-3 rad, one 4096-count step 1.5e-3 rad) that makes the fit the worse of the two.
        phi, phi_hat = self.deflections()
        fit = self.fits.get("residual", next(iter(self.fits.values())))

        def rms(e):
            return float(np.sqrt(np.mean(e[w] ** 2)))

        out["fit_error_rms_Nm"] = rms(fit - rec.flexibility)
        total = self.total_flexibility()  # Fig. 9.3: summed over the transmissions
        out["total_fit_error_rms_Nm"] = rms(total["fit"] - total["true"])
        out["total_residual_error_rms_Nm"] = rms(total["residual"] - total["true"])
        out["total_sensor_error_rms_Nm"] = rms(total["sensor"] - total["true"])
        out["residual_error_rms_Nm"] = rms(self.residual - rec.flexibility)
        per_transmission = rec.stiffness[:, None] / ntr if ntr > 1 else rec.stiffness[:, None]
        out["fit_error_from_deflection_rms_Nm"] = rms(per_transmission * (phi_hat - phi))
        out["deflection_error_rms_rad"] = rms(phi_hat - phi)
        return {**out, **self.info}

    def write(self, folder: Path, plots: bool, title: str) -> tuple[dict, list[Path]]:
        rec = self.record
        cols = {"t": rec.time, "sigma": rec.stiffness}
        cols.update({f"sigma_{m}": e for m, e in self.estimates.items()})
        phi, phi_hat = self.deflections()
        for i in range(rec.flexibility.shape[1]):
            cols[f"tau_e{i + 1}"], cols[f"r_e{i + 1}"] = rec.flexibility[:, i], self.residual[:, i]
            cols[f"tau_e{i + 1}_sensor"] = rec.sensed[:, i]
            cols.update({f"tau_e{i + 1}_fit_{m}": fit[:, i] for m, fit in self.fits.items()})
            cols[f"phi{i + 1}"], cols[f"phi{i + 1}_mkkf"] = phi[:, i], phi_hat[:, i]
        if rec.flexibility.shape[1] > 1:  # Fig. 9.3: the total over the transmissions
            cols.update({("tau_e_total" if k == "true" else f"tau_e_total_{k}"): v
                         for k, v in self.total_flexibility().items()})
        nq, numerical = rec.states.shape[1] // 2, self.numerical_velocity()
        for j, name in enumerate(self.positions_names):
            cols[f"d{name}"], cols[f"d{name}_mkkf"] = rec.states[:, nq + j], self.velocity[:, j]
            cols[f"d{name}_numerical"] = numerical[:, j]
        with open(folder / "estimation.csv", "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow([with_unit(c) for c in cols])
            w.writerows(np.column_stack(list(cols.values())).tolist())
        paths = []
        if plots:
            from .figures import plot_estimation

            paths = plot_estimation(self, folder, title)
            if rec.flexibility.shape[1] > 1:
                paths += plot_total_flexibility(self, folder, title)
        return self.metrics(), paths


def plot_total_flexibility(run: EstimationRun, folder: Path, title: str = "") -> list[Path]:
    """Fig. 9.3: the total flexibility torque of the transmissions, true, torque sensor, residual and RLS fit
    (the figure layer's helpers, so the same fonts and sizes)."""
    from .figures import REFERENCE, _legend, axis_label, save, stacked

    tot, t = run.total_flexibility(), run.record.time
    fig, (a,) = stacked(1, title, height=2.4)
    a.plot(t, tot["sensor"], color="0.75", linewidth=0.5, label="torque sensor")
    a.plot(t, tot["residual"], linewidth=0.8, label="residual")
    a.plot(t, tot["fit"], label="RLS fit")
    a.plot(t, tot["true"], label="true", **REFERENCE)
    a.set_ylabel(axis_label("total flexibility torque", "tau_e"))
    _legend(a, ncol=2)
    return save(fig, folder, "flexibility_total")


def estimate(case: Case, rec: Record | None = None, modes=MODES) -> EstimationRun:
    """Run the estimator in each mode on the same record, in C (one call for the stream per mode). MODEL feeds
    the RLS the generated flexibility torque at the MKKF state (9.31); the MKKF does not depend on the mode, so
    it is the C SENSOR mode fed that torque at the state of a first pass: the Python StiffnessEstimator's MODEL
    mode to 1e-13, 200x faster (tested)."""
    f = generated.load(case.model)
    rec = rec if rec is not None else record(case)
    counts, nq, ntr, p = case.measurement.counts_per_rev, rec.encoders.shape[1], rec.flexibility.shape[1], case.p
    sig, fits, out = {}, {}, {}
    for m in sorted(modes, key=lambda m: m == "model"):  # MODEL last: it takes the MKKF state of another mode
        if m == "model":
            state = next(iter(out.values()))["state"] if out else CStiffnessEstimator(
                f, counts, case.settings, mode="residual", p=p or None).run(rec.encoders, rec.torques)["state"]
            fed = f.batch("flexibility_torque", state, p=p or None)[:, :ntr]
        res = CStiffnessEstimator(f, counts, case.settings, mode="sensor" if m == "model" else m, p=p or None).run(
            rec.encoders, rec.torques, rec.sensed if m == "sensor" else fed if m == "model" else None)
        sig[m], fits[m], out[m] = res["stiffness"], res["transmissions"][:, :, 0], res
    sig, fits = ({m: d[m] for m in modes} for d in (sig, fits))  # in the order asked
    main = out.get("residual", next(iter(out.values())))
    return EstimationRun(case, rec, sig, fits, main["residual"], main["state"][:, nq:], main["state"][:, :nq])


def vsa2_estimation() -> EstimationRun:
    """VSA-II stiffness estimation from encoders, pre-loaded motors and open-loop sinusoids, MODEL / SENSOR /
    RESIDUAL against the best constant (Figs. 9.2-9.4, Table 9.1)."""
    return estimate(_vsa2())


def awas_estimation() -> EstimationRun:
    """AwAS stiffness estimation, poor excitation (deflection ~ 1e-3 rad), r(0) = 70 mm, MODEL / SENSOR /
    RESIDUAL against the best constant (Figs. 9.5-9.8, Table 9.2)."""
    return estimate(_awas())


def _vsa2_variant(preload: bool, amplitude: float, counts: int = 4096) -> Case:
    """The VSA-II case with its excitation changed: pre-loaded (held at phi = +-0.8 rad) or from rest at 0, and
    sinusoids of `amplitude` N m at the thesis frequencies, on `counts`-count encoders."""
    base = _vsa2()
    meas = replace(base.measurement, counts_per_rev=dict.fromkeys(base.measurement.counts_per_rev, counts))
    x0 = base.x0 if preload else (0.0,) * 6
    return replace(base, x0=x0, hold=preload, amplitudes=(amplitude, amplitude), measurement=meas)


def _awas_printed() -> Case:
    """The AwAS case with the printed u_c = 8 sin(0.2 pi t), read in N mm [T, unit A]."""
    base = _awas()
    return replace(base, amplitudes=(base.amplitudes[0], 8e-3))


# Tables 9.1-9.2 as printed beside our excited cases; the VSA-II's two changes apart (pre-load, amplitude).
PRINTED = {
    "vsa2": {"printed (rest, 10 N mm, 4059 counts)": lambda: _vsa2_variant(False, 1e-2, 4059),
             "rest, 10 N mm": lambda: _vsa2_variant(False, 1e-2),
             "pre-load alone (+-0.8 rad, 10 N mm)": lambda: _vsa2_variant(True, 1e-2),
             "amplitude alone (rest, 50 N mm)": lambda: _vsa2_variant(False, 5e-2),
             "excited (pre-load + 50 N mm, the scenario)": _vsa2},
    "awas": {"printed (u_c = 8 N mm)": _awas_printed, "excited (u_c = 12 N mm, the scenario)": _awas},
}


@dataclass
class VariantsRun:
    """Several cases estimated each: metrics per case (MSE, MSREP per mode and of the best constant, the
    stiffness range), and per case the files of its EstimationRun in a subfolder."""

    name: str
    runs: dict  # label -> EstimationRun

    def metrics(self) -> dict:
        keep = ("msrep_percent", "mse", "stiffness_range", "stiffness_variation_percent", "deflection_max_rad",
                "constant_over_residual_msrep")
        return {"model": self.name, "cases": {k: {m: v for m, v in r.metrics().items() if any(x in m for x in keep)}
                                              for k, r in self.runs.items()}}

    def write(self, folder: Path, plots: bool, title: str) -> tuple[dict, list[Path]]:
        paths = []
        with open(folder / "variants.csv", "w", newline="") as fh:
            w = csv.writer(fh)
            modes = [*MODES, "constant"]
            w.writerow(["case", *(f"{m} MSREP [%]" for m in modes), *(f"{m} MSREP from 0 [%]" for m in modes),
                        "sigma min [N m/rad]", "sigma max [N m/rad]"])
            for label, r in self.runs.items():
                m = r.metrics()
                w.writerow([label, *(m[f"{x}_msrep_percent"] for x in modes),
                            *(m[f"{x}_msrep_percent_from_0"] for x in modes), *m["stiffness_range"]])
        for i, (label, r) in enumerate(self.runs.items()):
            sub = folder / f"case{i + 1}"
            sub.mkdir(exist_ok=True)
            paths += r.write(sub, plots, f"{title}: {label}")[1]
        return self.metrics(), paths


def as_printed(model: str) -> VariantsRun:
    return VariantsRun(model, {label: estimate(make()) for label, make in track(list(PRINTED[model].items()),
                                                                                 f"{model} as printed", unit="run")})


def vsa2_estimation_printed() -> VariantsRun:
    """Table 9.1 as printed (from rest, 10 N mm sinusoids, 4059 counts) beside the pre-load alone, the amplitude
    alone and the excited scenario, MSREP per mode against the best constant."""
    return as_printed("vsa2")


def awas_estimation_printed() -> VariantsRun:
    """Table 9.2 as printed (u_c = 8 sin(0.2 pi t) N mm) beside the excited scenario (12 N mm), MSREP per mode
    against the best constant."""
    return as_printed("awas")


@dataclass
class SweepRun:
    """MSREP of estimation runs over a swept setting: rows[setting][mode] = MSREP (%), and the stiffness
    estimates of each setting for the plot."""

    name: str
    rows: dict
    traces: dict
    time: np.ndarray
    actual: np.ndarray
    factor: np.ndarray | None = None  # (N, RLS blocks) a(k) of (9.28) in the RESIDUAL mode (Fig. 9.9)

    def metrics(self) -> dict:
        return {"model": self.name, "msrep_percent": self.rows}

    def write(self, folder: Path, plots: bool, title: str) -> tuple[dict, list[Path]]:
        modes = list(next(iter(self.rows.values())))
        with open(folder / "msrep.csv", "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["setting", *(f"{m} MSREP [%]" for m in modes)])
            w.writerows([[k, *(v[m] for m in modes)] for k, v in self.rows.items()])
        if self.factor is not None:
            with open(folder / "factor.csv", "w", newline="") as fh:
                w = csv.writer(fh)
                w.writerow(["t [s]", *(f"a{i + 1}" for i in range(self.factor.shape[1]))])
                w.writerows(np.column_stack([self.time, self.factor]).tolist())
        paths = []
        if plots:
            from .figures import plot_sweep

            paths = plot_sweep(self, folder, title)
        return self.metrics(), paths


def encoder_sweep(model: str, counts=(256, 1024, 4096, 16384)) -> SweepRun:
    """MSREP per mode against the encoder resolution of q and the principal motors (Figs. 9.11-9.12);
    the AwAS secondary-motor encoder keeps its 1024 counts."""
    base = CASES[model]()
    rows, traces, run = {}, {}, None
    for c in track(counts, f"{model} encoder sweep", unit="run"):
        enc = {k: (c if k != "theta_c" else v) for k, v in base.measurement.counts_per_rev.items()}
        run = estimate(replace(base, measurement=replace(base.measurement, counts_per_rev=enc)))
        rows[c] = {m: s[1] for m, s in run.scores().items()}  # with the constant baseline
        traces[c] = run.estimates["residual"]
    return SweepRun(model, rows, traces, run.record.time, run.record.stiffness)


def encoder_offsets(model: str = "vsa2", counts: int = 256, offsets: int = 8) -> SweepRun:
    """MSREP per mode at `counts` counts/rev for encoder zeros `offsets` fractions of a count apart, on one true
    motion: how much of the mode ranking at a coarse resolution is where the floor steps fall (Fig. 9.11)."""
    base = CASES[model]()
    enc = {k: (counts if k != "theta_c" else v) for k, v in base.measurement.counts_per_rev.items()}
    case = replace(base, measurement=replace(base.measurement, counts_per_rev=enc))
    true_motion = motion(case)
    rows, traces, run = {}, {}, None
    for i in track(range(offsets), f"{model} encoder offsets", unit="run"):
        off = i / offsets
        run = estimate(case, measure(model, true_motion, replace(case.measurement, encoder_offset=off)))
        rows[f"{off:g} count"] = {m: s[1] for m, s in run.scores().items()}
        traces[f"{off:g} count"] = run.estimates["residual"]
    return SweepRun(model, rows, traces, run.record.time, run.record.stiffness)


def vsa2_encoder_offsets() -> SweepRun:
    """VSA-II estimation MSREP per mode at 256 counts/rev for 8 encoder zeros 1/8 count apart: SENSOR and RESIDUAL
    are at the same level, their order set by the quantization pattern (Fig. 9.11, 256 counts)."""
    return encoder_offsets()


def stability_factors(factors=(1e-6, 1e-5, 1e-4, 1e-3)) -> SweepRun:
    """AwAS RESIDUAL estimate with the time-varying stability factor (9.28) against constant ones (Fig. 9.10)."""
    base = _awas()
    rec = record(base)
    cases = {"a(k) of (9.28)": base, **{f"a = {a:g}": replace(base, settings=replace(base.settings, factor=a))
                                         for a in factors}}
    rows, traces = {}, {}
    f = generated.load(base.model)  # a(k) (Fig. 9.9): the Python estimator reports it, the C one does not
    factor = StiffnessEstimator(f, base.measurement.counts_per_rev, base.settings, mode="residual",
                                p=base.p or None).run(rec.encoders, rec.torques)["factor"]
    for label, case in track(list(cases.items()), "awas stability factors", unit="run"):
        run = estimate(case, rec, ("residual",))
        sc = run.scores()
        rows[label] = {"residual": sc["residual"][1], "constant": sc["constant"][1]}
        traces[label] = run.estimates["residual"]
    return SweepRun("awas", rows, traces, rec.time, rec.stiffness, factor)


def vsa2_encoder_sweep() -> SweepRun:
    """VSA-II estimation MSREP per mode for 256 to 16384 counts/rev encoders (Fig. 9.11)."""
    return encoder_sweep("vsa2")


def awas_encoder_sweep() -> SweepRun:
    """AwAS estimation MSREP per mode for 256 to 16384 counts/rev encoders on q and theta (Fig. 9.12)."""
    return encoder_sweep("awas")


def awas_stability_factor() -> SweepRun:
    """AwAS RESIDUAL stiffness with the time-varying stability factor against constant ones (Fig. 9.10)."""
    return stability_factors()


@dataclass
class ClosedLoopRun:
    """Sect. 9.9: the simulation, the references it tracked (after the pre-charge) and the estimates."""

    result: object  # SimulationResult
    q_d: np.ndarray
    sigma_d: np.ndarray
    sigma_hat: np.ndarray
    fbl_on: np.ndarray
    det_A: np.ndarray
    info: dict = field(default_factory=dict)  # the pre-charge, and where a run stopped

    def metrics(self) -> dict:
        r, on = self.result, self.fbl_on
        sigma = r["y_sigma"]
        eq, es_ = (r["q"] - self.q_d)[on], ((sigma - self.sigma_d) / self.sigma_d)[on]
        est = ((self.sigma_hat - sigma) / sigma)[on]
        t, k0 = r.time[on], int(np.argmax(on))
        x0 = r.states[k0]  # the state where feedback linearization takes over
        out = {"model": r.model, "fbl_start_s": float(t[0]), "q_error_max_rad": float(np.abs(eq).max()),
               "q_error_final_rad": float(abs(eq[-1])), "sigma_rel_error_max": float(np.abs(es_).max()),
               "sigma_rel_error_max_at_s": float(t[np.argmax(np.abs(es_))]),
               "sigma_rel_error_final": float(abs(es_[-1])), "sigma_rel_error_rms": float(np.sqrt(np.mean(es_**2))),
               "estimate_rel_error_max": float(np.abs(est).max()),  # the transient peak of the estimate
               "estimate_rel_error_max_at_s": float(t[np.argmax(np.abs(est))]),
               "estimate_rel_error_final": float(abs(est[-1])), "det_A_min_abs": float(np.abs(self.det_A[on]).min()),
               "precharge_end_deflection_rad": (x0[0] - x0[1:3]).tolist(),
               "precharge_end_motor_velocity_rad_s": x0[4:6].tolist(),
               "precharge_end_sigma_hat": float(self.sigma_hat[k0]), "precharge_end_sigma": float(sigma[k0]),
               "torque_max_Nm": float(np.abs(r.inputs).max()), "wall_time_s": r.info["wall_time_s"]}
        return {**out, **self.info}

    def write(self, folder: Path, plots: bool, title: str) -> tuple[dict, list[Path]]:
        self.result.to_csv(folder / "trajectory.csv", {"q_d": self.q_d, "sigma_d": self.sigma_d,
                                                       "sigma_hat": self.sigma_hat, "fbl_on": self.fbl_on})
        paths = []
        if plots:
            from .figures import plot_closed_loop

            paths = plot_closed_loop(self, folder, title)
        return self.metrics(), paths


def closed_loop(precharge: float = 3.0, torque: float = 0.36, damping: float = 0.1, profile: str = "sweep",
                motion_time: float = 10.0) -> ClosedLoopRun:
    """Sect. 9.9 on the VSA-II: a pre-charge (EstimatedFBL's profile, torque, damping and duration), then 90 deg
    rest-to-rest in motion_time seconds (Logistic, b = 20 / motion_time: the thesis' b = 4 over 5 s) with
    sigma_init = 3.5 N m/rad, on 4096-count encoders, the estimator in RESIDUAL mode."""
    f = generated.load("vsa2")
    q_d = Logistic(0.0, math.pi / 2, motion_time, 20.0 / motion_time)
    sigma_d = StiffWhenSlow(q_d, sigma_init=3.5, c_sigma=0.5)
    counts = dict.fromkeys(("q", "theta1", "theta2"), 4096)
    c = EstimatedFBL(FeedbackLinearization(f, q_d, sigma_d), counts, precharge=precharge, precharge_torque=torque,
                     damping=damping, profile=profile)
    info = {"precharge": {"profile": profile, "torque_Nm": torque, "duration_s": precharge, "damping": damping},
            "motion_time_s": motion_time, "completed": True}
    try:
        r = simulate(f, precharge + motion_time, np.zeros(6), c, mode="sampled", substeps=10,
                     sensors=Sensors(counts_per_rev=counts))
    except SimulationError as err:  # reported, with the samples before it (vsa2_estimated_fbl_printed)
        r = err.result
        info.update(completed=False, stopped_at_s=float(err.time), stopped_because=str(err)[:300])
    log = {k: np.asarray(v) for k, v in c.log.items()}  # also where the run stopped
    n = min(len(r.time), len(log["fbl_on"]))
    if n < len(r.time):
        r = replace(r, time=r.time[:n], states=r.states[:n], inputs=r.inputs[:n], outputs=r.outputs[:n],
                    references=None if r.references is None else r.references[:n])
    on = log["fbl_on"][:n].astype(bool)
    tr = np.maximum(r.time - c.precharge, 0.0)
    return ClosedLoopRun(r, q_d(tr), sigma_d(tr), log["sigma_hat"][:n], on, log["det_A"][:n], info)


def vsa2_estimated_fbl() -> ClosedLoopRun:
    """VSA-II feedback linearization on the estimated flexibility torques and stiffnesses only (Sect. 9.9):
    pre-charge 3 s, then 90 deg rest-to-rest in 10 s with sigma_init = 3.5 N m/rad."""
    # [A] The thesis' 5 s motion (Logistic b = 4) swings transmission 1 from 0 to 1.04 rad, next to the
    # four-bar stop, where the n = 6 fit is a few percent off and the loop goes unstable; over 10 s (b = 2)
    # it stays in the learned range. Pre-charge +-0.36 N m swept over 3 s with 0.1 N m s/rad motor damping
    # [O: printed +-1.2 N m held for 0.1 s; vsa2_estimated_fbl_printed runs it, and it diverges (see there)].
    return closed_loop()


def vsa2_estimated_fbl_printed() -> ClosedLoopRun:
    """Sect. 9.9 with the thesis' printed pre-charge (+-1.2 N m held for 0.1 s, undamped motors), otherwise as
    vsa2_estimated_fbl: the loop diverges within 0.1 s of the start; the metrics say where and why."""
    # [T] The pre-charge loads phi_i to +-0.807 rad (the nominal co-contraction) in 0.1 s but ends with the
    # motors at 15.8 rad/s, and over those 100 samples the motor inertia torque (B theta'' ~ 1 N m) swamps the
    # spring torque (0 to 0.22 N m): the residual is up to 0.84 N m off (the MKKF velocity lags the
    # 160 rad/s^2 by 2 rad/s) and the RLS ends at sigma_hat = -0.34 N m/rad (true 1.39), so A is wrong.
    return closed_loop(precharge=0.1, torque=1.2, damping=0.0, profile="step")
