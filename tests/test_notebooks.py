"""The example notebooks in docs/examples run from top to bottom.

Each is executed in a fresh Jupyter kernel (nbclient, kernel "python3" from
ipykernel in this environment) at a small size: the notebooks read
``MECJAX_NOTEBOOK_SMALL=1`` and shrink their batch sizes, steps and
iterations. Their run time is mostly XLA compilation, which is single
threaded, so two notebooks run at a time (each in its own process). The
notebooks are kept in git without outputs; that is checked too (the
documentation shows them unexecuted).
"""

from __future__ import annotations

import concurrent.futures
import os
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "docs" / "examples"
NOTEBOOKS = sorted(EXAMPLES.glob("*.ipynb"))

nbformat = pytest.importorskip("nbformat")

# Executes one notebook (argv[1]) in a fresh kernel, working directory argv[3],
# and writes the executed notebook to argv[2]; a failing cell exits non-zero
# with nbclient's message (the cell and its traceback).
_RUNNER = """
import sys, nbformat
from nbclient import NotebookClient
nb = nbformat.read(sys.argv[1], as_version=4)
NotebookClient(nb, kernel_name="python3", timeout=600,
               resources={"metadata": {"path": sys.argv[3]}}).execute()
nbformat.write(nb, sys.argv[2])
"""


def _execute(path: Path, out_dir: Path):
    work = out_dir / f"{path.stem}_cwd"
    work.mkdir()
    out = out_dir / path.name
    env = {**os.environ, "MECJAX_NOTEBOOK_SMALL": "1"}
    proc = subprocess.run(
        [sys.executable, "-c", _RUNNER, str(path), str(out), str(work)],
        capture_output=True, text=True, timeout=900, env=env,
    )
    return proc, out, work


@pytest.fixture(scope="module")
def executed(tmp_path_factory):
    """Run every notebook (two at a time); map name -> (process, executed path, working dir)."""
    pytest.importorskip("nbclient")
    pytest.importorskip("ipykernel")
    out_dir = tmp_path_factory.mktemp("notebooks")
    # Longest first, so that the two workers finish together.
    order = sorted(NOTEBOOKS, key=lambda p: p.stat().st_size, reverse=True)
    with concurrent.futures.ThreadPoolExecutor(max_workers=2) as pool:
        futures = {p.name: pool.submit(_execute, p, out_dir) for p in order}
        return {name: f.result() for name, f in futures.items()}


def test_there_are_notebooks():
    names = {p.name for p in NOTEBOOKS}
    for name in ("batch_simulation.ipynb", "identification.ipynb", "trajectory_optimisation.ipynb", "paper_study.ipynb"):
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
def test_notebook_executes(path, executed):
    proc, out, work = executed[path.name]
    assert proc.returncode == 0, f"{path.name} failed:\n{proc.stderr[-6000:]}"
    nb = nbformat.read(out, as_version=4)
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    # Every notebook prints its results and draws at least one figure.
    assert any(o.output_type == "stream" for o in outputs), f"{path.name} printed nothing"
    assert any("image/png" in o.get("data", {}) for o in outputs), f"{path.name} drew no figure"
    # ... and writes nothing into its working directory.
    written = sorted(p.name for p in work.iterdir() if not p.name.startswith("."))
    assert not written, f"{path.name} wrote files: {written}"
