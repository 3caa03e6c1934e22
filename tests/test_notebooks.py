"""The example notebooks in docs/examples run from top to bottom, and the
documentation site shows them with their outputs.

The notebooks are kept in git without outputs. Building the site executes
them (docs/hooks/notebooks.py: each in a fresh Jupyter kernel and an empty
working directory, two or more at a time) and renders the executed copies.
The site is built once per test session (tests/docs_site.py, shared with
tests/test_docs.py) at small size: the notebooks read
``MECJAX_NOTEBOOK_SMALL=1`` and shrink their batch sizes, steps and
iterations. These tests check the built pages and the executed notebooks
the site holds next to them; the hook's own checks (a failing cell, a file
left in the working directory) are tested on small notebooks made here.
"""

from __future__ import annotations

import base64
import html
import importlib.util
import re
from pathlib import Path

import pytest
from docs_site import ROOT, build_site

# One worker builds the site for all of these tests (pytest -n 2 --dist loadgroup).
pytestmark = pytest.mark.xdist_group("site")

EXAMPLES = ROOT / "docs" / "examples"
NOTEBOOKS = sorted(EXAMPLES.glob("*.ipynb"))

nbformat = pytest.importorskip("nbformat")

_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    """The built site (the notebooks executed at small size)."""
    for module in ("mkdocs", "nbclient", "ipykernel"):
        pytest.importorskip(module)
    proc, out = build_site(tmp_path_factory.getbasetemp())
    assert proc.returncode == 0, f"mkdocs build --strict failed:\n{proc.stdout}\n{proc.stderr[-20000:]}"
    return out


def _code_cells(nb):
    return [c for c in nb.cells if c.cell_type == "code"]


def _page_text(page_html: str) -> str:
    """What a reader sees of a page: the text without tags, entities decoded."""
    return html.unescape(re.sub(r"<[^>]+>", "", page_html))


def test_there_are_notebooks():
    names = {p.name for p in NOTEBOOKS}
    for name in ("batch_simulation.ipynb", "identification.ipynb", "trajectory_optimisation.ipynb", "paper_study.ipynb",
                 "mpc.ipynb", "policy_learning.ipynb"):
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
def test_notebook_enables_float64_itself(path):
    """mecjax never changes JAX's configuration, so each notebook asks for float64 in its first cell."""
    first = _code_cells(nbformat.read(path, as_version=4))[0].source
    assert 'jax.config.update("jax_enable_x64", True)' in first, f"{path.name} does not enable float64"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_site_notebook_is_this_one_executed(path, site):
    """The notebook the site holds next to the page is the stored one, run to the end without error."""
    executed = site / "examples" / path.stem / path.name
    assert executed.is_file(), f"the site has no {executed.relative_to(site)}"
    nb = nbformat.read(executed, as_version=4)
    source_cells = _code_cells(nbformat.read(path, as_version=4))
    cells = _code_cells(nb)
    assert [c.source for c in cells] == [c.source for c in source_cells], f"{path.name}: not the stored notebook"
    for i, cell in enumerate(cells):
        assert cell.execution_count is not None, f"{path.name}: code cell {i + 1} did not run"
        errors = [o for o in cell.outputs if o.output_type == "error"]
        assert not errors, f"{path.name}: code cell {i + 1} raised {errors[0].get('ename')}: {errors[0].get('evalue')}"
    outputs = [o for c in cells for o in c.outputs]
    assert any(o.output_type == "stream" for o in outputs), f"{path.name} printed nothing"
    # Every cell that shows a figure has it among its outputs, as a PNG.
    for i, cell in enumerate(cells):
        if "plt.show()" in cell.source:
            pngs = [o for o in cell.outputs if "image/png" in o.get("data", {})]
            assert pngs, f"{path.name}: code cell {i + 1} shows a figure but has no PNG output"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_built_page_shows_the_outputs(path, site):
    """The page shows the executed notebook's figures (embedded PNG images) and printed results."""
    page = (site / "examples" / path.stem / "index.html").read_text()
    nb = nbformat.read(site / "examples" / path.stem / path.name, as_version=4)
    outputs = [o for c in _code_cells(nb) for o in c.outputs]

    images = re.findall(r'<img[^>]*src="data:image/png;base64,([^"]+)"', page)
    n_png = sum("image/png" in o.get("data", {}) for o in outputs)
    assert n_png >= 1 and len(images) == n_png, f"{path.name}: {len(images)} images on the page, {n_png} figures"
    for data in images:
        image = base64.b64decode(data)
        assert image.startswith(_PNG_MAGIC) and len(image) > 5000, f"{path.name}: an image is not a real PNG figure"

    text = _page_text(page)
    assert "Traceback" not in text, f"{path.name}: the page shows a traceback"
    printed = [line.strip() for o in outputs if o.output_type == "stream" and o.name == "stdout"
               for line in o.text.splitlines() if line.strip()]
    assert printed
    missing = [line for line in printed if line not in text]
    assert not missing, f"{path.name}: printed lines not on the page: {missing[:3]}"


# --- the hook's own checks, on small notebooks -------------------------------------------


def _hook():
    pytest.importorskip("mkdocs")
    for module in ("nbclient", "ipykernel"):
        pytest.importorskip(module)
    spec = importlib.util.spec_from_file_location("notebooks_hook", ROOT / "docs" / "hooks" / "notebooks.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _notebook(tmp_path: Path, *sources: str) -> Path:
    nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell(s) for s in sources])
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    path = tmp_path / "example.ipynb"
    nbformat.write(nb, path)
    return path


def test_hook_fails_the_build_on_a_failing_cell(tmp_path):
    hook = _hook()
    from mkdocs.exceptions import PluginError

    src = _notebook(tmp_path, "print('first cell ran')", "raise ValueError('deliberate failure in cell 2')")
    with pytest.raises(PluginError) as err:
        hook.execute_notebook(src, tmp_path / "out" / "example.ipynb")
    message = str(err.value)
    assert "example.ipynb" in message and "ValueError" in message and "deliberate failure in cell 2" in message
    assert not (tmp_path / "out" / "example.ipynb").exists()


def test_hook_fails_the_build_when_a_notebook_writes_files(tmp_path):
    hook = _hook()
    from mkdocs.exceptions import PluginError

    src = _notebook(tmp_path, "open('left_behind.txt', 'w').write('x')")
    with pytest.raises(PluginError, match=r"example\.ipynb wrote files .*left_behind\.txt"):
        hook.execute_notebook(src, tmp_path / "out" / "example.ipynb")
