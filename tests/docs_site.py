"""Build the documentation site once per test session.

``mkdocs build --strict`` executes the example notebooks (docs/hooks/notebooks.py)
at small size (``MECJAX_NOTEBOOK_SMALL=1``), which is most of its run time.
Both tests/test_docs.py (the site) and tests/test_notebooks.py (the notebooks
on it) check that one build: ``build_site`` runs it the first time it is
called and returns the same result afterwards.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

_built: dict = {}


def build_site(out_parent: Path) -> tuple[subprocess.CompletedProcess, Path]:
    """Run ``mkdocs build --strict`` (once per process) into a folder under ``out_parent``.

    Args:
        out_parent: folder for the site (used by the first call only).

    Returns:
        The finished mkdocs process (check its return code) and the site folder.
    """
    if "site" not in _built:
        out = Path(tempfile.mkdtemp(prefix="site-", dir=out_parent))
        env = {**os.environ, "NO_MKDOCS_2_WARNING": "1", "MECJAX_NOTEBOOK_SMALL": "1"}
        proc = subprocess.run(
            [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(out)],
            cwd=ROOT, capture_output=True, text=True, timeout=1200, env=env,
        )
        _built["site"] = (proc, out)
    return _built["site"]
