"""Study specs (TOML) and their samples: the built-in studies parse, bad specs are refused by key with the fix,
grid / LHS samples cover their axes, a sample's seed and values do not depend on the chunk size."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from conftest import scalar_summary
from runtime import studies
from runtime.__main__ import main
from runtime.studies import kernels, sampling

BASE = """
name = "t"
kind = "tracking"
model = "vsa2"
duration = 0.2
{extra}
[space]
method = "{method}"
{samples}
[space.axes]
{axes}
"""


def spec(axes='"plant.M" = { relative = [-0.2, 0.2] }', method="lhs", samples="samples = 16", extra=""):
    return studies.parse(BASE.format(axes=axes, method=method, samples=samples, extra=extra))


def test_the_built_in_studies_parse():
    specs = {name: studies.load(name) for name in studies.builtin()}
    assert set(specs) == {"fbl_robustness", "collision_map", "estimation_noise", "estimation_rls", "estimation_mkkf",
                          "estimation_residual"}
    assert specs["fbl_robustness"].samples == 10000 and specs["collision_map"].samples == 60


@pytest.mark.parametrize("text, match", [
    (BASE.format(axes='"plant.Q" = { relative = [-0.2, 0.2] }', method="lhs", samples="samples = 4", extra=""),
     r"axis 'plant.Q' is not an axis .* axes: period, plant.<R_over_L\|k\|M"),
    (BASE.format(axes='"plant.M" = { relative = [0.2, -0.2] }', method="lhs", samples="samples = 4", extra=""),
     r"relative = \[0.2, -0.2\] needs lo < hi"),
    (BASE.format(axes='"plant.M" = { relative = [-0.2, 0.2] }', method="grid", samples="", extra=""),
     "a grid needs values"),
    (BASE.format(axes='"plant.M" = { relative = [-0.2, 0.2] }', method="halton", samples="samples = 4", extra=""),
     "space.method must be one of grid, random, lhs, sobol"),
    (BASE.format(axes='"plant.M" = { relative = [-0.2, 0.2] }', method="lhs", samples="samples = 4",
                 extra='metrics = ["q_err"]'), "metric.s. q_err unknown .* metrics: q_error_max"),
    (BASE.format(axes='"plant.M" = { relative = [-0.2, 0.2] }', method="lhs", samples="samples = 4",
                 extra='model = "nope"'), "not valid TOML"),
    ("name = 1\n[space]", "kind is required"),
])
def test_bad_specs_are_refused_by_key(text, match):
    with pytest.raises(studies.SpecError, match=match):
        studies.parse(text)


def test_lhs_samples_are_stratified_and_the_grid_is_the_product():
    s = spec(axes='"plant.M" = { relative = [-0.2, 0.2] }\n"x0.q" = { range = [-0.01, 0.01] }')
    cols = sampling.samples(s)
    for name, (lo, hi) in (("plant.M", (-0.2, 0.2)), ("x0.q", (-0.01, 0.01))):
        bins = np.floor((cols[name] - lo) / (hi - lo) * 16).astype(int)
        assert sorted(bins.tolist()) == list(range(16))  # one sample per stratum on each axis
    g = spec(axes='"period" = { values = [1e-3, 5e-4] }\n"plant.M" = { range = [0.05, 0.2], log = true, points = 3 }',
             method="grid", samples="")
    cols = sampling.samples(g)
    assert g.samples == 6 and cols["period"].tolist() == [1e-3] * 3 + [5e-4] * 3
    assert np.allclose(cols["plant.M"][:3], [0.05, 0.1, 0.2])


def test_a_sample_does_not_depend_on_the_chunking():
    a = spec(extra="chunk = 3")
    b = dataclasses.replace(a, chunk=16)
    assert a.digest() != b.digest()
    ca, cb = sampling.samples(a), sampling.samples(b)
    assert all(np.array_equal(ca[k], cb[k]) for k in ca)
    ta = [kernels.run_chunk(a.as_dict(), c) for c in sampling.chunks(a, ca)]
    tb = kernels.run_chunk(b.as_dict(), cb)
    assert np.array_equal(np.concatenate([t["q_error_max"] for t in ta]), tb["q_error_max"])


def test_mismatch_and_period_axes_run_as_the_single_rollout_does(monkeypatch):
    """A chunk with two periods runs one batched call per period; each sample equals its own compiled simulate()
    (bit for bit with the summary on the loop of single rollouts; in SIMD lanes within ulps:
    tests/studies/test_tracking_summary.py)."""
    from runtime.controllers import thesis_tracking
    from runtime.simulate import simulate

    s = spec(axes='"period" = { values = [1e-3, 5e-4] }\n"plant.M" = { values = [0.09, 0.11] }', method="grid",
             samples="", extra="metrics = [\"q_error_max\"]")
    cols = sampling.samples(s)
    f = kernels._model("vsa2")
    monkeypatch.setattr(f, "rollouts_summary", scalar_summary(f).rollouts_summary)
    out = kernels.run_chunk(s.as_dict(), cols)
    for i in range(4):
        c, x0, table = kernels._tracking_loop("vsa2", __import__("json").dumps(kernels._template(s), sort_keys=True),
                                              s.duration, float(cols["period"][i]))
        r = simulate(f, s.duration, x0, c, mode="compiled", period=float(cols["period"][i]),
                     p={"M": cols["plant.M"][i]})
        assert out["q_error_max"][i] == np.abs(r["q"] - table[:, 0]).max()
    assert thesis_tracking(f).p is None


def test_the_sweep_command_runs_a_spec_and_reports_errors(tmp_path, capsys):
    p = tmp_path / "s.toml"
    p.write_text(BASE.format(axes='"plant.M" = { relative = [-0.2, 0.2] }', method="random", samples="samples = 3",
                             extra=""))
    assert main(["sweep", str(p), "--out", str(tmp_path / "o"), "--scheduler", "synchronous"]) == 0
    assert "t: 3 samples (0 failed)" in capsys.readouterr().out
    assert (tmp_path / "o" / "table.parquet").exists() and (tmp_path / "o" / "tracking_error.png").exists()
    assert main(["sweep", str(tmp_path / "missing.toml")]) == 1
    assert "cannot be read" in capsys.readouterr().err
    assert main(["sweep", str(p), "--out", str(tmp_path / "o2"), "--scheduler", "udp://x"]) == 1
    assert "--scheduler must be" in capsys.readouterr().err
