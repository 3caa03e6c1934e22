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
            ``overwrite``, ``sections``, ``plot``, ``markdown``, ``quiet``).

    Returns:
        0 on success. The report, the plot and the Markdown are written
        through :class:`mecjax.outputs.Outputs` (checked before the suite
        runs, in place only when it has finished); errors raise, and
        :func:`mecjax.cli.main` turns them into exit status 1 or 2.
    """
    import contextlib
    import io
    import json

    from ..benchmarks import plot, suite
    from ..outputs import Outputs
    from . import _cache, provenance
    from .progress import Stages

    _cache.disable()  # compile times must be compilations, not cache loads
    started = provenance.utc_now()
    targets = [t for t in (args.out, args.plot, args.markdown) if t is not None]
    quiet = getattr(args, "quiet", False)
    n_sections = len(args.sections or (suite.Settings.quick() if args.quick else suite.Settings()).sections)
    stages = Stages("bench", n_sections + 1, quiet=quiet)
    with Outputs(targets, overwrite=args.overwrite) as outs, stages:
        # --quiet: the sections' own detail lines go too (warnings are still printed by main)
        with contextlib.redirect_stderr(io.StringIO()) if quiet else contextlib.nullcontext():
            report = suite.run(quick=args.quick, sections=args.sections, progress=stages)
        report["provenance"] = provenance.record(argv=getattr(args, "argv", None), started=started,
                                                 stages=stages.times, wall_s=stages.elapsed())
        outs.path(args.out).write_text(json.dumps(report, indent=1))
        if args.plot is not None:
            with stages.stage("drawing the throughput plot"):
                plot.throughput(report, outs.path(args.plot))
        if args.markdown is not None:
            outs.path(args.markdown).write_text(suite.markdown(report))
    print("wrote " + ", ".join(str(p) for p in outs.written))
    return 0
