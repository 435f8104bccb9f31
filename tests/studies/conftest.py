"""A real Dask LocalCluster with 2 worker processes, shared by the tests of this folder, and small study specs."""

from __future__ import annotations

import logging

import pytest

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


@pytest.fixture(scope="session")
def client():
    distributed = pytest.importorskip("distributed")
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0",
                                       scheduler_kwargs={"dashboard": False}, silence_logs=logging.ERROR)
    c = distributed.Client(cluster)
    yield c
    c.close()
    cluster.close()
