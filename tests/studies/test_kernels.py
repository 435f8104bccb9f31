"""The collision and estimation chunks: one simulate() per sample (collision) and one recording per excitation
(estimation), their metrics consistent with the library's own functions."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from runtime import studies
from runtime.studies import kernels, sampling


def test_collision_samples_measure_detection_and_contact():
    spec = studies.load("collision_map")
    cols = {k: v[[0, 12]] for k, v in sampling.samples(spec).items()}  # 1024 counts, 10 and 1000 N m/rad
    assert cols["obstacle_stiffness"].tolist() == [10.0, 1000.0]
    out = kernels.run_chunk(spec.as_dict(), cols)
    assert out["status"].tolist() == ["ok", "ok"], out["error"]
    assert np.all(out["detected"] == 1) and np.all(out["false_alarm"] == 0)
    assert np.all(out["detection_delay_s"] >= 0) and np.all(out["contact_torque_peak_Nm"] > 0)
    assert out["contact_torque_peak_Nm"][1] > out["contact_torque_peak_Nm"][0]  # a stiffer obstacle pushes harder
    base = kernels._calibration(__import__("json").dumps({**spec.as_dict(), "source": ""}, sort_keys=True),
                                tuple(kernels._model("vsa2").param_vector()), 1024)
    assert np.allclose(out["threshold"], 1.5 * base)


def test_estimation_samples_score_both_modes_and_noise_has_its_own_seed():
    spec = dataclasses.replace(studies.load("estimation_noise"), duration=8.0)
    cols = {k: v[[1, 1]] for k, v in sampling.samples(spec).items()}
    cols["noise_seed"] = np.array([1, 2])
    out = kernels.run_chunk(spec.as_dict(), cols)
    assert out["status"].tolist() == ["ok", "ok"], out["error"]
    for m in ("residual", "sensor"):
        assert np.all(np.isfinite(out[f"{m}_msrep_percent"])) and np.all(out[f"{m}_msrep_percent"] > 0)
    assert out["sensor_msrep_percent"][0] != out["sensor_msrep_percent"][1]  # other noise, other score
    again = kernels.run_chunk(spec.as_dict(), cols)
    assert np.array_equal(again["sensor_msrep_percent"], out["sensor_msrep_percent"])


def test_estimator_settings_axes_reach_the_estimator_and_bad_ones_are_refused():
    """Sect. 9.7 studies: settings.<field> sets EstimatorSettings per sample: K_I changes the RESIDUAL score and
    leaves SENSOR (which has no residual) exactly as it was; c outside (0, 1] and unknown fields are refused."""
    spec = dataclasses.replace(studies.load("estimation_residual"), duration=8.0)
    cols = {k: v[[0, 9]] for k, v in sampling.samples(spec).items()}  # K_I = 10 and 300, the same torque noise
    assert cols["settings.K_I"].tolist() == [10.0, 300.0] and cols["torque_noise"][0] == cols["torque_noise"][1]
    cols["noise_seed"] = np.array([1, 1])
    out = kernels.run_chunk(spec.as_dict(), cols)
    assert out["status"].tolist() == ["ok", "ok"], out["error"]
    assert out["residual_msrep_percent"][0] > 2 * out["residual_msrep_percent"][1]  # K_I = 10 filters sigma away
    assert out["sensor_msrep_percent"][0] == out["sensor_msrep_percent"][1]
    base = open(studies.builtin()["estimation_rls"]).read()
    with pytest.raises(studies.SpecError, match=r"'settings.c' takes values that must be a number in \(0, 1\]"):
        studies.parse(base.replace("1e-3, 1e-2] }", "1e-3, 2.0] }"))
    with pytest.raises(studies.SpecError, match=r"axis 'settings.n' is not an axis .*settings.<K_I\|P0\|c"):
        studies.parse(base.replace('"settings.c"', '"settings.n"'))


def test_awas_estimation_studies_keep_the_secondary_encoder_of_the_scenario(monkeypatch):
    """encoder_counts sets q and the principal motors; the AwAS theta_c encoder keeps the scenario's 1024 counts
    (as awas_encoder_sweep does), instead of taking the swept resolution."""
    import runtime.c_estimator as ce

    seen = []

    class Spy(ce.CStiffnessEstimator):
        def __init__(self, fns, counts, *args, **kw):
            seen.append(dict(counts))
            super().__init__(fns, counts, *args, **kw)

    monkeypatch.setattr(ce, "CStiffnessEstimator", Spy)
    spec = dataclasses.replace(studies.load("estimation_rls"), duration=6.0)
    cols = {k: v[[0]] for k, v in sampling.samples(spec).items()}
    out = kernels.run_chunk(spec.as_dict(), cols)
    assert out["status"].tolist() == ["ok"], out["error"]
    assert seen and all(c == {"q": 4096, "theta": 4096, "theta_c": 1024} for c in seen), seen
