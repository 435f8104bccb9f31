"""Run a study on Dask: one task per chunk, each chunk written as Parquet into the study folder as it finishes.

scheduler: None (a LocalCluster with one single-threaded worker process per core, or `workers`, forked from this
process on Linux, else from a preloaded server process; this process computes chunks while the cluster starts, and
the cluster takes over as soon as it is up), "synchronous"
(every chunk in this process, in order: for debugging), "tcp://host:port" (an existing Dask cluster whose workers
have the project installed), or a distributed.Client. The folder holds study.json (the spec and its digest),
chunks/chunk-NNNNN.parquet and, at the end, table.parquet (every sample, ordered by sample) and summary.json.
A rerun of the same spec resumes: finished chunks are read back, not recomputed; a folder of another spec (or of
the same spec run on another version of its model: the digest holds the model's INPUT_HASH) is refused, and so is
a folder that is neither empty nor a study's. Dask reruns the chunks of a worker that died; the driver writes each
chunk once, so every sample is in the table exactly once.

Nothing holds every sample: a chunk's samples are drawn by the worker that runs it (sampling.chunk), the driver
keeps a few chunks per worker in flight and writes table.parquet by appending the chunk files in order.
A model of a user package ("my_controllers.saft_exp") is imported by each worker as by the driver: the package
must be importable there (its parent folder on the workers' PYTHONPATH, or installed); the driver asks every
worker for the model's input hash before it sends a chunk.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from ..progress import progress
from .kernels import check, model_identity, run_chunk_at
from .spec import Spec, SpecError, check_name


@dataclass
class StudyResult:
    spec: Spec
    folder: Path
    computed: list[int]  # chunk indices computed by this run
    resumed: list[int]  # chunk indices read back from an earlier run
    failed_chunks: dict  # chunk index -> error of a chunk that could not be computed (rerun to retry)
    wall_s: float
    workers: int
    compute_s: float = 0.0  # from the first chunk started (here or sent) to the last one written (no reading back)
    rows: int = 0  # samples in the table
    failed_samples: int = 0
    first_error: str = ""  # the error of the first failed sample
    _table: object = None

    @property
    def table(self):
        """pyarrow.Table, one row per sample ordered by sample (read from the folder on first use); None if no chunk
        finished."""
        if self._table is None and self.rows:
            import pyarrow as pa
            import pyarrow.parquet as pq

            whole = self.folder / "table.parquet"
            if not self.failed_chunks and whole.exists():
                self._table = pq.read_table(whole)
            else:
                done = sorted({*self.computed, *self.resumed})
                self._table = pa.concat_tables([pq.read_table(chunk_path(self.folder, i)).replace_schema_metadata(None)
                                                for i in done])
        return self._table

    @property
    def all_failed(self) -> bool:
        """Every sample ran and failed: the spec, not the samples, is the likely cause."""
        return self.rows > 0 and self.failed_samples == self.rows and not self.failed_chunks


def chunk_path(folder: Path, i: int) -> Path:
    return folder / "chunks" / f"chunk-{i:05d}.parquet"


def _prepare(spec: Spec, folder: Path, fresh: bool) -> None:
    """The study folder, made or checked: a new or empty folder, or one of this study (study.json). A folder with
    other files is never written (nor its Parquet files deleted by --fresh)."""
    meta = folder / "study.json"
    if folder.exists() and not folder.is_dir():
        raise SpecError(f"study {spec.name}: {folder} is a file, not a folder; give another --out")
    if folder.is_dir() and not meta.exists() and any(folder.iterdir()):
        raise SpecError(f"study {spec.name}: {folder} is not empty and holds no study (no study.json): nothing is "
                        "written or deleted there; give a new or empty --out folder")
    if meta.exists() and not fresh:
        try:
            old = json.loads(meta.read_text())
        except (OSError, ValueError):
            old = {}
        if old.get("digest") != spec.digest():
            was = old.get("spec") if isinstance(old.get("spec"), dict) else {}
            now = spec.as_dict()
            if was.get("model_hash") != now["model_hash"] and \
                    {**was, "model_hash": "", "source": ""} == {**now, "model_hash": "", "source": ""}:
                why = (f"of another version of model {spec.model} (input hash {was.get('model_hash') or 'unknown'}, "
                       f"now {spec.model_hash}: it was regenerated or changed)")
            else:
                why = f"of another spec (digest {old.get('digest')}, this spec {spec.digest()})"
            raise SpecError(f"study {spec.name}: {folder} holds the results {why}; give another --out folder, or "
                            "--fresh to discard them")
    folder.mkdir(parents=True, exist_ok=True)
    _write_atomic(meta, json.dumps({"digest": spec.digest(), "spec": spec.as_dict()}, indent=1))  # first: a study's
    if fresh:
        for p in (folder / "chunks").glob("chunk-*.parquet"):
            p.unlink()
        (folder / "table.parquet").unlink(missing_ok=True)
    (folder / "chunks").mkdir(exist_ok=True)


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def _finished(spec: Spec, folder: Path) -> dict[int, np.ndarray]:
    """The chunk files of this spec that are complete and readable, as their status column (a torn file, or one of
    another spec, is removed and recomputed)."""
    import pyarrow.parquet as pq

    done = {}
    for p in sorted((folder / "chunks").glob("chunk-*.parquet")):
        try:
            i = int(p.stem.split("-")[1])
            f = pq.ParquetFile(p)
            ok = i < spec.n_chunks and (f.schema_arrow.metadata or {}).get(b"digest") == spec.digest().encode()
            status = f.read(columns=["status"]).column("status").to_numpy(zero_copy_only=False) if ok else None
        except (OSError, ValueError, IndexError):
            ok = False
        if ok:
            done[i] = status
        else:
            p.unlink()
    return done


def _to_table(spec: Spec, i: int, cols: dict):
    import pyarrow as pa

    t = pa.table({k: pa.array(v.tolist() if v.dtype == object else v) for k, v in cols.items()})
    return t.replace_schema_metadata({b"digest": spec.digest().encode(), b"chunk": str(i).encode()})


def _write_chunk(spec: Spec, folder: Path, i: int, cols: dict) -> None:
    import pyarrow.parquet as pq

    t = _to_table(spec, i, cols)
    p = chunk_path(folder, i)
    tmp = p.with_name(f".{p.name}.{os.getpid()}.tmp")
    pq.write_table(t, tmp)
    os.replace(tmp, p)  # a chunk file exists only complete


def _write_whole(spec: Spec, folder: Path) -> None:
    """table.parquet: the chunk files appended in order, one chunk in memory at a time."""
    import pyarrow.parquet as pq

    path = folder / "table.parquet"
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    writer = None
    try:
        for i in range(spec.n_chunks):
            t = pq.read_table(chunk_path(folder, i)).replace_schema_metadata(None)
            if writer is None:
                writer = pq.ParquetWriter(tmp, t.schema)
            writer.write_table(t)
    finally:
        if writer is not None:
            writer.close()
    os.replace(tmp, path)


# The local cluster's periodic work, made rarer: its scheduler and nannies run in this process and its workers
# beside the chunks, on the same cores (2 vCPUs may even share one core: any thread on one slows the other). Dask's
# defaults: the event-loop health check every 20 ms in every server, the worker's profiler every 10 ms, the
# nanny's memory check every 100 ms, the system monitor every 500 ms, work stealing (equal chunks, queued on the
# scheduler: nothing to steal).
QUIET = {"distributed.admin.tick.interval": "500ms", "distributed.worker.profile.enabled": False,
         "distributed.worker.memory.monitor-interval": "1s", "distributed.admin.system-monitor.interval": "2s",
         "distributed.scheduler.work-stealing": False}


def _start_method() -> str:
    """How the local workers start: "fork" on Linux with Python < 3.12 (a worker is a copy of this process, which
    has imported Dask, the chunk function and the model and loaded its library: it starts in about 0.1 s, where a
    cold forkserver spends 1.5-3 s of a core importing them while this process computes; Dask forks from a thread
    of its own while a chunk computes here, so every module a chunk imports is imported first, by
    _import_chunk_modules, and no import lock is held at the fork), else "forkserver" where there is one (see
    _forkserver; Python 3.12 deprecates fork in a process with threads), else "spawn"."""
    import multiprocessing
    import sys

    methods = multiprocessing.get_all_start_methods()
    if sys.platform.startswith("linux") and "fork" in methods and sys.version_info < (3, 12):
        return "fork"
    return "forkserver" if "forkserver" in methods else "spawn"


# what the chunk functions import on first use (a worker needs them), and with the writing of a chunk (the driver
# does that) what a chunk imports (tests/studies check the list against kernels.py and engine.py)
KERNEL_MODULES = ("runtime.studies.kernels", "runtime.studies.sampling", "runtime.c_estimator", "runtime.collision",
                  "runtime.controllers", "runtime.estimation", "runtime.references", "runtime.scenarios",
                  "runtime.scenarios.estimation", "runtime.sensors", "runtime.simulate", "dataclasses")
CHUNK_MODULES = (*KERNEL_MODULES, "pyarrow", "pyarrow.parquet")


def _model_module(model: str) -> str:
    """The module of a study's model: a built-in's under generated, a user's by its dotted name."""
    return model if "." in model else f"generated.{model}"


def _import_chunk_modules(model: str) -> None:
    """Every module a chunk imports on first use, and the study's model, imported by this thread before a chunk
    computes in another one and Dask forks the workers from a third: a child forked while a thread held a
    module's import lock would wait on it forever."""
    import importlib

    for name in (*CHUNK_MODULES, _model_module(model)):
        importlib.import_module(name)


def _forkserver(model: str) -> None:
    """The local workers are forked from one server process (multiprocessing's forkserver, started once per driver
    process by the first cluster's first worker) that has imported Dask, the chunk function, the sampling and the
    study's model: a worker starts without importing them again (about 2 s of CPU each with spawn, Dask's default),
    and a second study in the same process starts its workers in a fraction of a second. Each worker still gets
    the driver's current sys.path and main module (as with spawn); a module that fails to import here is left to
    the worker (the import error is then reported by _check_workers)."""
    import multiprocessing

    import distributed.utils

    distributed.utils.get_mp_context()  # Dask sets its own preload list on the first call: ours replaces it after
    multiprocessing.get_context("forkserver").set_forkserver_preload(
        ["distributed", "distributed.worker", "distributed.nanny", "dask", "cloudpickle", "msgpack", "tornado",
         "toolz", "numpy", *KERNEL_MODULES, _model_module(model)])


def _client(scheduler, workers: int | None, model: str = ""):
    """(client, cluster to close or None, close client?) for the scheduler argument."""
    from distributed import Client, LocalCluster

    if scheduler is None or scheduler == "local":
        import logging

        import dask

        n = workers or os.cpu_count() or 1
        method = _start_method()
        with dask.config.set({"distributed.worker.multiprocessing-method": method, **QUIET}):
            if method == "forkserver":
                _forkserver(model)
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0",
                                   scheduler_kwargs={"dashboard": False},
                                   silence_logs=logging.ERROR)
        return Client(cluster), cluster, True
    if isinstance(scheduler, str):
        if not scheduler.startswith(("tcp://", "tls://", "ws://", "inproc://")):
            raise SpecError(f"--scheduler must be 'synchronous', 'local' or an address tcp://host:port, got "
                            f"{scheduler!r}")
        try:
            return Client(scheduler, timeout=30), None, True
        except OSError as exc:
            raise SpecError(f"--scheduler {scheduler}: no Dask scheduler answers there ({exc}); start one "
                            "(dask scheduler; dask worker ADDRESS on each machine) or leave --scheduler out") from None
    return scheduler, None, False  # a distributed.Client


def _chunk_here(spec_dict: dict, i: int) -> dict:
    """A chunk computed by this process while the cluster starts (the cluster's tasks call run_chunk_at)."""
    return run_chunk_at(spec_dict, i)


def _start_computing(spec_dict: dict, todo: list[int], workers: int | None, model: str, done: Callable):
    """_client for a LocalCluster of this machine, started in a thread while this process computes chunks of todo
    (removed from it, handed to done) in order, each in a thread of its own: the cores would otherwise wait for the
    cluster's start (its worker processes starting, 0.1-3 s). Returns (client, cluster, close, running): running is
    None, or (i, future) of the chunk still computing here when the cluster came up (the cluster takes the others
    at once; run() hands it to done when it ends). A chunk that raises here is put back in todo, to be computed and
    reported by the cluster as any other. Ctrl-C waits for the start, then closes the cluster."""
    import concurrent.futures

    _import_chunk_modules(model)
    pool = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="study-cluster-start")
    starting = pool.submit(_client, None, workers, model)
    pool.shutdown(wait=False)
    here = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="study-chunk-here")
    running = None
    try:
        while todo and not starting.done():
            i = todo.pop(0)
            fut = here.submit(_chunk_here, spec_dict, i)
            concurrent.futures.wait([fut, starting], return_when=concurrent.futures.FIRST_COMPLETED)
            if not fut.done():  # the cluster is up: it computes the rest while this chunk ends here
                running = (i, fut)
                break
            if fut.exception() is not None:  # the cluster computes it again and reports its error
                todo.insert(0, i)
                break
            done(i, fut.result())
        client, cluster, close = starting.result()
        return client, cluster, close, running
    except BaseException:
        if running is not None:
            running[1].cancel()
        if not starting.cancelled() and starting.exception() is None:
            client, cluster, _ = starting.result()
            client.close()
            cluster.close()
        raise
    finally:
        here.shutdown(wait=False)


def _check_workers(spec: Spec, client) -> None:
    """Every worker imports the spec's model, the same version (input hash) as the driver."""
    for addr, have in client.run(model_identity, spec.model).items():
        if have != spec.model_hash:
            where = "cannot import it" if have.startswith("error") else f"has another version of it (input hash {have})"
            raise SpecError(f"study {spec.name}: worker {addr} {where}: model {spec.model} (input hash "
                            f"{spec.model_hash} here){': ' + have[7:] if have.startswith('error') else ''}; every "
                            "worker needs the same generated package importable (on its PYTHONPATH, or installed)")


def run(spec: Spec, folder: str | Path | None = None, *, scheduler=None, workers: int | None = None,
        fresh: bool = False, plots: bool = True, on_chunk: Callable[[int], None] | None = None,
        max_memory_gib: float | None = None) -> StudyResult:
    """Run (or resume) the study into `folder` (default studies/<name>); see the module doc. max_memory_gib: the
    bound on each memory estimate of the study (kernels.memory; default spec.DEFAULT_MAX_MEMORY_GIB)."""
    t0 = time.perf_counter()
    check_name(spec.name, spec.source or spec.name)
    spec = check(spec, max_memory_gib)  # a spec built or replaced in Python is checked as a parsed one
    folder = Path(folder) if folder is not None else Path("studies") / spec.name
    _prepare(spec, folder, fresh)
    n_chunks = spec.n_chunks
    size = [min(spec.chunk, spec.samples - i * spec.chunk) for i in range(n_chunks)]
    statuses = _finished(spec, folder)
    resumed, computed, failed = sorted(statuses), [], {}
    todo = [i for i in range(n_chunks) if i not in statuses]
    spec_dict = spec.as_dict()
    n_workers = 1
    errors: dict[int, str] = {}  # the first failed sample's error per computed chunk
    with progress(spec.samples, spec.name, unit="sample") as bar:
        bar.update(sum(size[i] for i in resumed))
        bad, t_done = sum(int(np.count_nonzero(s == "failed")) for s in statuses.values()), [0.0]

        def done(i: int, cols: dict) -> None:
            nonlocal bad
            _write_chunk(spec, folder, i, cols)
            statuses[i] = cols["status"]
            computed.append(i)
            t_done[0] = time.perf_counter()
            failed_here = np.flatnonzero(cols["status"] == "failed")
            if failed_here.size:
                errors[i] = str(cols["error"][failed_here[0]])
            bad += int(failed_here.size)
            bar.update(len(cols["sample"]))
            bar.set_postfix_str(f"{bad} failed")
            if on_chunk is not None:
                on_chunk(i)

        t_first = time.perf_counter()
        if todo and scheduler == "synchronous":
            for i in todo:
                done(i, run_chunk_at(spec_dict, i))
        elif todo:
            from distributed import as_completed

            running = None
            if scheduler is None or scheduler == "local":
                client, cluster, close, running = _start_computing(spec_dict, todo, workers, spec.model, done)
            else:
                client, cluster, close = _client(scheduler, workers, spec.model)
            try:
                n_workers = len(client.scheduler_info()["workers"])
                _check_workers(spec, client)
                if not computed and running is None:  # else the compute part began with this process's first chunk
                    t_first = time.perf_counter()
                pending, futures = list(todo), {}
                window = max(4 * n_workers, 8)  # chunks in flight: every worker busy, the driver holding few

                def submit() -> None:
                    i = pending.pop(0) if pending else None
                    if i is not None:
                        fut = client.submit(run_chunk_at, spec_dict, i, key=f"{spec.name}-{spec.digest()}-{i}",
                                            retries=1)
                        futures[fut] = i
                        queue.add(fut)

                queue = as_completed()
                for _ in range(window):
                    submit()
                if running is not None:  # the chunk still computing here when the cluster came up
                    i, fut = running
                    running = None
                    if fut.exception() is None:
                        done(i, fut.result())
                    else:  # the cluster computes it again and reports its error
                        pending.append(i)
                        if len(futures) < window:
                            submit()
                for fut in queue:
                    i = futures.pop(fut)
                    if fut.status == "error":
                        failed[i] = f"{type(fut.exception()).__name__}: {fut.exception()}"
                    else:
                        done(i, fut.result())
                    fut.release()
                    submit()
            finally:
                if close:
                    client.close()
                if cluster is not None:
                    cluster.close()
    if not failed and statuses:
        _write_whole(spec, folder)
    wall = time.perf_counter() - t0
    rows = sum(len(s) for s in statuses.values())
    first = next((errors[i] for i in sorted(errors)), "")
    if not first and bad:  # the failures are in resumed chunks
        import pyarrow.parquet as pq

        for i in sorted(statuses):
            if np.any(statuses[i] == "failed"):
                t = pq.read_table(chunk_path(folder, i), columns=["status", "error"])
                first = str(t.column("error")[int(np.flatnonzero(statuses[i] == "failed")[0])])
                break
    result = StudyResult(spec, folder, sorted(computed), resumed, failed, wall, n_workers,
                         max(t_done[0] - t_first, 0.0), rows=rows, failed_samples=bad, first_error=first)
    summary = {"study": spec.name, "digest": spec.digest(), "model": spec.model, "model_hash": spec.model_hash,
               "samples": spec.samples, "chunks": n_chunks,
               "computed_chunks": len(computed), "resumed_chunks": len(resumed), "failed_chunks": failed,
               "failed_samples": bad if rows else None, "first_error": first, "wall_s": wall,
               "compute_s": result.compute_s,
               "workers": n_workers, "scheduler": scheduler if isinstance(scheduler, str) or scheduler is None
               else "client"}
    _write_atomic(folder / "summary.json", json.dumps(summary, indent=1))
    if plots and rows and not failed:
        from .plots import plot_study

        plot_study(result)
    return result


def load_table(folder: str | Path):
    """The table of a finished study folder (table.parquet) as a pyarrow.Table."""
    import pyarrow.parquet as pq

    return pq.read_table(Path(folder) / "table.parquet")
