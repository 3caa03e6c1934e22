"""The documentation site builds with ``mkdocs build --strict``.

Strict mode turns every warning into an error: a missing page in the nav, a
broken link between pages, an API reference (``::: mecjax.x``) to a name
that does not exist, or a cross-reference that does not resolve. Links in
the notebooks' markdown are not checked by mkdocs, so this test checks them
in the built site. The build executes the example notebooks at small size
(tests/test_notebooks.py checks them on the built pages; tests/docs_site.py
builds the site once for both). Skipped only when mkdocs is not installed (CI
installs the ``docs`` extra).
"""

from __future__ import annotations

import re
from urllib.parse import urlsplit

import pytest
from docs_site import ROOT, build_site

# One worker builds the site for all of these tests (pytest -n 2 --dist loadgroup).
pytestmark = pytest.mark.xdist_group("site")


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    pytest.importorskip("mkdocs")
    proc, out = build_site(tmp_path_factory.getbasetemp())
    assert proc.returncode == 0, f"mkdocs build --strict failed:\n{proc.stdout}\n{proc.stderr[-20000:]}"
    return out


def test_site_has_the_pages(site):
    for page in ("index.html", "getting-started/index.html", "models/index.html", "faq/index.html",
                 "api/rollout/index.html", "examples/batch_simulation/index.html"):
        assert (site / page).is_file(), page


def test_api_reference_renders_docstrings(site):
    html = (site / "api" / "rollout" / "index.html").read_text()
    assert "mecjax.fixed_step.rollout" in html
    assert "Simulate one robot" in html  # the first line of rollout's docstring


def _relative_links(html):
    for href in re.findall(r'href="([^"]+)"', html):
        parts = urlsplit(href)
        if parts.scheme or parts.netloc or href.startswith(("#", "mailto:", "data:", "javascript:")):
            continue
        if parts.path:
            yield href, parts.path


def test_notebook_links_resolve(site):
    """Markdown links inside the rendered notebooks point at pages that exist."""
    pages = sorted((site / "examples").glob("*/index.html"))
    assert pages
    broken = []
    for page in pages:
        for href, path in _relative_links(page.read_text()):
            target = (page.parent / path).resolve()
            if path.endswith("/"):
                target = target / "index.html"
            if not target.exists():
                broken.append(f"{page.relative_to(site)}: {href}")
    assert not broken, "broken links in notebooks:\n" + "\n".join(broken)


def test_every_notebook_is_in_the_nav():
    yaml = pytest.importorskip("yaml")
    text = (ROOT / "mkdocs.yml").read_text()
    notebooks = {p.relative_to(ROOT / "docs").as_posix() for p in (ROOT / "docs" / "examples").glob("*.ipynb")}
    missing = [nb for nb in sorted(notebooks) if nb not in text]
    assert not missing, f"notebooks missing from the mkdocs nav: {missing}"


def test_sphinx_roles_are_rendered(site):
    """The docstrings' ``:class:`x``` roles become links or code, not raw text."""
    leftover = [p.relative_to(site).as_posix() for p in (site / "api").glob("*/index.html")
                if re.search(r":(class|func|meth|mod|data|attr):<code>", p.read_text())]
    assert not leftover, f"raw Sphinx roles in {leftover}"
    html = (site / "api" / "rollout" / "index.html").read_text()
    assert 'href="../parameters/#mecjax.params.RobotParams"' in html


def test_relative_sphinx_roles_become_code():
    """A relative role (``:mod:`.options```) is shown as code, without the dot and without a link."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("sphinx_roles", ROOT / "docs" / "hooks" / "sphinx_roles.py")
    hook = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(hook)
    out = hook.on_page_content("see :mod:<code>.options</code> and :func:<code>~mecjax.rollout</code>", None, None, None)
    assert out == 'see <code>options</code> and <autoref identifier="mecjax.rollout" optional><code>rollout</code></autoref>'
