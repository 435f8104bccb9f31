"""The study engine on a real LocalCluster (2 worker processes): the same table as a synchronous run, every sample
exactly once when a worker dies mid-study, a resumed rerun after the driver was interrupted, failures per sample."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from runtime import studies
from runtime.studies.engine import chunk_path

from conftest import local_cluster

ROOT = Path(__file__).resolve().parents[2]

SMALL = """
name = "small"
kind = "tracking"
model = "vsa2"
duration = {duration}
period = 1e-3
seed = 3
chunk = {chunk}
metrics = ["q_error_max", "q_error_rms", "torque_max"]

[space]
method = "random"
samples = {samples}

[space.axes]
"plant.M" = {{ relative = [-0.2, 0.2] }}
"plant.k" = {{ relative = [-0.1, 0.2] }}
"plant.m" = {{ values = [0.2, -1.0, 0.2, 0.2] }}
"""


@pytest.fixture
def small(tmp_path):
    """small(samples, chunk, duration, name): the path of a small tracking spec; plant.m < 0 fails its samples."""

    def write(samples=24, chunk=4, duration=0.5, name="small.toml"):
        p = tmp_path / name
        p.write_text(SMALL.format(samples=samples, chunk=chunk, duration=duration))
        return p

    return write


@pytest.fixture(scope="module")
def client():
    with local_cluster(2) as c:
        yield c


def same_table(a, b) -> bool:
    """Same schema and the same values in every column (NaN equal to NaN: a failed sample's metrics)."""
    if a.schema != b.schema or a.num_rows != b.num_rows:
        return False
    for name in a.column_names:
        x, y = (t.column(name).to_numpy(zero_copy_only=False) for t in (a, b))
        if not np.array_equal(x, y, equal_nan=x.dtype.kind == "f"):
            return False
    return True


def _samples(result) -> np.ndarray:
    return result.table.column("sample").to_numpy()


def test_synchronous_and_cluster_give_the_same_table_with_failures_per_sample(tmp_path, client, small):
    spec = studies.load(small())
    sync = studies.run(spec, tmp_path / "sync", scheduler="synchronous", plots=False)
    dist = studies.run(spec, tmp_path / "dist", scheduler=client.scheduler.address, plots=False)  # tcp://...
    assert same_table(dist.table, sync.table) and dist.workers == 2
    assert _samples(sync).tolist() == list(range(spec.samples))
    status = sync.table.column("status").to_numpy(zero_copy_only=False)
    error = sync.table.column("error").to_numpy(zero_copy_only=False)
    m = sync.table.column("plant.m").to_numpy()
    assert np.all((status == "failed") == (m < 0)) and (m < 0).any() and (m > 0).any()
    assert all("parameter 'm'" in e for e in error[m < 0]) and all(e == "" for e in error[m > 0])
    assert np.all(np.isnan(sync.table.column("q_error_max").to_numpy()[m < 0]))
    assert np.all(sync.table.column("q_error_max").to_numpy()[m > 0] > 0)
    assert same_table(pq.read_table(tmp_path / "sync" / "table.parquet"), sync.table)


def test_the_default_cluster_computes_here_while_it_starts_and_gives_the_same_table(tmp_path, small, monkeypatch):
    """scheduler=None: this process computes chunks while the LocalCluster (forked workers) starts, the cluster the
    rest; the table is the synchronous run's, every sample once. The start is held until two chunks are done here,
    and each chunk done here takes 0.5 s more, so that both parts compute some chunks."""
    import inspect
    import threading

    from runtime.studies import engine

    spec = studies.load(small(samples=48, chunk=2))
    sync = studies.run(spec, tmp_path / "sync", scheduler="synchronous", plots=False)
    started, where = threading.Event(), []
    real = engine._client

    def held_client(*args):
        assert started.wait(60)
        return real(*args)

    def on_chunk(i):
        here = any(f.function == "_start_computing" for f in inspect.stack())
        where.append(here)
        if sum(where) >= 2:
            started.set()
        if here:
            time.sleep(0.5)

    monkeypatch.setattr(engine, "_client", held_client)
    r = studies.run(spec, tmp_path / "local", workers=1, plots=False, on_chunk=on_chunk)
    assert r.workers == 1 and not r.failed_chunks and sorted(r.computed) == list(range(spec.n_chunks))
    assert any(where) and not all(where), where  # some chunks here, some on the cluster
    assert same_table(r.table, sync.table) and _samples(r).tolist() == list(range(spec.samples))


@pytest.mark.parametrize("fails_here", [False, True])
def test_the_cluster_takes_over_while_a_chunk_still_computes_here(tmp_path, small, monkeypatch, fails_here):
    """The cluster comes up while this process computes a chunk: the cluster takes the other chunks at once, the
    chunk here is written when it ends (or, where it raises here, computed again by the cluster), every chunk
    exactly once and the table the synchronous run's."""
    import threading

    from runtime.studies import engine

    spec = studies.load(small(samples=24, chunk=2))
    sync = studies.run(spec, tmp_path / "sync", scheduler="synchronous", plots=False)
    computing, up, here = threading.Event(), threading.Event(), []
    real_client, real_chunk = engine._client, engine._chunk_here

    def held_client(*args):
        assert computing.wait(60)
        out = real_client(*args)
        up.set()
        return out

    def slow_chunk(spec_dict, i):  # this process's chunks only: the cluster's tasks call run_chunk_at
        here.append(i)
        computing.set()
        assert up.wait(60)  # the cluster is up before this chunk ends
        time.sleep(0.3)
        if fails_here:
            raise RuntimeError("failed here")
        return real_chunk(spec_dict, i)

    monkeypatch.setattr(engine, "_client", held_client)
    monkeypatch.setattr(engine, "_chunk_here", slow_chunk)
    r = studies.run(spec, tmp_path / "local", workers=1, plots=False)
    assert here == [0]  # one chunk here, running when the cluster came up
    assert not r.failed_chunks and sorted(r.computed) == list(range(spec.n_chunks))  # each chunk written once
    assert same_table(r.table, sync.table) and _samples(r).tolist() == list(range(spec.samples))


def test_a_worker_killed_mid_study_leaves_every_sample_exactly_once(tmp_path, client, small):
    client.wait_for_workers(2, timeout=60)
    spec = studies.load(small(samples=600, chunk=20, duration=5.0))
    addr, pid = next(iter(client.run(os.getpid).items()))
    killed, after = [], []

    def kill_one(i: int) -> None:
        if killed:
            after.append(i)
            return
        killed.append(client.processing()[addr])  # the chunks the worker is running or holds: lost with it
        os.kill(pid, signal.SIGKILL)

    r = studies.run(spec, tmp_path / "kill", scheduler=client, plots=False, on_chunk=kill_one)
    assert killed[0] and len(after) >= 20  # the worker died holding a chunk; the study went on
    assert sorted(_samples(r).tolist()) == list(range(spec.samples)) and r.table.num_rows == spec.samples
    assert not r.failed_chunks and sorted(r.computed) == list(range(30))
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)


def test_an_interrupted_driver_is_resumed_without_recomputing_finished_chunks(tmp_path, client, small):
    # 20 s per sample: in SIMD lanes 5 s took the whole study 0.3 s, and it could end before the interrupt arrived
    spec_path = small(samples=600, chunk=10, duration=20.0)
    out = tmp_path / "study"
    env = {**os.environ, "COMPLIANT_PROGRESS": "0"}
    proc = subprocess.Popen([sys.executable, "-m", "runtime", "sweep", str(spec_path), "--out", str(out),
                             "--workers", "2", "--no-plots"], cwd=ROOT, env=env, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while len(list((out / "chunks").glob("chunk-*.parquet"))) < 3 and time.monotonic() < deadline:
        assert proc.poll() is None, proc.stderr.read()
        time.sleep(0.01)
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=60) == 130, proc.stderr.read()
    assert "rerun the same command to resume" in proc.stderr.read()
    kept = {p.name: p.stat().st_mtime_ns for p in (out / "chunks").glob("chunk-*.parquet")}
    assert 3 <= len(kept) < 60 and not (out / "table.parquet").exists()
    torn = sorted(kept)[-1]  # a half-written file is not a finished chunk
    (out / "chunks" / torn).write_bytes(b"PAR1 torn")
    spec = studies.load(spec_path)
    r = studies.run(spec, out, scheduler=client, plots=False)
    resumed = {chunk_path(out, i).name for i in r.resumed}
    assert resumed == set(kept) - {torn}
    assert {p.name for p in (out / "chunks").glob("*.parquet")} == {chunk_path(out, i).name for i in range(60)}
    assert all(chunk_path(out, i).stat().st_mtime_ns == kept[chunk_path(out, i).name] for i in r.resumed)
    assert sorted(r.computed) == sorted(set(range(60)) - set(r.resumed))
    assert _samples(r).tolist() == list(range(spec.samples))


def test_a_folder_of_another_spec_is_refused(tmp_path, small):
    a = studies.load(small(samples=4, chunk=4))
    studies.run(a, tmp_path / "s", scheduler="synchronous", plots=False)
    b = studies.load(small(samples=8, chunk=4, name="b.toml"))
    with pytest.raises(studies.SpecError, match="holds the results of another spec.*--fresh"):
        studies.run(b, tmp_path / "s", scheduler="synchronous", plots=False)
    assert studies.run(b, tmp_path / "s", scheduler="synchronous", plots=False, fresh=True).table.num_rows == 8


def test_every_module_a_chunk_imports_is_imported_before_the_workers_fork():
    """engine._import_chunk_modules covers every lazy import of the chunk functions (runtime/studies/kernels.py)
    and of the chunk writer: a worker forked while another thread of the driver held a module's import lock would
    wait on it forever."""
    import re
    from pathlib import Path

    from runtime.studies import engine

    root = Path(engine.__file__).resolve().parent
    lazy = set()
    for path, package in ((root / "kernels.py", "runtime.studies"), (root / "engine.py", "runtime.studies")):
        for dots, name, what in re.findall(r"^[ \t]+from (\.*)([\w.]*) import (\w+)", path.read_text(), flags=re.M):
            if dots == "..":
                lazy.add(f"runtime.{name}" if name else "runtime")
            elif dots == ".":
                lazy.add(f"{package}.{name or what}")
            elif name.split(".")[0] not in ("distributed", "dask", "concurrent"):
                lazy.add(name)
        for name in re.findall(r"^[ \t]+import ([\w.]+)", path.read_text(), flags=re.M):
            if name.split(".")[0] not in ("distributed", "dask", "concurrent", "importlib", "logging",
                                          "multiprocessing", "sys", "generated", "re"):
                lazy.add(name)
    lazy.discard("runtime.studies.plots")  # the plots are drawn after the cluster has closed
    assert lazy <= set(engine.CHUNK_MODULES), sorted(lazy - set(engine.CHUNK_MODULES))
