"""Provenance of a command's results: what ran, on what, from which inputs, how long.

Every ``result.json`` and ``summary.json`` a command writes carries the
:func:`record` of its run under the key ``provenance``.
"""

from __future__ import annotations

import datetime
import hashlib
import os
import platform
import shlex
import sys
from pathlib import Path


def sha256(path) -> str:
    """The SHA-256 (hex) of a file's bytes; of a folder (a ROS 2 bag), over its files' relative paths and bytes, in sorted order."""
    h = hashlib.sha256()
    path = Path(path)
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    for f in files:
        if path.is_dir():
            h.update(str(f.relative_to(path)).encode() + b"\0")
        with open(f, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
    return h.hexdigest()


def utc_now() -> str:
    """The current time in UTC, ISO 8601 with seconds (``2026-12-16T21:40:05Z``)."""
    return datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


def command_line(argv=None) -> str:
    """The command line as a shell would re-run it: ``mecjax`` and the arguments, quoted.

    Args:
        argv: the arguments after ``mecjax`` (default: ``sys.argv[1:]``).
    """
    args = sys.argv[1:] if argv is None else list(argv)
    return shlex.join(["mecjax", *map(str, args)])


def record(*, argv=None, inputs=(), started: str, stages: dict | None = None, wall_s: float | None = None) -> dict:
    """The provenance of one run.

    Args:
        argv: the arguments after ``mecjax`` (default: ``sys.argv[1:]``).
        inputs: the input files (paths); each is hashed.
        started: the start time, as :func:`utc_now` gave it.
        stages: stage name -> wall time [s].
        wall_s: the whole run's wall time [s] so far.

    Returns:
        dict with ``mecjax_version``, ``jax_version``, ``jaxlib_version``,
        ``backend`` (``jax.default_backend()``), ``dtype`` (``"float64"`` when
        x64 is enabled, else ``"float32"``), ``python``, ``platform``,
        ``command_line``, ``cwd``, ``inputs`` (``path``, ``bytes``,
        ``sha256``), ``started_utc``, ``wall_s`` and ``stages_s``.
    """
    import jax

    from .. import __version__

    try:
        import jaxlib

        jaxlib_version = getattr(jaxlib, "__version__", None)
    except ImportError:  # pragma: no cover - jax needs jaxlib
        jaxlib_version = None
    files = []
    for p in inputs:
        p = Path(p)
        size = sum(f.stat().st_size for f in p.rglob("*") if f.is_file()) if p.is_dir() else p.stat().st_size
        files.append({"path": str(p), "bytes": size, "sha256": sha256(p)})
    return {
        "mecjax_version": __version__,
        "jax_version": jax.__version__,
        "jaxlib_version": jaxlib_version,
        "backend": jax.default_backend(),
        "dtype": "float64" if jax.config.jax_enable_x64 else "float32",
        "python": platform.python_version(),
        "platform": platform.platform(),
        "command_line": command_line(argv),
        "cwd": os.getcwd(),
        "inputs": files,
        "started_utc": started,
        "wall_s": wall_s,
        "stages_s": dict(stages or {}),
    }
