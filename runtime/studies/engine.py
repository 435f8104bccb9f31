"""Run a study on Dask: one task per chunk, each chunk written as Parquet into the study folder as it finishes.

scheduler: None (a LocalCluster with one single-threaded worker process per core, or `workers`), "synchronous"
(every chunk in this process, in order: for debugging), "tcp://host:port" (an existing Dask cluster whose workers
have the project installed), or a distributed.Client. The folder holds study.json (the spec and its digest),
chunks/chunk-NNNNN.parquet and, at the end, table.parquet (every sample, ordered by sample) and summary.json.
A rerun of the same spec resumes: finished chunks are read back, not recomputed; a folder of another spec is
refused. Dask reruns the chunks of a worker that died; the driver writes each chunk once, so every sample is
in the table exactly once.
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
from . import sampling
from .kernels import run_chunk
from .spec import Spec, SpecError


@dataclass
class StudyResult:
    spec: Spec
    folder: Path
    table: object  # pyarrow.Table, one row per sample
    computed: list[int]  # chunk indices computed by this run
    resumed: list[int]  # chunk indices read back from an earlier run
    failed_chunks: dict  # chunk index -> error of a chunk that could not be computed (rerun to retry)
    wall_s: float
    workers: int
    compute_s: float = 0.0  # from the first chunk sent to the last one written (no cluster start, no reading back)

    @property
    def failed_samples(self) -> int:
        return int(np.count_nonzero(self.table.column("status").to_numpy(zero_copy_only=False) == "failed"))


def chunk_path(folder: Path, i: int) -> Path:
    return folder / "chunks" / f"chunk-{i:05d}.parquet"


def _prepare(spec: Spec, folder: Path, fresh: bool) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    meta = folder / "study.json"
    if meta.exists() and not fresh:
        try:
            old = json.loads(meta.read_text()).get("digest")
        except (OSError, ValueError):
            old = None
        if old != spec.digest():
            raise SpecError(f"study {spec.name}: {folder} holds the results of another spec (digest {old}, this spec "
                            f"{spec.digest()}); give another --out folder, or --fresh to discard them")
    if fresh:
        for p in (folder / "chunks").glob("*.parquet"):
            p.unlink()
    (folder / "chunks").mkdir(exist_ok=True)
    _write_atomic(meta, json.dumps({"digest": spec.digest(), "spec": spec.as_dict()}, indent=1))


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def _finished(spec: Spec, folder: Path, n_chunks: int) -> dict[int, object]:
    """The chunk files of this spec that are complete and readable (a torn file is recomputed)."""
    import pyarrow.parquet as pq

    done = {}
    for i in range(n_chunks):
        p = chunk_path(folder, i)
        if not p.exists():
            continue
        try:
            t = pq.read_table(p)
            ok = (t.schema.metadata or {}).get(b"digest") == spec.digest().encode()
        except (OSError, ValueError):
            ok = False
        if ok:
            done[i] = t
        else:
            p.unlink()
    return done


def _to_table(spec: Spec, i: int, cols: dict):
    import pyarrow as pa

    t = pa.table({k: pa.array(v.tolist() if v.dtype == object else v) for k, v in cols.items()})
    return t.replace_schema_metadata({b"digest": spec.digest().encode(), b"chunk": str(i).encode()})


def _write_chunk(spec: Spec, folder: Path, i: int, cols: dict):
    import pyarrow.parquet as pq

    t = _to_table(spec, i, cols)
    p = chunk_path(folder, i)
    tmp = p.with_name(f".{p.name}.{os.getpid()}.tmp")
    pq.write_table(t, tmp)
    os.replace(tmp, p)  # a chunk file exists only complete
    return t


def _client(scheduler, workers: int | None):
    """(client, cluster to close or None, close client?) for the scheduler argument."""
    from distributed import Client, LocalCluster

    if scheduler is None or scheduler == "local":
        import logging

        n = workers or os.cpu_count() or 1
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


def run(spec: Spec, folder: str | Path | None = None, *, scheduler=None, workers: int | None = None,
        fresh: bool = False, plots: bool = True, on_chunk: Callable[[int], None] | None = None) -> StudyResult:
    """Run (or resume) the study into `folder` (default studies/<name>); see the module doc."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    t0 = time.perf_counter()
    folder = Path(folder) if folder is not None else Path("studies") / spec.name
    _prepare(spec, folder, fresh)
    parts = sampling.chunks(spec, sampling.samples(spec))
    tables = _finished(spec, folder, len(parts))
    resumed, computed, failed = sorted(tables), [], {}
    todo = [i for i in range(len(parts)) if i not in tables]
    spec_dict = spec.as_dict()
    n_workers = 1
    with progress(spec.samples, spec.name, unit="sample") as bar:
        bar.update(sum(len(parts[i]["sample"]) for i in resumed))
        bad, t_done = 0, [0.0]

        def done(i: int, cols: dict) -> None:
            nonlocal bad
            tables[i] = _write_chunk(spec, folder, i, cols)
            computed.append(i)
            t_done[0] = time.perf_counter()
            bad += int(np.count_nonzero(cols["status"] == "failed"))
            bar.update(len(cols["sample"]))
            bar.set_postfix_str(f"{bad} failed")
            if on_chunk is not None:
                on_chunk(i)

        t_first = time.perf_counter()
        if todo and scheduler == "synchronous":
            for i in todo:
                done(i, run_chunk(spec_dict, parts[i]))
        elif todo:
            from distributed import as_completed

            client, cluster, close = _client(scheduler, workers)
            try:
                n_workers = len(client.scheduler_info()["workers"])
                t_first = time.perf_counter()
                futures = {client.submit(run_chunk, spec_dict, parts[i], key=f"{spec.name}-{spec.digest()}-{i}",
                                         retries=1): i for i in todo}
                for fut in as_completed(futures):
                    i = futures[fut]
                    if fut.status == "error":
                        failed[i] = f"{type(fut.exception()).__name__}: {fut.exception()}"
                        continue
                    done(i, fut.result())
            finally:
                if close:
                    client.close()
                if cluster is not None:
                    cluster.close()
    order = sorted(tables)
    table = pa.concat_tables([tables[i].replace_schema_metadata(None) for i in order]) if order else None
    if not failed and table is not None:
        pq.write_table(table, folder / "table.parquet")
    wall = time.perf_counter() - t0
    result = StudyResult(spec, folder, table, sorted(computed), resumed, failed, wall, n_workers,
                         max(t_done[0] - t_first, 0.0))
    summary = {"study": spec.name, "digest": spec.digest(), "samples": spec.samples, "chunks": len(parts),
               "computed_chunks": len(computed), "resumed_chunks": len(resumed), "failed_chunks": failed,
               "failed_samples": result.failed_samples if table is not None else None, "wall_s": wall,
               "compute_s": result.compute_s,
               "workers": n_workers, "scheduler": scheduler if isinstance(scheduler, str) or scheduler is None
               else "client"}
    _write_atomic(folder / "summary.json", json.dumps(summary, indent=1))
    if plots and table is not None and not failed:
        from .plots import plot_study

        plot_study(result)
    return result


def load_table(folder: str | Path):
    """The table of a finished study folder (table.parquet) as a pyarrow.Table."""
    import pyarrow.parquet as pq

    return pq.read_table(Path(folder) / "table.parquet")
