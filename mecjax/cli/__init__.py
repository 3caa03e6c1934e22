"""The ``mecjax`` command line: ``mecjax COMMAND [options]`` (also ``python -m mecjax``).

Each command lives in its own module of this package with two functions,
``add_parser(subparsers)`` (which registers the command and sets
``func=run``) and ``run(args) -> int``. The commands compute in float64:
:func:`main` enables it before any array is made (importing mecjax alone
never changes JAX's configuration).
"""

from __future__ import annotations

import argparse
import importlib
import sys

# Module names in this package, one per command, in the order of --help.
COMMANDS = ("demo", "reproduce", "simulate", "identify", "bench")


def build_parser() -> argparse.ArgumentParser:
    """The ``mecjax`` argument parser, with a sub-command for each module of :data:`COMMANDS` that exists."""
    parser = argparse.ArgumentParser(
        prog="mecjax",
        description="Differentiable simulation and parameter identification of a mecanum robot.",
    )
    from .. import __version__

    parser.add_argument("--version", action="version", version=f"mecjax {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        try:
            module = importlib.import_module(f"{__name__}.{name}")
        except ModuleNotFoundError as exc:  # a command not built yet
            if exc.name != f"{__name__}.{name}":
                raise
            continue
        module.add_parser(sub)
    return parser


def main(argv=None) -> int:
    """Entry point of the ``mecjax`` console script. Returns the exit status."""
    import jax

    jax.config.update("jax_enable_x64", True)
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError, FileExistsError) as exc:
        print(f"mecjax {args.command}: error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
