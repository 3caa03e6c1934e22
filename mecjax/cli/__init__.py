"""The ``mecjax`` command line: ``mecjax COMMAND [options]`` (also ``python -m mecjax``).

Each command lives in its own module of this package with two functions,
``add_parser(subparsers)`` (which registers the command and sets
``func=run``) and ``run(args) -> int``. The commands compute in float64:
:func:`main` enables it before any array is made (importing mecjax alone
never changes JAX's configuration).

Every command follows one output policy (:mod:`mecjax.cli.outputs`), shows
its progress on stderr (:mod:`mecjax.cli.progress`; ``--quiet`` for none)
and never ends in a traceback: :func:`main` turns errors into one line on
stderr and an exit status,

* 0: success;
* 1: bad data (a recording, a value, a file that cannot be read or written);
* 2: bad usage (an argument argparse rejects, an output that exists without
  ``--overwrite`` or would replace an input);
* 130: interrupted (Ctrl-C).

An error that none of these explain is a bug in mecjax: it prints one line
starting ``mecjax COMMAND: internal error:`` (``MECJAX_DEBUG=1`` shows the
traceback) and exits 1.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import warnings

from . import _cache
from .messages import warn
from ..outputs import OutputExistsError, UsageError

# Module names in this package, one per command, in the order of --help.
COMMANDS = ("demo", "reproduce", "simulate", "importer", "identify", "bench")

__all__ = ["COMMANDS", "OutputExistsError", "UsageError", "build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    """The ``mecjax`` argument parser, with a sub-command for each module of :data:`COMMANDS` that exists."""
    parser = argparse.ArgumentParser(
        prog="mecjax",
        description="Differentiable simulation and parameter identification of a mecanum robot.",
    )
    from .. import __version__

    parser.add_argument("--version", action="version", version=f"mecjax {__version__}")
    parser.add_argument("--no-cache", action="store_true",
                        help="do not use the persistent compilation cache (also MECJAX_NO_CACHE=1; "
                             "its folder: MECJAX_CACHE_DIR, default the per-user cache folder)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        try:
            module = importlib.import_module(f"{__name__}.{name}")
        except ModuleNotFoundError as exc:  # a command not built yet
            if exc.name != f"{__name__}.{name}":
                raise
            continue
        module.add_parser(sub)
    for command_parser in sub.choices.values():
        command_parser.add_argument("-q", "--quiet", action="store_true",
                                    help="no progress output on stderr (results and warnings are still printed)")
    return parser


def _message(exc: BaseException) -> str:
    """One line for an error: an ``OSError`` as ``path: reason``, anything else as its text."""
    if isinstance(exc, OSError) and exc.strerror and str(exc).startswith("[Errno"):
        text = f"{exc.filename}: {exc.strerror}" if exc.filename else exc.strerror
    else:
        text = str(exc) or type(exc).__name__
    return " ".join(text.split())


def exit_status(exc: BaseException) -> int | None:
    """The exit status :func:`main` gives an exception, or ``None`` for one that is a bug."""
    if isinstance(exc, KeyboardInterrupt):
        return 130
    if isinstance(exc, (UsageError, OutputExistsError)):
        return 2
    if isinstance(exc, (ValueError, TypeError, OSError)):
        return 1
    return None


def main(argv=None) -> int:
    """Entry point of the ``mecjax`` console script. Returns the exit status.

    Args:
        argv: the arguments after ``mecjax`` (default: ``sys.argv[1:]``).

    Returns:
        The exit status (see the module docstring); nothing is raised, except
        with ``MECJAX_DEBUG=1``, which lets an internal error's traceback through.
    """
    import jax

    jax.config.update("jax_enable_x64", True)
    argv = sys.argv[1:] if argv is None else [str(a) for a in argv]
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version (0) or a usage error argparse printed (2)
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
    _cache.enable(no_cache=args.no_cache)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    args.argv = argv
    name = args.command
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            status = int(args.func(args) or 0)
        except BaseException as exc:  # noqa: BLE001 - the command line never ends in a traceback
            status = exit_status(exc)
            if status is None:
                if os.environ.get("MECJAX_DEBUG"):
                    raise
                print(f"mecjax {name}: internal error: {type(exc).__name__}: {_message(exc)} "
                      "(a bug in mecjax; MECJAX_DEBUG=1 shows the traceback)", file=sys.stderr)
                status = 1
            elif status == 130:
                print(f"mecjax {name}: interrupted", file=sys.stderr)
            else:
                print(f"mecjax {name}: error: {_message(exc)}", file=sys.stderr)
        finally:
            for w in caught:
                warn(args, str(w.message))
    return status


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
