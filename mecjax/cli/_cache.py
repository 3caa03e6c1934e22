"""JAX's persistent compilation cache for the ``mecjax`` command line.

A second ``mecjax identify`` (or ``simulate``, ``demo``...) on recordings of
the same shape loads the compiled XLA programs from disk instead of
compiling them again. Only :func:`mecjax.cli.main` calls :func:`enable`:
importing :mod:`mecjax` never touches JAX's configuration.

Where the cache lives (first that applies):

* ``MECJAX_CACHE_DIR``, if set (and not empty);
* Linux and other POSIX: ``$XDG_CACHE_HOME/mecjax``, else ``~/.cache/mecjax``;
* macOS: ``~/Library/Caches/mecjax``;
* Windows: ``%LOCALAPPDATA%\\mecjax\\Cache``.

``MECJAX_NO_CACHE=1`` (or ``mecjax --no-cache``) turns it off. The folder
may be deleted at any time (it is only a cache; it is not size-capped:
JAX's size limit needs the ``filelock`` package). JAX treats the cache as
trusted code: do not point it at a folder that others can write.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

ENV_DIR = "MECJAX_CACHE_DIR"
ENV_OFF = "MECJAX_NO_CACHE"
MIN_COMPILE_TIME_S = 0.0
"""Programs that took at least this long to compile are written to the cache [s].

JAX's default (1 s) leaves out the sub-second ones: most of an ``identify``
run's 36-44 compilations (the small programs of eager ``jax.numpy`` calls,
and on an idle machine even the rollout that predicts the recording);
reading an entry back costs milliseconds."""


def default_dir(platform: str | None = None, env: dict | None = None, home: Path | None = None) -> Path:
    """The per-user cache folder of this platform's conventions (``MECJAX_CACHE_DIR`` overrides it).

    Args:
        platform: ``sys.platform`` value to assume (default: this one).
        env: environment mapping (default: ``os.environ``).
        home: the user's home folder (default: ``Path.home()``).

    Returns:
        the folder (not created).
    """
    platform = sys.platform if platform is None else platform
    env = os.environ if env is None else env
    if env.get(ENV_DIR):
        return Path(env[ENV_DIR]).expanduser()
    home = Path.home() if home is None else home
    if platform.startswith("win"):
        base = env.get("LOCALAPPDATA")
        return (Path(base) if base else home / "AppData" / "Local") / "mecjax" / "Cache"
    if platform == "darwin":
        return home / "Library" / "Caches" / "mecjax"
    xdg = env.get("XDG_CACHE_HOME")
    # XDG: a relative XDG_CACHE_HOME is invalid and must be ignored
    return (Path(xdg) if xdg and os.path.isabs(xdg) else home / ".cache") / "mecjax"


def disabled(env: dict | None = None) -> bool:
    """Whether ``MECJAX_NO_CACHE`` asks for no cache (any value but empty, ``0``, ``false``, ``no``, ``off``)."""
    value = (os.environ if env is None else env).get(ENV_OFF, "")
    return value.strip().lower() not in ("", "0", "false", "no", "off")


def enable(no_cache: bool = False) -> Path | None:
    """Turn on JAX's persistent compilation cache in :func:`default_dir`, unless asked not to.

    Call before the first compilation. A folder that cannot be created or
    written is not an error: one line on stderr, and the command runs
    without the cache.

    Args:
        no_cache: ``mecjax --no-cache`` (``MECJAX_NO_CACHE`` also turns it off).

    Returns:
        the cache folder, or ``None`` where the cache stays off.
    """
    if no_cache or disabled():
        return None
    path = default_dir().absolute()  # a relative MECJAX_CACHE_DIR: from the working folder at start
    try:
        path.mkdir(parents=True, exist_ok=True)
        if not os.access(path, os.W_OK | os.X_OK):
            raise PermissionError(13, "Permission denied")
    except OSError as exc:
        print(f"mecjax: note: running without the compilation cache: cannot use the folder {str(path)!r} "
              f"({exc.strerror or exc}); set {ENV_DIR} to another folder, or {ENV_OFF}=1", file=sys.stderr)
        return None
    import jax

    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_TIME_S)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)  # no size floor (local disk)
    return path


def disable() -> None:
    """Turn the persistent compilation cache off in this process (``mecjax bench``, which times compilation).

    Also undoes an :func:`enable` earlier in the same process (JAX keeps an
    opened cache until it is reset).
    """
    import jax
    from jax.experimental.compilation_cache import compilation_cache

    jax.config.update("jax_compilation_cache_dir", None)
    compilation_cache.reset_cache()


def active() -> bool:
    """Whether JAX will read and write a persistent compilation cache in this process."""
    import jax

    return bool(jax.config.jax_compilation_cache_dir) and bool(jax.config.jax_enable_compilation_cache)
