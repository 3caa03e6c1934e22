"""The example notebooks in docs/examples run from top to bottom.

Each is executed in a fresh Jupyter kernel (nbclient, kernel "python3" from
ipykernel in this environment) at a small size: the notebooks read
``MECJAX_NOTEBOOK_SMALL=1`` and shrink their batch sizes, steps and
iterations. The notebooks are kept in git without outputs; that is checked
too (the documentation shows them unexecuted).
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "docs" / "examples"
NOTEBOOKS = sorted(EXAMPLES.glob("*.ipynb"))

nbformat = pytest.importorskip("nbformat")


def test_there_are_notebooks():
    names = {p.name for p in NOTEBOOKS}
    for name in ("batch_simulation.ipynb", "trajectory_optimisation.ipynb", "paper_study.ipynb"):
        assert name in names


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_is_stored_without_outputs(path):
    nb = nbformat.read(path, as_version=4)
    nbformat.validate(nb)
    for i, cell in enumerate(nb.cells):
        if cell.cell_type == "code":
            assert cell.outputs == [], f"{path.name}: cell {i} has outputs stored in git; strip them"
            assert cell.execution_count is None, f"{path.name}: cell {i} has an execution count"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_executes(path, tmp_path, monkeypatch):
    nbclient = pytest.importorskip("nbclient")
    pytest.importorskip("ipykernel")
    # The kernel inherits this process's environment.
    monkeypatch.setenv("MECJAX_NOTEBOOK_SMALL", "1")
    nb = nbformat.read(path, as_version=4)
    client = nbclient.NotebookClient(
        nb,
        kernel_name="python3",
        timeout=600,
        resources={"metadata": {"path": str(tmp_path)}},  # the notebooks' working directory
    )
    client.execute()  # raises CellExecutionError, with the cell and the traceback, on failure
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.output_type == "error"]
    assert not errors
    # Every notebook prints its results and draws at least one figure.
    kinds = {o.output_type for c in nb.cells if c.cell_type == "code" for o in c.outputs}
    assert "stream" in kinds
    images = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs if "image/png" in o.get("data", {})]
    assert images, f"{path.name} drew no figure"
    assert list(tmp_path.iterdir()) == [] or all(p.name.startswith(".") for p in tmp_path.iterdir()), (
        f"{path.name} wrote files into its working directory: {sorted(p.name for p in tmp_path.iterdir())}"
    )
