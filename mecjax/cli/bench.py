"""``mecjax bench``: the benchmark suite (see ``docs/performance.md``).

Prints one table and writes the JSON report; ``--quick`` is the short form
(under 3 minutes on 2 cores), ``--plot`` draws throughput against batch size.
The suite times compilation, so it runs without the persistent compilation
cache (its ``cli`` section times the commands, with and without the cache,
in processes of their own).
"""

from __future__ import annotations

from pathlib import Path


DESCRIPTION = ("Run the benchmark suite (see docs/performance.md): print one table and write the JSON report. "
               "Compile times are real compilations: the persistent compilation cache is off in this process.")
"""The ``--help`` description (plain text: argparse shows it as written)."""


def add_parser(subparsers):
    """Register the ``bench`` sub-command (``func=run``).

    Args:
        subparsers: the ``argparse`` sub-parsers action of ``mecjax``
            (``ArgumentParser.add_subparsers()``).

    Returns:
        The ``argparse.ArgumentParser`` of ``mecjax bench``.
    """
    from ..benchmarks import SECTIONS

    p = subparsers.add_parser("bench", help="benchmark rollouts, baselines, gradients, memory and the commands' wall time",
                              description=DESCRIPTION)
    p.add_argument("--quick", action="store_true", help="fewer batch sizes and steps (under 3 minutes)")
    p.add_argument("--out", required=True, type=Path, help="the JSON report to write")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out (and --plot) file")
    p.add_argument("--sections", nargs="+", choices=SECTIONS, metavar="SECTION",
                   help=f"run only these sections (of {', '.join(SECTIONS)})")
    p.add_argument("--plot", type=Path, help="also draw throughput against batch size to this PNG")
    p.add_argument("--markdown", type=Path, help="also write the tables in Markdown to this file")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    """Run the benchmark sections that ``args`` select, print the table and write the JSON; returns the exit status.

    Args:
        args: the parsed ``argparse.Namespace`` (``quick``, ``out``,
            ``overwrite``, ``sections``, ``plot``, ``markdown``).

    Returns:
        0 on success (errors raise ``ValueError``/``FileExistsError``, which
        :func:`mecjax.cli.main` turns into exit status 1).
    """
    from ..benchmarks import plot, suite
    from . import _cache

    _cache.disable()  # compile times must be compilations, not cache loads
    for extra in (args.plot, args.markdown):
        if extra is not None and extra.exists() and not args.overwrite:
            raise FileExistsError(f"{extra} exists (pass --overwrite to replace it)")
    report = suite.run(quick=args.quick, out=args.out, overwrite=args.overwrite, sections=args.sections)
    print(f"wrote {args.out}")
    if args.plot is not None:
        plot.throughput(report, args.plot)
        print(f"wrote {args.plot}")
    if args.markdown is not None:
        args.markdown.write_text(suite.markdown(report))
        print(f"wrote {args.markdown}")
    return 0
