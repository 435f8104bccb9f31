"""The tracking chunk on rollouts_summary() (issue 25): the C rollout keeping only what the metrics need gives,
on the loop of single rollouts (the library without lanes), the values of rollouts() and of range_margin /
outputs on its every state (single calls), bit for bit, and the chunk's metrics and errors equal those of the
former full-state code (kept here as the reference, with single calls where it batched: a batch may now run in
SIMD lanes, within ulps). Where the model's summary runs in SIMD lanes (a one-joint model, AVX2), its values are
within ulps of that loop's on every run that ends, its statuses and instants the same, and a row's values do not
depend on the rows beside it."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

import generated
from conftest import scalar_summary
from generated._support import ModelInputError
from runtime import studies
from runtime.studies import kernels, sampling


def _loop(model: str, template: dict, duration: float = 1.0, period: float = 1e-3):
    return kernels._tracking_loop(model, json.dumps({**kernels.TEMPLATES["tracking"], **template}, sort_keys=True),
                                  duration, period)


def singles(f, name: str, X, p) -> np.ndarray:
    """The function at every row by single calls: what the C rollouts compute (a batch may run in SIMD lanes,
    within ulps of these: tests/generated/test_lanes.py)."""
    fn = getattr(f, name)
    return np.array([fn(x, p=p) for x in X]).reshape(len(X), -1)


LANES_TOL = 1e-11  # per run that ends, relative to the largest magnitude of each field: libmvec within 4 ulp of
# libm, over 1000 closed-loop periods


def lanes_summary(f) -> bool:
    """Whether f's rollouts_summary runs in SIMD lanes (the C defines summary_lanes and the CPU has AVX2)."""
    return f.lanes and "summary_lanes(" in (Path(f.module.__file__).parent / f"{f.model}.c").read_text()


def _check_lanes(f, s, every, X0, table, gains, step, P, PC, umax=None):
    """f's summary (in lanes where it has them) against s, the loop of single rollouts' on the same runs."""
    got = f.rollouts_summary(X0, table[:-1], gains, step, umax=umax, p=P, pc=PC, every=every, threads=2)
    for name in ("status", "step", "saturated_periods", "range_step", "range_failed", "outputs_failed"):
        assert np.array_equal(getattr(got, name), getattr(s, name)), name
    ok = s.status == 0
    for name in ("positions", "outputs", "input_max", "range_margins"):
        a, b = getattr(got, name), getattr(s, name)
        assert np.array_equal(np.isnan(a), np.isnan(b)), name
        fin = np.isfinite(b) & ok.reshape((-1,) + (1,) * (b.ndim - 1))
        if fin.any():
            err = np.abs(a[fin] - b[fin]).max() / np.abs(b[fin]).max()
            assert err <= LANES_TOL, (name, err)
    for e, want in zip(got.errors, s.errors):  # the failing period's state printed: ulps of a diverging run
        assert e.split(" at x = ")[0] == want.split(" at x = ")[0]
    single = [f.rollouts_summary(X0[i:i + 1], table[:-1], gains[i:i + 1] if np.ndim(gains) == 2 else gains, step,
                                 umax=umax, p=P[i:i + 1], pc=PC if np.ndim(PC) == 1 else PC[i:i + 1], every=every)
              for i in range(0, len(X0), 5)]
    for one, i in zip(single, range(0, len(X0), 5)):  # a row alone in its lanes: bit for bit its value among all
        assert np.array_equal(one.positions[0], got.positions[i], equal_nan=True)
        assert np.array_equal(one.outputs[0], got.outputs[i], equal_nan=True)
        assert one.status[0] == got.status[i] and one.errors[0].replace("row 0:", f"row {i}:") == got.errors[i]
    return got


def _check_equal(f, every, X0, table, gains, step, P, PC, umax=None):
    full = f.rollouts(X0, table[:-1], gains, step, umax=umax, p=P, pc=PC, threads=1)
    s = scalar_summary(f).rollouts_summary(X0, table[:-1], gains, step, umax=umax, p=P, pc=PC, every=every,
                                           threads=2)
    mod = f.module
    assert np.array_equal(s.status, full.status) and np.array_equal(s.step, full.step)
    assert s.errors == full.errors
    assert np.array_equal(s.positions, full.states[:, :, :mod.LINKS], equal_nan=True)
    for i in range(len(X0)):
        Y = np.full((len(full.states[i, ::every]), len(mod.OUTPUT)), np.nan)
        good = np.flatnonzero(np.all(np.isfinite(full.states[i, ::every]), axis=1))
        Y[good] = singles(f, "outputs", full.states[i, ::every][good], P[i])
        assert np.array_equal(s.outputs[i], Y, equal_nan=True)
        assert s.outputs_failed[i] == -1
        if full.status[i]:
            continue
        assert s.input_max[i] == np.abs(full.inputs[i]).max()
        assert s.saturated_periods[i] == np.count_nonzero(full.saturated[i])
        if "range_margin" in mod.FUNCTIONS:
            m = singles(f, "range_margin", full.states[i], P[i])
            out = np.flatnonzero(~np.all(m > 0, axis=1))
            assert s.range_step[i] == (out[0] if out.size else -1) and s.range_failed[i] == -1
            assert np.array_equal(s.range_margins[i], m[out[0]] if out.size else np.full(len(mod.RANGE), np.nan),
                                  equal_nan=True)
    _check_lanes(f, s, every, X0, table, gains, step, P, PC, umax)
    return s


def test_vsa2_summary_equals_rollouts_with_failures_and_saturation():
    f = generated.load("vsa2")
    c, x0, table = _loop("vsa2", {})
    rng = np.random.default_rng(3)
    n = 12
    P = np.tile(f.param_vector(), (n, 1))
    P[:, list(f.module.PARAMS).index("k")] *= 1 + rng.uniform(-0.5, 0.2, n)  # soft springs fail in rk4
    X0 = np.tile(x0, (n, 1))
    X0[3, 1] = X0[3, 2] = 0.8  # the decoupling matrix singular: the controller fails in period 0
    s = _check_equal(f, 10, X0, table, c.gains, [1e-3, 1], P, f.param_vector(), umax=[0.6, 0.6])
    assert 0 < np.count_nonzero(s.status) < n and s.status[3] != 0 and s.step[3] == 0
    assert np.any(s.saturated_periods[s.status == 0] > 0)
    assert lanes_summary(f) == f.lanes  # one joint: its summary has lanes, where the batches run in them


def test_lanes_summary_refills_its_lanes_over_many_rows_and_bad_arguments():
    """37 rows (lanes refilled as rows end: failing early, in the middle, at the end, or before instant 0 with a
    non-finite state; a last group with free lanes), a NaN reference row part way, an invalid step:
    the same as the loop of single rollouts."""
    f = generated.load("vsa2")
    c, x0, table = _loop("vsa2", {}, duration=0.4)
    rng = np.random.default_rng(11)
    n = 37
    P = np.tile(f.param_vector(), (n, 1))
    P[:, list(f.module.PARAMS).index("k")] *= 1 + rng.uniform(-0.6, 0.2, n)
    X0 = np.tile(x0, (n, 1))
    X0[5, 0] = np.inf  # -2 before instant 0
    X0[6, 1] = X0[6, 2] = 0.8  # the decoupling matrix singular: the controller fails in period 0
    scalar = scalar_summary(f)
    for every, ref, step in ((3, table, [1e-3, 1]), (1, table, [5e-4, 2]), (4, table, [0.0, 1])):
        s = scalar.rollouts_summary(X0, ref[:-1], c.gains, step, p=P, pc=f.param_vector(), every=every)
        assert s.status[5] == -2 and s.status[6] != 0
        _check_lanes(f, s, every, X0, ref, c.gains, step, P, f.param_vector())
    bad = table.copy()
    bad[200, 0] = np.nan  # period 200's reference row: every row still running stops there with -2
    s = scalar.rollouts_summary(X0, bad[:-1], c.gains, [1e-3, 1], p=P, pc=f.param_vector(), every=2)
    assert np.count_nonzero((s.status == -2) & (s.step == 200)) >= 10
    _check_lanes(f, s, 2, X0, bad, c.gains, [1e-3, 1], P, f.param_vector())


def test_awas_summary_finds_the_first_instant_out_of_the_range():
    f = generated.load("awas")
    c, x0, table = _loop("awas", {})
    rng = np.random.default_rng(1)
    n = 64
    P = np.tile(f.param_vector(), (n, 1)) * (1 + rng.uniform(-0.3, 0.3, (n, len(f.module.PARAMS))))
    X0 = np.tile(x0, (n, 1)) + rng.uniform(-0.02, 0.02, (n, len(x0)))
    s = _check_equal(f, 7, X0, table, c.gains, [1e-3, 1], P, f.param_vector())
    assert np.count_nonzero((s.range_step > 0) & (s.status == 0)) >= 2  # runs that leave the range later on


def test_summary_refuses_bad_arguments():
    f = generated.load("vsa2")
    c, x0, table = _loop("vsa2", {})
    with pytest.raises(ModelInputError, match=r"vsa2\.rollouts_summary: every must be an integer >= 1"):
        f.rollouts_summary(x0, table[:-1], c.gains, [1e-3, 1], every=0)
    P = np.tile(f.param_vector(), (3, 1))
    P[2, list(f.module.PARAMS).index("M")] = -1.0
    with pytest.raises(ModelInputError, match=r"vsa2\.rollouts_summary: p row 2: parameter 'M'"):
        f.rollouts_summary(x0, table[:-1], c.gains, [1e-3, 1], p=P)


def test_valid_rows_agrees_with_problem():
    f = generated.load("awas")
    pars = f.parameters
    R = np.tile(pars.nominal, (4 * len(pars.names) + 1, 1))
    for j in range(len(pars.names)):
        for r, v in enumerate((np.nan, np.inf, 0.0, -1.0)):
            R[1 + 4 * j + r, j] = v
    assert pars.valid_rows(R).tolist() == [pars.problem(row) is None for row in R]
    assert not pars.valid_rows(R).all() and pars.valid_rows(R[:1]).all()


def _reference_tracking(spec, cols):
    """The tracking chunk as computed before rollouts_summary: every state of rollouts(), then range_margin and
    outputs batched over them (issue 25's baseline)."""
    f = kernels._model(spec.model)
    mod, t = f.module, kernels._template(spec)
    n = len(cols["sample"])
    P, PC = kernels._params(f, spec, cols, "plant."), kernels._params(f, spec, cols, "controller.")
    res = {m: np.full(n, np.nan) for m in kernels.METRICS["tracking"]}
    res["error"] = [""] * n
    umax = np.full(len(mod.INPUT), float(t["torque_limit"]))
    c, x_ref, table = kernels._tracking_loop(spec.model, json.dumps(t, sort_keys=True), spec.duration, spec.period)
    rows = np.arange(n)
    X0 = np.tile(x_ref, (n, 1))
    ok = []
    for i in rows:
        why = f.parameters.problem(P[i]) or f.parameters.problem(PC[i])
        if not why and "range_margin" in mod.FUNCTIONS and not np.all(f.range_margin(X0[i], p=P[i]) > 0):
            why = "x0"
        if why:
            res["error"][i] = why
        else:
            ok.append(i)
    idx = np.array(ok)
    roll = f.rollouts(X0[idx], table[:-1], c.gains, [spec.period / spec.substeps, spec.substeps], umax=umax,
                      p=P[idx], pc=PC[idx], threads=1)
    Xs, Us = roll.states, roll.inputs
    err = Xs[:, :, 0] - table[None, :, 0]
    for m, v in (("q_error_max", np.abs(err).max(axis=1)), ("q_error_rms", np.sqrt(np.mean(err**2, axis=1))),
                 ("q_error_final", np.abs(err[:, -1])), ("torque_max", np.abs(Us).max(axis=(1, 2))),
                 ("saturated_periods", np.count_nonzero(roll.saturated, axis=1))):
        res[m][idx] = v
    for r, i in enumerate(idx):
        if roll.errors[r]:
            res["error"][i] = " ".join(roll.errors[r].split())
            continue
        margins = singles(f, "range_margin", Xs[r], P[i]) if "range_margin" in mod.FUNCTIONS else None
        if margins is not None and not np.all(margins > 0):
            k = int(np.flatnonzero(~np.all(margins > 0, axis=1))[0])
            res["error"][i] = (f"left the mechanical range at t = {k * spec.period:.6g} s: "
                               f"{'; '.join(mod.RANGE[j] for j in np.flatnonzero(~(margins[k] > 0)))}")
        elif "sigma_d" in mod.REFERENCE:
            sigma = singles(f, "outputs", Xs[r, ::kernels.SIGMA_EVERY], P[i])[:, 1]
            sd = table[::kernels.SIGMA_EVERY, mod.REFERENCE.index("sigma_d")]
            res["sigma_error_max"][i] = np.abs((sigma - sd) / sd).max()
    for i in idx:
        if res["error"][i]:
            for m in kernels.METRICS["tracking"]:
                res[m][i] = np.nan
    return res


@pytest.mark.parametrize("model, chunk", [("vsa2", 3), ("awas", 0)])
def test_tracking_chunk_equals_the_full_state_reference(model, chunk, monkeypatch):
    spec = dataclasses.replace(studies.load("fbl_robustness"), samples=96, chunk=24, duration=2.0)
    if model == "awas":  # its own plant parameters, perturbed enough to leave the lever's range
        axes = tuple(dataclasses.replace(a, name=n, lo=-0.5, hi=0.5)
                     for a, n in zip(spec.axes, ("plant.M", "plant.B", "plant.k_s", "plant.D_q")))
        spec = dataclasses.replace(spec, model="awas", axes=axes, template={}, model_hash="")
    spec = kernels.check(spec)
    cols = sampling.chunk(spec, chunk)
    f = kernels._model(spec.model)
    lanes = kernels._tracking(spec, cols)
    monkeypatch.setattr(f, "rollouts_summary", scalar_summary(f).rollouts_summary)  # bit for bit: no lanes
    got, want = kernels._tracking(spec, cols), _reference_tracking(spec, cols)
    assert got["error"] == want["error"]
    for m in kernels.METRICS["tracking"]:
        assert np.array_equal(got[m], want[m], equal_nan=True), m
        assert np.array_equal(np.isnan(lanes[m]), np.isnan(got[m])), m  # in lanes: within ulps
        ok = np.isfinite(got[m])
        assert np.all(np.abs(lanes[m][ok] - got[m][ok]) <= LANES_TOL * np.abs(got[m][ok]).max()), m
    assert [e.split(" at x = ")[0] for e in lanes["error"]] == [e.split(" at x = ")[0] for e in got["error"]]
    failed = sum(bool(e) for e in got["error"])
    assert 0 < failed < len(cols["sample"])
    if model == "awas":
        assert any(e.startswith("left the mechanical range") for e in got["error"])


def test_a_failed_margin_or_output_is_checked_on_the_run_s_every_state(monkeypatch):
    """range_failed / outputs_failed (a margin or an output not finite: f.batch refuses those) send the row to the
    full-state check of before: here they are set on states that pass it, so the chunk is the same."""
    spec = dataclasses.replace(studies.load("fbl_robustness"), samples=48, chunk=12, duration=1.0)
    spec = kernels.check(spec)
    cols = sampling.chunk(spec, 1)
    f = kernels._model(spec.model)
    real, calls = scalar_summary(f).rollouts_summary, []  # bit for bit the full-state check's rollouts()
    monkeypatch.setattr(f, "rollouts_summary", real)
    want = kernels._tracking(spec, cols)

    def marked(*args, **kwargs):
        s = real(*args, **kwargs)
        ok = np.flatnonzero(s.status == 0)[:2]
        rf, of = s.range_failed.copy(), s.outputs_failed.copy()
        rf[ok[0]], of[ok[1]] = 3, 20
        calls.append(ok)
        return dataclasses.replace(s, range_failed=rf, outputs_failed=of)

    batches = []
    real_batch = f.batch
    monkeypatch.setattr(f, "rollouts_summary", marked)
    monkeypatch.setattr(f, "batch", lambda name, *a, **k: (batches.append(name), real_batch(name, *a, **k))[1])
    got = kernels._tracking(spec, cols)
    assert calls and batches == ["range_margin", "outputs"] * 2  # as before: the range, then the outputs
    assert got["error"] == want["error"]
    for m in kernels.METRICS["tracking"]:
        assert np.array_equal(got[m], want[m], equal_nan=True), m


def test_an_arm_with_motor_side_external_torques_records_its_link_positions_only():
    """ur5_saft: 12 external torques (links and motors) but 6 links: the summary records the 6 link positions per
    instant (it wrote 12 into a buffer of 6 before: a stack overflow under AddressSanitizer)."""
    f = generated.load("ur5_saft")
    mod = f.module
    assert len(mod.EXTERNAL) != mod.LINKS
    X0 = np.tile(mod.NOMINAL_STATE, (3, 1))
    X0[:, :mod.LINKS] += np.linspace(0.0, 0.02, 3)[:, None]
    table = np.zeros((31, len(mod.REFERENCE)))
    P = np.tile(f.param_vector(), (3, 1))
    s = _check_equal(f, 4, X0, table, np.ones(len(mod.GAINS)), [1e-3, 1], P, P)
    assert s.positions.shape == (3, 31, mod.LINKS) and s.outputs.shape == (3, 30 // 4 + 1, len(mod.OUTPUT))
