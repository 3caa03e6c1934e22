"""The paper's numerical study (Sections 4-5, Figs 8-17): figures and summary.json.

Usage::

    python experiments/paper_reproduction.py --out results/paper [--overwrite]
        [--model paper|rigid] [--method rk4|euler|semi_implicit_euler]
        [--hold function|linear|zoh] [--dt 0.001] [--duration 10] ...

The same as ``mecjax reproduce-paper``; the study itself is
:mod:`mecjax.reproduction`.
"""

from __future__ import annotations

import argparse
import sys


def main(argv=None) -> int:
    import jax

    jax.config.update("jax_enable_x64", True)  # before any array is made
    from mecjax.cli import exit_status, reproduce

    parser = argparse.ArgumentParser(prog="paper_reproduction.py", description=__doc__.splitlines()[0])
    reproduce.add_arguments(parser)
    args = parser.parse_args(argv)
    try:
        return reproduce.run(args)
    except (ValueError, OSError) as exc:
        print(f"{parser.prog}: error: {exc}", file=sys.stderr)
        return exit_status(exc)


if __name__ == "__main__":
    sys.exit(main())
