"""Studies on the inputs of the world (issue 23): a user's own generated model, names that are never paths, every
spec key validated by key with its form and fix, sizes bounded by the memory they imply before anything is
allocated, samples drawn per chunk, and a changed model never resumed."""

from __future__ import annotations

import dataclasses
import os
import re
import subprocess
import sys
import tracemalloc
import warnings

import numpy as np
import pytest
from scipy.stats import qmc

import generated
from runtime import studies
from runtime.__main__ import main
from runtime.studies import kernels, sampling

from conftest import ROOT, local_cluster

TINY = '''
import sympy as sp
from symbolic.models import PHI, saft

K = sp.Symbol("K")
P = {"M": 8.333e-3, "B": 0.05, "D_q": 1e-4, "D_theta": 1e-3, "K": 0.1, "m": 0.1, "d": 0.25, "g0": 9.81}
MODELS = [saft("tiny", params=P, potential=K * PHI**2 / 2)]
'''

BASE = """
name = "t"
kind = "{kind}"
model = "{model}"
duration = 0.2
{top}
[template]
{template}
[space]
method = "{method}"
{samples}
[space.axes]
{axes}
"""
AXES = {"tracking": '"plant.M" = { relative = [-0.2, 0.2] }', "collision": '"obstacle_stiffness" = { values = [10.0] }',
        "estimation": '"excitation" = { values = [1.0] }'}


def text(kind="tracking", model="vsa2", top="", template="", method="random", samples="samples = 4", axes=None):
    return BASE.format(kind=kind, model=model, top=top, template=template, method=method, samples=samples,
                       axes=AXES[kind] if axes is None else axes)


def _tree(path):
    return {p.relative_to(path): p.read_bytes() for p in sorted(path.rglob("*")) if p.is_file()}


# ------------------------------------------------------------------------------------------- a user's own model
@pytest.fixture(scope="module")
def user_package(tmp_path_factory):
    """A user package generated the manual's way (codegen generate --models-file F --out P): userpkg.tiny."""
    tmp = tmp_path_factory.mktemp("user")
    (tmp / "tiny_models.py").write_text(TINY)
    proc = subprocess.run([sys.executable, str(ROOT / "codegen.py"), "generate", "--models-file",
                           str(tmp / "tiny_models.py"), "--out", str(tmp / "userpkg")], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    return tmp


USER = text(model="userpkg.tiny", top='metrics = ["q_error_max", "torque_max"]\nchunk = 3', samples="samples = 6",
            axes='"plant.K" = { relative = [-0.2, 0.2] }\n"x0.q" = { range = [-0.01, 0.01] }')


@pytest.fixture(scope="module")
def bare_cluster():
    """One worker process started before the user package is on any path: a remote worker without it."""
    with local_cluster(1) as client:
        yield client


def _add_path(folder: str) -> None:
    sys.path.insert(0, folder)


def test_a_study_runs_a_user_model_by_its_import_path_on_workers_that_import_it(user_package, bare_cluster, tmp_path,
                                                                               monkeypatch):
    monkeypatch.syspath_prepend(str(user_package))
    spec = studies.parse(USER)
    import userpkg.tiny

    assert spec.model_hash == userpkg.tiny.INPUT_HASH and "tiny" not in generated.MODELS
    sync = studies.run(spec, tmp_path / "sync", scheduler="synchronous", plots=False)
    assert sync.failed_samples == 0 and np.all(sync.table.column("q_error_max").to_numpy() > 0)
    # a worker that cannot import the package is refused before any chunk is sent, naming what it needs
    with pytest.raises(studies.SpecError, match=r"worker tcp://.* cannot import it: model userpkg.tiny .*No module "
                                                r"named 'userpkg'.*PYTHONPATH"):
        studies.run(spec, tmp_path / "bare", scheduler=bare_cluster, plots=False)
    assert not list((tmp_path / "bare" / "chunks").glob("*.parquet"))
    # the package on the worker's path (as PYTHONPATH on a remote worker): the same table from the worker process
    bare_cluster.run(_add_path, str(user_package))
    dist = studies.run(spec, tmp_path / "dist", scheduler=bare_cluster, plots=False)
    assert dist.table.equals(sync.table) and dist.computed == [0, 1]
    pid = next(iter(bare_cluster.run(os.getpid).values()))
    assert pid != os.getpid()


def test_the_sweep_command_runs_a_user_model_from_the_users_folder(user_package, tmp_path):
    """python -m runtime sweep in the folder that holds the package, on a LocalCluster (its workers get the path)."""
    (tmp_path / "u.toml").write_text(USER)
    env = {**os.environ, "PYTHONPATH": str(ROOT), "COMPLIANT_PROGRESS": "0"}
    proc = subprocess.run([sys.executable, "-m", "runtime", "sweep", str(tmp_path / "u.toml"), "--out",
                           str(tmp_path / "o"), "--workers", "1", "--no-plots"], cwd=user_package, env=env,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "t: 6 samples (0 failed)" in proc.stdout and "on 1 worker(s)" in proc.stdout


@pytest.mark.parametrize("model, match", [
    ("nope", r"model 'nope' cannot be loaded: .*no built-in model 'nope' .*import path, e.g. \"my_controllers"),
    ("no_such_pkg.saft", r"cannot be loaded: no_such_pkg.saft cannot be imported \(No module named 'no_such_pkg'\)"
                         r".*PYTHONPATH, here and on every worker"),
    ("json.decoder", r"json.decoder is not a generated model module"),
])
def test_a_model_that_cannot_be_imported_is_named_with_the_fix(model, match):
    with pytest.raises(studies.SpecError, match=match):
        studies.parse(text(model=model))


# ------------------------------------------------------------------------------------------- names and folders
@pytest.mark.parametrize("name", ["../../x", "/tmp/x", "a/b", "..", "", "x y", "a\\\\b", ".hidden", "x" * 101])
def test_a_name_is_a_plain_identifier(name):
    with pytest.raises(studies.SpecError, match=r"name must be a plain identifier .*--out"):
        studies.parse(text().replace('name = "t"', f'name = "{name}"'))


def test_nothing_outside_the_study_folder_is_written_or_deleted(tmp_path, monkeypatch):
    outside, work = tmp_path / "outside", tmp_path / "work"
    (outside / "chunks").mkdir(parents=True)
    (outside / "chunks" / "chunk-00000.parquet").write_bytes(b"someone's data")
    (outside / "data.parquet").write_bytes(b"more data")
    work.mkdir()
    monkeypatch.chdir(work)
    before = _tree(tmp_path)
    spec = studies.parse(text())
    for name in ("../outside", str(outside)):  # a spec replaced in Python is checked as a parsed one
        with pytest.raises(studies.SpecError, match="name must be a plain identifier"):
            studies.run(dataclasses.replace(spec, name=name), scheduler="synchronous", plots=False, fresh=True)
    with pytest.raises(studies.SpecError, match="is not empty and holds no study .*nothing is written or deleted"):
        studies.run(spec, outside, scheduler="synchronous", plots=False, fresh=True)
    assert _tree(tmp_path) == before
    studies.run(spec, scheduler="synchronous", plots=False)  # the default folder: studies/<name> here
    assert (work / "studies" / "t" / "table.parquet").exists()
    again = studies.run(spec, scheduler="synchronous", plots=False, fresh=True)  # a study folder: --fresh is fine
    after = _tree(tmp_path)
    assert again.computed == [0] and all(after[p] == b for p, b in before.items())


# ------------------------------------------------------------------------------------------- durations, failures
@pytest.mark.parametrize("top", ["duration = 0.2004", "duration = 0.2005", "duration = 0.1996", "duration = 0.0004"])
def test_a_duration_off_a_whole_number_of_periods_is_refused(top):
    with pytest.raises(studies.SpecError, match=r"duration .* is not a whole number of periods \(period = 0.001 s"):
        studies.parse(text().replace("duration = 0.2", top))


def test_a_period_axis_value_off_the_duration_is_refused():
    with pytest.raises(studies.SpecError, match=r"\(\[space.axes\] 'period' = 0.0003 s"):
        studies.parse(text(axes='"period" = { values = [1e-3, 3e-4] }'))
    with pytest.raises(studies.SpecError, match=r"'period' must be \{ values = \[...\] \}"):
        studies.parse(text(method="lhs", axes='"period" = { range = [1e-4, 1e-3] }'))


def test_a_study_whose_every_sample_fails_exits_1(tmp_path, capsys):
    p = tmp_path / "s.toml"
    p.write_text(text(axes='"plant.m" = { values = [-1.0] }', samples="samples = 2"))
    assert main(["sweep", str(p), "--out", str(tmp_path / "o"), "--scheduler", "synchronous", "--no-plots"]) == 1
    out = capsys.readouterr()
    assert "t: 2 samples (2 failed)" in out.out
    assert "every sample failed, e.g." in out.err and "parameter 'm'" in out.err
    assert (tmp_path / "o" / "table.parquet").exists()  # the table is still written
    p.write_text(text(axes='"plant.m" = { values = [-1.0, 0.2] }', samples="samples = 8"))  # some fail: a result
    assert main(["sweep", str(p), "--out", str(tmp_path / "o2"), "--scheduler", "synchronous", "--no-plots"]) == 0


# ------------------------------------------------------------------------------------------- every key validated
BAD_NUMBERS = ['"1"', "true", "nan", "inf", "-inf", "-1", "0", "[1]"]
TOP = {"duration": "a finite number > 0", "period": "a finite number > 0", "substeps": "an integer > 0",
       "chunk": "an integer > 0", "seed": "an integer >= 0"}


@pytest.mark.parametrize("key", TOP)
@pytest.mark.parametrize("value", BAD_NUMBERS)
def test_every_numeric_key_refuses_a_bad_value_by_key(key, value):
    t = text().replace("duration = 0.2", f"duration = {value}") if key == "duration" else text(top=f"{key} = {value}")
    if key == "seed" and value == "0":
        assert studies.parse(t).seed == 0
        return
    with pytest.raises(studies.SpecError, match=rf"study spec <text>: {key} must be {TOP[key]}, got"):
        studies.parse(t)


@pytest.mark.parametrize("kind", kernels.TEMPLATES)
def test_every_template_key_refuses_a_value_of_the_wrong_type_by_key(kind):
    for key in kernels.TEMPLATES[kind]:
        form = kernels.TEMPLATE_FORMS[key][0]
        for value in ('"x"', "nan", "[]", "{ a = 1 }"):
            with pytest.raises(studies.SpecError, match=rf"\[template\] {key} must be {re.escape(form)}, got") as e:
                studies.parse(text(kind=kind, template=f"{key} = {value}", samples="samples = 1"))
            assert "e.g." in str(e.value), str(e.value)


@pytest.mark.parametrize("kind, template, axes, match", [
    ("tracking", "sigma_init = -3.5", None, r"\[template\] sigma_init must be a finite number > 0, got -3.5"),
    ("tracking", "position_poles = [1.0, -1.0, -10.0, -10.0]", None, r"position_poles must be a non-empty list .*< 0"),
    ("tracking", "position_poles = [-1.0, -2.0]", None, r"tracking loop of vsa2 cannot be built from \[template\]"),
    ("tracking", "torque_limit = -1.0", None, r"torque_limit must be a finite number >= 0 \(0: no limit\)"),
    ("tracking", "b = 0", None, r"\[template\] b must be a finite number > 0"),
    ("tracking", "sigma_init = 1e4", None, r"tracking loop .*outside the stiffness the device can reach"),
    ("collision", "react = 1", None, r"\[template\] react must be true or false, got 1"),
    ("collision", "K_I = 0", None, r"\[template\] K_I must be a finite number > 0"),
    ("collision", "", '"encoder_counts" = { values = [0] }', r"'encoder_counts' .* an integer >= 1"),
    ("collision", "", '"threshold_factor" = { values = [0.0, 3.0] }', r"'threshold_factor' .* > 0"),
    ("collision", "", '"obstacle_stiffness" = { range = [-1.0, 10.0] }', r"'obstacle_stiffness' .* >= 0"),
    ("estimation", "", '"torque_noise" = { values = [-1e-3] }', r"'torque_noise' takes values .* >= 0, got -0.001"),
    ("estimation", "", '"excitation" = { values = [0.0] }', r"'excitation' .* a finite number > 0"),
    ("estimation", "", '"replicate" = { values = [-1] }', r"'replicate' takes values that must be an integer >= 0"),
    ("estimation", "amplitudes = [0.05]", None, r"\[template\] amplitudes must list 2 amplitudes"),
    ("estimation", "encoder_counts = 4096.5", None, r"\[template\] encoder_counts must be an integer >= 1"),
])
def test_template_and_axis_values_out_of_range_are_refused_by_key(kind, template, axes, match):
    with pytest.raises(studies.SpecError, match=match):
        studies.parse(text(kind=kind, template=template, axes=axes, samples="samples = 1"))


@pytest.mark.parametrize("change, match", [
    (dict(axes='"period" = { values = [-1e-3] }'), r"\[space.axes\] 'period' takes values that must be a finite "
                                                   r"number > 0, got -0.001"),
    (dict(axes='"period" = { values = [0.0, 1e-3] }'), r"'period' takes values that must be a finite number > 0"),
    (dict(axes='"period" = { values = [1e-3, 0.0] }'), r"'period' takes values that must be a finite number > 0"),
    (dict(axes='"plant.M" = { values = [nan] }'), r"'plant.M'.*values\[\] must be a finite number, got nan"),
    (dict(axes='"plant.M" = { range = [0.0, inf] }'), r"'plant.M'.*range must be a finite number"),
    (dict(axes='"plant.M" = { range = [0.1, 1.0], log = "yes" }'), r"log must be true or false"),
    (dict(axes='"plant.M" = { range = [0.1, 1.0], points = 3 }'), r"points is for a grid"),
    (dict(axes='"plant.M" = { range = [0.1, 1.0], points = 0 }', method="grid", samples=""),
     r"points must be an integer > 0"),
    (dict(axes='"plant.M" = { values = [0.1], points = 3 }', method="grid", samples=""), r"points belong to a range"),
    (dict(samples="samples = 0"), r"space.samples must be an integer > 0, got 0"),
    (dict(samples="samples = -5"), r"space.samples must be an integer > 0"),
    (dict(samples="samples = 2.5"), r"space.samples must be an integer > 0"),
    (dict(samples='samples = "10"'), r"space.samples must be an integer > 0"),
    (dict(samples=""), r"space.samples is required for a random study"),
    (dict(samples="sample = 10"), r"unknown key\(s\) space.sample; \[space\] has method, samples, axes"),
    (dict(method="3"), r"space.method must be one of"),
    (dict(top='metrics = ["q_error_max", "q_error_max"]'), r"metrics lists q_error_max more than once"),
    (dict(top='metrics = "q_error_max"'), r"metrics must be a list of names"),
    (dict(top="name = 3"), r"name must be a plain identifier"),
])
def test_space_and_axis_keys_are_refused_by_key(change, match):
    t = text(**change)
    if change.get("top", "").startswith("name"):
        t = t.replace('name = "t"', "")
    with pytest.raises(studies.SpecError, match=match):
        studies.parse(t)


@pytest.mark.parametrize("line, match", [('kind = 3', "kind must be one of tracking"),
                                         ('model = 3', "model must be the name of a built-in model"),
                                         ('model = ""', "model must be the name")])
def test_kind_and_model_of_the_wrong_type_are_refused_by_key(line, match):
    key = line.split()[0]
    t = "\n".join(line if ln.startswith(f"{key} =") else ln for ln in text().splitlines())
    with pytest.raises(studies.SpecError, match=match):
        studies.parse(t)


# ------------------------------------------------------------------------------------------- sizes and streaming
@pytest.mark.parametrize("change, match", [
    (dict(top="", samples="samples = 4"), None),  # the reference: small
    (dict(samples="samples = 4", axes='"plant.M" = { relative = [-0.2, 0.2] }', top="#duration"),
     r"one chunk of 200 samples on a worker \(duration = 1e\+07 s at period 0.001 s is 1e\+10 control periods\) needs "
     r"about .* GiB, over the limit of 4 GiB; shorten duration.*--max-memory"),
    (dict(samples="samples = 1e9", method="lhs"), r"the Latin hypercube of 1000000000 samples x 1 axes needs about"),
    (dict(samples="samples = 1e9", method="sobol", top="chunk = 100000"),
     r"the results table of 1000000000 samples .* lower space.samples"),
    (dict(method="grid", samples="", axes='"plant.M" = { range = [0.1, 1.0], points = 100000 }\n'
                                         '"plant.k" = { range = [0.1, 1.0], points = 100000 }'),
     r"the results table of 10000000000 samples"),
    (dict(method="grid", samples="", axes='"plant.M" = { range = [0.1, 1.0], points = 1000000000 }'),
     r"the results table of 1000000000 samples"),
    (dict(samples="samples = 1000000", top="chunk = 1"), r"1000000 chunks .* over 100000; raise chunk to at least 10"),
])
def test_sizes_are_bounded_before_anything_is_allocated(change, match):
    t = text(**change)
    if change.get("top") == "#duration":
        t = t.replace("duration = 0.2", "duration = 1e7")
    tracemalloc.start()
    try:
        if match is None:
            studies.parse(t)
        else:
            with pytest.raises(studies.SpecError, match=match):
                studies.parse(t)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 64 * 2**20, peak


def test_the_memory_limit_can_be_raised(tmp_path, capsys):
    t = text(top="chunk = 2000", samples="samples = 2000").replace("duration = 0.2", "duration = 20.0")
    parts = kernels.memory(studies.parse(t, max_memory_gib=100), generated.vsa2)
    need = dict((w.split(" (")[0], b) for w, b, _ in parts)["one chunk of 2000 samples on a worker"]
    assert 2.5 * 2**30 < need < 4 * 2**30  # 2000 x 20001 periods x (6 + 2 + 2) doubles
    with pytest.raises(studies.SpecError, match=r"needs about 2.\d+ GiB, over the limit of 1 GiB"):
        studies.parse(t, max_memory_gib=1)
    p = tmp_path / "s.toml"
    p.write_text(t)
    out = ["--out", str(tmp_path / "o"), "--scheduler", "synchronous"]
    assert main(["sweep", str(p), "--max-memory", "1", *out]) == 1
    assert "over the limit of 1 GiB" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
    for bad in ("0", "nan", "-1"):
        assert main(["sweep", str(p), "--max-memory", bad, *out]) == 1
        assert "--max-memory" in capsys.readouterr().err


@pytest.mark.parametrize("method", ["random", "lhs", "sobol", "grid"])
def test_samples_drawn_per_chunk_are_the_rows_of_one_draw_of_all(method):
    axes = '"plant.M" = { relative = [-0.2, 0.2] }\n"x0.q" = { range = [-0.01, 0.01] }\n' + \
           '"gains.k_q0" = { values = [0.5, 1.0, 2.0] }'
    if method == "grid":
        axes = axes.replace("relative = [-0.2, 0.2]", "relative = [-0.2, 0.2], points = 4").replace(
            "range = [-0.01, 0.01]", "range = [-0.01, 0.01], points = 3")
    spec = studies.parse(text(method=method, axes=axes, samples="" if method == "grid" else "samples = 37",
                              top="seed = 5\nchunk = 5"))
    n, d = spec.samples, 3
    ref = {"random": lambda: np.random.default_rng(5).random((n, d)),  # the definitions: every point at once
           "lhs": lambda: qmc.LatinHypercube(d=d, seed=5).random(n),
           "sobol": lambda: qmc.Sobol(d=d, scramble=True, seed=5).random(n)}
    if method != "grid":
        with warnings.catch_warnings():  # Sobol: "balance properties ... power of 2"
            warnings.simplefilter("ignore", UserWarning)
            whole = ref[method]()
        for start, stop in ((0, 5), (5, 10), (35, 37), (3, 29)):
            assert np.array_equal(sampling.unit_points(spec, start, stop), whole[start:stop])
    else:
        import itertools

        whole = list(itertools.product(*(a.grid() for a in spec.axes)))
    cols = sampling.samples(spec)
    for other in (1, 7, 36, 1000):
        s = dataclasses.replace(spec, chunk=other)
        parts = [sampling.chunk(s, i) for i in range(s.n_chunks)]
        for k in cols:
            assert np.array_equal(np.concatenate([p[k] for p in parts]), cols[k])
    if method == "grid":
        assert [tuple(r) for r in zip(*(cols[a.name] for a in spec.axes))] == whole


def test_a_study_never_draws_every_sample_at_once(tmp_path, monkeypatch):
    def refuse(spec):
        raise AssertionError("every sample drawn at once")

    monkeypatch.setattr(sampling, "samples", refuse)
    spec = studies.parse(text(samples="samples = 9", top="chunk = 4"))
    r = studies.run(spec, tmp_path / "s", scheduler="synchronous", plots=False)
    assert r.rows == 9 and r.table.column("sample").to_numpy().tolist() == list(range(9))


# ------------------------------------------------------------------------------------------- the model's identity
def test_a_changed_model_is_not_resumed(tmp_path, monkeypatch):
    """The digest holds the model's input hash: results of the model as it was are refused, --fresh recomputes."""
    spec = studies.parse(text(samples="samples = 4", top="chunk = 2"))
    assert spec.model_hash == generated.vsa2.INPUT_HASH
    studies.run(spec, tmp_path / "s", scheduler="synchronous", plots=False)
    assert studies.run(spec, tmp_path / "s", scheduler="synchronous", plots=False).resumed == [0, 1]
    monkeypatch.setattr(generated.vsa2, "INPUT_HASH", "0" * 32)  # regenerated from a changed definition
    changed = studies.parse(text(samples="samples = 4", top="chunk = 2"))
    assert changed.model_hash == "0" * 32 and changed.digest() != spec.digest()
    with pytest.raises(studies.SpecError, match=rf"holds the results of another version of model vsa2 \(input hash "
                                                rf"{spec.model_hash}, now 0{{32}}: it was regenerated.*--fresh"):
        studies.run(changed, tmp_path / "s", scheduler="synchronous", plots=False)
    r = studies.run(changed, tmp_path / "s", scheduler="synchronous", plots=False, fresh=True)
    assert r.resumed == [] and r.computed == [0, 1]
    # a worker whose model is not the driver's refuses the chunk rather than mix two models in one table
    with pytest.raises(studies.SpecError, match="imports model vsa2 as 0{32}, not the model the spec was parsed with"):
        kernels.run_chunk_at(spec.as_dict(), 0)


def test_a_readme_spec_of_a_user_model_is_what_the_tests_run():
    readme = (ROOT / "docs" / "studies.md").read_text()  # the manual's Studies page (the README before issue 27)
    assert 'model = "my_controllers.saft_exp"' in readme and "PYTHONPATH" in readme
    assert "--max-memory" in readme
