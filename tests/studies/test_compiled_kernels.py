"""The collision and estimation kernels on their compiled loops against the Python loops they replace
(kernels._collision_python, _estimation_python: one simulate / measure per sample), on short studies: every
metric equal to 1e-10, the failing samples failing alike; and runtime/studies without import cycles."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np

from runtime.studies import kernels, sampling, spec

COLLISION = """
name = "collision_short"
kind = "collision"
model = "vsa2"
duration = 1.0
period = 1e-3
substeps = 10
seed = 3
chunk = 8
[template]
contact_time = 0.7
[space]
method = "grid"
[space.axes]
"encoder_counts" = { values = [1024, 65536] }
"obstacle_stiffness" = { values = [0.0, 100.0] }
"threshold_factor" = { values = [1.5, 3.0] }
"""

ESTIMATION = """
name = "estimation_short"
kind = "estimation"
model = "vsa2"
duration = 6.0
period = 1e-3
substeps = 10
seed = 4
chunk = 4
[space]
method = "grid"
[space.axes]
"excitation" = { values = [1.0, 2.0] }
"encoder_counts" = { values = [1024] }
"torque_noise" = { values = [1e-4, 1e-2] }
"""


def _same(a: dict, b: dict, metrics) -> None:
    assert a["error"] == b["error"]
    for m in metrics:
        np.testing.assert_allclose(a[m], b[m], rtol=0, atol=1e-10, equal_nan=True, err_msg=m)


def test_collision_kernel_equals_the_python_loop():
    s = spec.parse(COLLISION)
    cols = sampling.chunk(s, 0)
    a, b = kernels._collision(s, cols), kernels._collision_python(s, cols)
    _same(a, b, kernels.METRICS["collision"])
    bad = cols["obstacle_stiffness"] == 0.0  # CompliantObstacle refuses K = 0: those samples fail, the others run
    assert all("stiffness must be > 0" in e for e in np.array(a["error"])[bad])
    assert all(e == "" for e in np.array(a["error"])[~bad]) and np.nansum(a["detected"]) >= 1


def test_estimation_kernel_equals_the_python_loop():
    s = spec.parse(ESTIMATION)
    cols = sampling.chunk(s, 0)
    a, b = kernels._estimation(s, cols), kernels._estimation_python(s, cols)
    _same(a, b, kernels.METRICS["estimation"])
    assert a["error"] == [""] * 4 and np.all(np.isfinite(a["residual_msrep_percent"]))


def _imports(path: Path) -> set[str]:
    """The sibling modules of runtime/studies a module imports (at any level of its code)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.level == 1:
            out |= {node.module} if node.module else {a.name for a in node.names}
    return out


def test_runtime_studies_has_no_import_cycle():
    folder = Path(kernels.__file__).parent
    graph = {p.stem: _imports(p) for p in folder.glob("*.py")}
    assert "spec" not in graph["kernels"]  # the cycle of issue 27: spec -> kernels -> spec

    def visit(node, path):
        for nxt in graph.get(node, ()):
            assert nxt not in path, f"import cycle: {' -> '.join([*path, nxt])}"
            visit(nxt, [*path, nxt])

    for module in graph:
        if module != "__init__":
            visit(module, [module])


def test_a_collision_chunk_is_sized_as_its_rows():
    """The compiled loop holds every period of every sample of a chunk: a chunk too large for the memory limit is
    refused before anything runs, with the fix."""
    import pytest

    big = COLLISION.replace("chunk = 8", "chunk = 5000").replace("duration = 1.0", "duration = 1000.0")
    with pytest.raises(spec.SpecError, match=r"one chunk of 5000 samples on a worker \(duration = 1000 s at period "
                                             r"0.001 s is 1e\+06 control periods\) needs about 3\d\d GiB, over the "
                                             r"limit of 4 GiB; shorten duration, lengthen period or lower chunk"):
        spec.parse(big)
    assert spec.parse(COLLISION).chunk == 8
