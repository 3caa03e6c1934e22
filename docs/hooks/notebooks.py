"""mkdocs hook: execute the example notebooks when the site is built.

The notebooks in ``docs/examples/`` are kept in git without outputs. At every
build (``mkdocs build``, ``mkdocs serve``) this hook runs each of them top to
bottom in a fresh Jupyter kernel (nbclient, kernel ``python3``) and hands the
executed copy to mkdocs-jupyter, which renders it with its outputs (figures
included; mkdocs-jupyter itself runs with ``execute: false``) and copies it
next to the page (``examples/NAME/NAME.ipynb`` in the site).

- Each notebook runs in an empty temporary working directory, with the
  checkout's root first on ``PYTHONPATH``, so the pages show this checkout's
  ``mecjax`` whether or not it is installed.
- The build fails, naming the notebook and the failing cell with its
  traceback, when a cell raises, and also when a notebook leaves a file in its
  working directory (a notebook must not litter the reader's folder).
- Size: the notebooks read ``MECJAX_NOTEBOOK_SMALL`` from the environment.
  ``MECJAX_NOTEBOOK_SMALL=1 mkdocs build`` builds the site quickly with
  shorter runs (the tests do this); without it the notebooks run at full size.
- Several notebooks run at once, each in its own process and kernel (their run
  time is mostly single-threaded XLA compilation): ``MECJAX_NOTEBOOK_JOBS``
  of them, by default as many as there are CPUs, at most 4.
- ``mkdocs serve`` executes a notebook again only when its file (or
  ``MECJAX_NOTEBOOK_SMALL``) changed; restart it to see a library change.
"""

from __future__ import annotations

import concurrent.futures
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from mkdocs.exceptions import PluginError
from mkdocs.plugins import event_priority, get_plugin_logger

log = get_plugin_logger("notebooks")

#: The notebooks this hook executes: src_uri patterns relative to docs/.
PATTERN = "examples/*.ipynb"

#: Seconds a single cell may run before the build fails.
CELL_TIMEOUT = 900

# Executes one notebook (argv[1]) in a fresh kernel whose working directory is
# argv[3], and writes the executed notebook to argv[2]. A failing cell exits
# non-zero with nbclient's message (the cell's source and its traceback).
_RUNNER = """
import sys, nbformat
from nbclient import NotebookClient
nb = nbformat.read(sys.argv[1], as_version=4)
NotebookClient(nb, kernel_name="python3", timeout=int(sys.argv[4]),
               resources={"metadata": {"path": sys.argv[3]}}).execute()
nbformat.write(nb, sys.argv[2])
"""


def execute_notebook(src: Path, out: Path, env: dict | None = None, timeout: int = CELL_TIMEOUT) -> float:
    """Execute one notebook in a fresh kernel and an empty working directory.

    Args:
        src: the notebook (.ipynb) to run; it is not modified.
        out: where the executed notebook (with its outputs) is written.
        env: environment of the kernel (default: this process's).
        timeout: seconds one cell may run.

    Returns:
        The wall time of the execution [s].

    Raises:
        PluginError: a cell raised (the message names the notebook and holds
            nbclient's report: the cell and its traceback), or the notebook
            left files in its working directory (named in the message).
    """
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=f"{src.stem}-cwd-") as work:
        t0 = time.perf_counter()
        proc = subprocess.run(
            [sys.executable, "-c", _RUNNER, str(src), str(out), work, str(timeout)],
            capture_output=True, text=True, env=env, cwd=work,
        )
        seconds = time.perf_counter() - t0
        if proc.returncode != 0:
            raise PluginError(f"{src.name} failed to execute:\n{proc.stderr[-8000:]}")
        written = sorted(p.name for p in Path(work).iterdir())
        if written:
            raise PluginError(f"{src.name} wrote files into its working directory: {', '.join(written)}")
    return seconds


def _jobs() -> int:
    text = os.environ.get("MECJAX_NOTEBOOK_JOBS")
    if text is None:
        return max(1, min(4, os.cpu_count() or 1))
    try:
        jobs = int(text)
    except ValueError:
        jobs = 0
    if jobs < 1:
        raise PluginError(f"MECJAX_NOTEBOOK_JOBS must be a positive integer, got {text!r}")
    return jobs


def _kernel_env(root: Path) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(root)] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
    return env


_out_dir: Path | None = None
_done: dict[str, tuple[str, Path]] = {}  # src_uri -> (key of what was executed, executed copy)


def _key(path: Path) -> str:
    digest = hashlib.sha256(path.read_bytes())
    digest.update(f"MECJAX_NOTEBOOK_SMALL={os.environ.get('MECJAX_NOTEBOOK_SMALL')}".encode())
    return digest.hexdigest()


@event_priority(-100)  # after mkdocs-jupyter has taken the notebooks as pages
def on_files(files, config):
    """Execute the example notebooks and point their pages at the executed copies."""
    global _out_dir
    from pathlib import PurePosixPath

    notebooks = [f for f in files if f.abs_src_path and PurePosixPath(f.src_uri).match(PATTERN)]
    if not notebooks:
        return files
    if _out_dir is None:
        _out_dir = Path(tempfile.mkdtemp(prefix="mecjax-notebooks-"))
    root = Path(config.config_file_path).resolve().parent
    env = _kernel_env(root)
    todo = {}
    for f in notebooks:
        src = Path(f.abs_src_path)
        key = _key(src)
        # Same relative path as in docs/, so that mkdocs-jupyter's include
        # pattern matches the executed copy too.
        out = _out_dir / f.src_uri
        if _done.get(f.src_uri, (None,))[0] != key:
            todo[f.src_uri] = (src, out, key)
    if todo:
        size = "small" if os.environ.get("MECJAX_NOTEBOOK_SMALL") == "1" else "full"
        jobs = _jobs()
        log.info(f"executing {len(todo)} notebooks at {size} size, {jobs} at a time")
        # Largest first, so that the workers finish at about the same time.
        order = sorted(todo, key=lambda uri: todo[uri][0].stat().st_size, reverse=True)
        with concurrent.futures.ThreadPoolExecutor(max_workers=jobs) as pool:
            futures = {uri: pool.submit(execute_notebook, todo[uri][0], todo[uri][1], env) for uri in order}
            errors = []
            for uri, future in futures.items():
                try:
                    seconds = future.result()
                except PluginError as exc:
                    errors.append(f"docs/{uri}: {exc}")
                    _done.pop(uri, None)
                else:
                    log.info(f"executed docs/{uri} in {seconds:.1f} s")
                    _done[uri] = (todo[uri][2], todo[uri][1])
        if errors:
            raise PluginError("\n\n".join(errors))
    for f in notebooks:
        f.abs_src_path = str(_done[f.src_uri][1])
    return files


def on_shutdown():
    """Remove the executed copies (the site holds its own copy of each)."""
    global _out_dir
    if _out_dir is not None:
        shutil.rmtree(_out_dir, ignore_errors=True)
        _out_dir = None
        _done.clear()
