"""notebooks/: every notebook (the derivation notebooks "under the hood" and the tutorials in notebooks/tutorials/)
executes without error, and the committed ones carry no outputs."""

from __future__ import annotations

import time

import nbformat
import pytest
from nbclient import NotebookClient

from conftest import ROOT

NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb")) + sorted((ROOT / "notebooks" / "tutorials").glob("*.ipynb"))
# one per typology, and the multi-dof arm (issue 8)
EXPECTED = {"saft.ipynb", "antagonistic_vsa.ipynb", "serial_vsa.ipynb", "arm.ipynb"}
# the tutorials on the public API (issue 27)
TUTORIALS = {"define_your_actuator.ipynb", "your_robot_from_urdf.ipynb", "study_over_your_model.ipynb",
             "c_in_your_loop.ipynb"}


def test_one_notebook_per_typology():
    assert EXPECTED <= {p.name for p in NOTEBOOKS if p.parent.name == "notebooks"}


def test_the_tutorials_are_there():
    assert TUTORIALS <= {p.name for p in NOTEBOOKS if p.parent.name == "tutorials"}


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_committed_notebook_has_no_outputs(path):
    nb = nbformat.read(path, as_version=4)
    nbformat.validate(nb)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert code, f"{path.name} has no code cells"
    dirty = [i for i, c in enumerate(nb.cells)
             if c.cell_type == "code" and (c.outputs or c.execution_count is not None)]
    assert not dirty, (f"{path.name}: cells {dirty} have outputs or execution counts; clear them with "
                       f".venv/bin/python notebooks/clear_outputs.py")


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_executes(path):
    """Run every cell in a fresh python3 kernel of this interpreter (ipykernel is a test dependency); any
    exception, including a failed assert inside the notebook, fails the test. Each must run within 60 s."""
    nb = nbformat.read(path, as_version=4)
    client = NotebookClient(nb, timeout=120, kernel_name="python3", allow_errors=False,
                            resources={"metadata": {"path": str(path.parent)}})
    t0 = time.perf_counter()
    client.execute()  # raises CellExecutionError with the cell and its traceback
    elapsed = time.perf_counter() - t0
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    assert any(o.get("output_type") == "display_data" and "image/png" in o.get("data", {}) for o in outputs), \
        f"{path.name} shows no plot"
    assert elapsed < 60, f"{path.name} took {elapsed:.0f} s"
