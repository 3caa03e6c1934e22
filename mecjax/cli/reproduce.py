"""``mecjax reproduce-paper --out DIR``: the paper's study (Figs 8-17) and ``summary.json``.

See :mod:`mecjax.reproduction` for what is computed.
"""

from __future__ import annotations

import argparse
import math

NAME = "reproduce-paper"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The study's options (shared with ``experiments/paper_reproduction.py``)."""
    from ..integrators import INTEGRATORS
    from ..params import MODELS
    from ..reproduction import HOLDS

    parser.add_argument("--out", required=True,
                        help="output folder (created if missing; other files in it are kept)")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace this study's own files (summary.json, the figures) if --out has them")
    parser.add_argument("--model", choices=MODELS, default="paper",
                        help="model for inverse and forward dynamics (default: paper, eqs. 3.28/3.29)")
    parser.add_argument("--method", choices=tuple(INTEGRATORS), default="rk4", help="integrator (default: rk4)")
    parser.add_argument("--hold", choices=HOLDS, default="function",
                        help="torque input: the function tau(t) at the stage times (default), or its "
                             "samples at the step times with linear or zero-order hold")
    parser.add_argument("--dt", type=float, default=1e-3, help="step [s] (default: 0.001)")
    parser.add_argument("--duration", "-T", type=float, default=10.0,
                        help="duration T [s], a multiple of dt (default: 10)")
    parser.add_argument("--v-ust", type=float, default=0.5, help="steady speed of (4.1) [m/s] (default: 0.5)")
    parser.add_argument("--c", type=float, default=5.0, help="rate c of (4.1) [1/s] (default: 5)")
    parser.add_argument("--t-r", type=float, default=2.0, help="mid-time of acceleration t_r [s] (default: 2)")
    parser.add_argument("--t-h", type=float, default=8.0, help="mid-time of braking t_h [s] (default: 8)")
    parser.add_argument("--alpha", type=float, default=math.pi / 6,
                        help="direction of the path [rad] (default: pi/6)")
    parser.add_argument("--beta0", type=float, default=-math.pi / 4,
                        help="constant heading [rad] (default: -pi/4)")
    parser.add_argument("--sign", choices=("smooth", "exact"), default="smooth",
                        help="friction sign: smooth bipolar sigmoid (4.2) (default) or exact")
    parser.add_argument("--slope", type=float, default=10.0, help="slope of the smooth sign [s/rad] (default: 10)")
    parser.add_argument("--no-figures", action="store_true", help="write summary.json only")


def add_parser(subparsers) -> None:
    """Register the ``reproduce-paper`` sub-command (``func=run``).

    Args:
        subparsers: the ``argparse`` sub-parsers action of ``mecjax``
            (``ArgumentParser.add_subparsers()``).

    Returns:
        ``None``.
    """
    parser = subparsers.add_parser(
        NAME,
        help="reproduce the paper's numerical study (Figs 8-17) into a folder",
        description="Inverse kinematics and dynamics along the paper's straight-line scenario, forward "
                    "dynamics from those torques, and the errors: Figs 8-17 as PNG and summary.json.",
    )
    add_arguments(parser)
    parser.set_defaults(func=run)


def run(args) -> int:
    """Run the study from parsed arguments; prints the main numbers. Returns 0.

    Args:
        args: the parsed ``argparse.Namespace``: the scenario (``alpha``,
            ``beta0`` [rad], ``v_ust`` [m/s], ``c`` [1/s], ``t_r``, ``t_h``,
            ``duration`` [s], see the paper's eq. (4.1)), ``model``,
            ``method``, ``hold``, ``dt`` [s], ``sign``, ``slope`` [s/rad],
            ``out``, ``overwrite``, ``no_figures``.

    Returns:
        0 (errors raise, and :func:`mecjax.cli.main` turns them into exit
        status 1).
    """
    from ..reproduction import reproduce
    from ..trajectories import StraightLine
    from . import provenance
    from .progress import Stages

    started = provenance.utc_now()
    scenario = StraightLine(alpha=args.alpha, beta0=args.beta0, v_ust=args.v_ust, c=args.c,
                            t_r=args.t_r, t_h=args.t_h, T=args.duration)
    stages = Stages("reproduce-paper", 1 + (not args.no_figures), quiet=getattr(args, "quiet", False))

    def annotate(summary):
        return {"provenance": provenance.record(argv=getattr(args, "argv", None), started=started,
                                                stages=stages.times, wall_s=stages.elapsed())}

    with stages:
        summary = reproduce(
            args.out, overwrite=args.overwrite, figures=not args.no_figures, scenario=scenario,
            model=args.model, method=args.method, hold=args.hold, dt=args.dt, sign=args.sign, slope=args.slope,
            progress=stages, annotate=annotate,
        )
    s = summary
    print(f"{s['model']} model, {s['method']}, dt = {s['dt']:g} s, hold = {s['hold']}, "
          f"{s['n_steps']} steps over {s['duration']:g} s")
    print(f"max position error      {s['max_position_error_m']:.3e} m")
    print(f"max angle error         {s['max_angle_error_rad']:.3e} rad")
    print(f"max velocity error      {s['max_velocity_error_m_s']:.3e} m/s")
    print("peak torques            " + ", ".join(f"{v:.4f}" for v in s["peak_torques_Nm"]) + " N m")
    print(f"wrote {len(s['figures'])} figures and summary.json into {args.out} "
          f"(compute {s['compute_s']:.1f} s, plots {s['plot_s']:.1f} s)")
    return 0
