"""``mecjax demo``: identify the paper's robot from a bundled noisy recording, both ways.

The recording ``mecjax/data/demo_recording.npz`` (with its sidecar
``demo_recording.json``, true parameters in ``meta.truth``) is the paper's
robot (Section 4 values) simulated with the rigid-body model under the
default multi-sine excitation (:func:`mecjax.excitation.default_excitation`,
12 s), integrated at 1 kHz, seen through realistic sensors (torque noise
2 % of the RMS torque, 4096-count encoders, seed 2026) and logged at 250 Hz
(every 4th step), wheel angles only: 217 kB, so the demo runs offline.
:func:`make_demo_recording` regenerates it.

The demo identifies it with inverse-dynamics least squares and with the
output-error fit, and prints the estimates against the truth.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

DEMO_NAME = "demo_recording.npz"
DEMO_SEED = 2026
DEMO_DURATION = 12.0
DEMO_SAMPLE_EVERY = 4


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``mecjax demo`` on the sub-command parsers; returns its parser.

    Args:
        subparsers: the ``argparse`` sub-parsers action of ``mecjax``
            (``ArgumentParser.add_subparsers()``).

    Returns:
        The ``argparse.ArgumentParser`` of ``mecjax demo``.
    """
    p = subparsers.add_parser(
        "demo",
        help="identify the paper's robot from the bundled noisy recording (least squares and output error)",
        description=(
            "Load the small recording bundled with mecjax (the paper's robot, rigid-body model, default "
            "excitation, realistic sensor noise), identify it with both estimators and print estimated vs "
            "true values."
        ),
    )
    p.add_argument("--out", default=None, metavar="DIR",
                   help="also write result.json and figures per method into DIR/ls and DIR/output-error")
    p.add_argument("--overwrite", action="store_true", help="replace this command's own files in DIR if they exist")
    p.add_argument("--recording", default=None, metavar="FILE", help="use another recording instead of the bundled one")
    p.set_defaults(func=run)
    return p


def demo_recording_path() -> Path:
    """Path of the bundled recording (inside the installed package)."""
    from importlib import resources

    return Path(str(resources.files("mecjax") / "data" / DEMO_NAME))


def make_demo_recording(path, overwrite: bool = False):
    """Simulate and save the bundled demo recording (see the module docstring)."""
    import mecjax
    from mecjax import excitation, recording, sensors, simulation

    rec = simulation.simulate_excitation(
        mecjax.RobotParams.paper(),
        excitation.default_excitation(duration=DEMO_DURATION),
        1e-3,
        model="rigid",
        noise=sensors.SensorNoise.realistic(),
        seed=DEMO_SEED,
        sample_every=DEMO_SAMPLE_EVERY,
        record=("phi",),
        meta={"notes": "mecjax demo: the paper's robot, rigid model, default excitation, realistic sensors"},
    )
    recording.save(rec, path, overwrite=overwrite)
    return rec


def _true_base(truth):
    """The rigid model's base parameters of the true values, or None."""
    import mecjax
    from identification.base_parameters import base_parameters

    fields = {k: truth[k] for k in mecjax.params.FIELDS if k in (truth or {})}
    try:
        return base_parameters("rigid").base_from_physical(mecjax.RobotParams(**fields))
    except (TypeError, ValueError):
        return None


def _cell(value, stderr, truth) -> str:
    """``value +- stderr (relative error)`` in a fixed width, or ``-``."""
    import math

    if value is None or not math.isfinite(value):
        return f"{'-':>34s}"
    se = f"{stderr:.2g}" if stderr is not None and math.isfinite(stderr) else "-"
    rel = f"{100 * (value - truth) / truth:+.2f} %" if truth else ""
    return f"{value:11.5g} +- {se:8s} {rel:>10s}"


def table(ls, oe, truth: dict, true_base) -> list[str]:
    """The demo's table: each parameter's unit, true value, and both estimates with standard errors."""
    from identification.base_parameters import UNITS

    head = f"{'parameter':10s} {'unit':8s} {'true':>11s} {'least squares':>34s} {'output error':>34s}"
    lines = [head, "-" * len(head)]
    for name in ("m_pc", "I_pc", "I_k", "f"):
        tv = truth.get(name)
        t = f"{tv:11.5g}" if tv is not None else f"{'-':>11s}"
        cells = [_cell(e.parameters[name].value, e.parameters[name].stderr, tv) for e in (ls, oe)]
        lines.append(f"{name:10s} {UNITS[name]:8s} {t} " + " ".join(cells))
    lines.append("base parameters (the combinations the data determine):")
    for j, name in enumerate(ls.base_names):
        tv = float(true_base[j]) if true_base is not None else None
        t = f"{tv:11.5g}" if tv is not None else f"{'-':>11s}"
        cells = [_cell(float(e.base_values[j]), float(e.base_stderr()[j]), tv) for e in (ls, oe)]
        lines.append(f"  {name:8s} {'':8s} {t} " + " ".join(cells))
    lines.append("(+- one standard error, relative error in brackets; m_p, m_k, I_pzp and I_kzp enter only "
                 "through m_pc and I_pc: fix one of a pair to separate them)")
    return lines


NEXT_STEP = ("next: simulate a recording of your own (mecjax simulate --out run.npz) or bring a log, then "
             "mecjax identify run.npz --out fit/ (docs/identification.md explains the output)")


def run(args) -> int:
    """Run ``mecjax demo`` with parsed arguments; returns the exit status (0 on success).

    Args:
        args: the parsed ``argparse.Namespace`` (``out``, ``overwrite``,
            ``recording``, ``quiet``).

    Returns:
        0 on success (errors raise, and :func:`mecjax.cli.main` turns them
        into exit status 1 or 2).
    """
    from identification import report
    from identification.least_squares import fit_least_squares
    from identification.output_error import fit_output_error
    from mecjax import recording

    from . import provenance
    from .identify import figure_names, fit_and_report, input_files
    from .messages import warn
    from ..outputs import Outputs, in_folder
    from .progress import Stages

    started = provenance.utc_now()
    path = Path(args.recording) if args.recording else demo_recording_path()
    methods = ("ls", "output-error")
    outs = None
    if args.out:
        names = [f"{m}/{n}" for m in methods for n in ["result.json", *figure_names(1, 0)]]
        outs = Outputs(in_folder(args.out, names), overwrite=args.overwrite, inputs=input_files([path]))
        outs.check()
    stages = Stages("demo", 3 + (4 if args.out else 0), quiet=getattr(args, "quiet", False))
    try:
        with stages:
            with stages.stage("loading the recording"):
                rec = recording.load(path)
            truth = report.truth_of((rec.meta or {}).get("truth")) or {}
            print(f"recording: {path.name}: {rec.n} samples, {rec.duration:.1f} s at {rec.sample_rate:.0f} Hz, "
                  f"groups {', '.join(rec.groups)} (the paper's robot simulated with realistic sensor noise)")
            noise = (rec.meta or {}).get("noise")
            if noise:
                print(f"sensor noise: {noise}")
            with stages.stage("fitting (least squares)"):
                ls = fit_least_squares(rec, model="rigid")
            with stages.stage("fitting (output error)"):
                oe = fit_output_error(rec, model="rigid")
            results = {}
            if outs is not None:
                for est in (ls, oe):
                    target = Path(args.out) / est.method / "result.json"
                    result = fit_and_report(est, [rec], [str(path)], stages=stages, staging=outs.path(target).parent,
                                            truth=truth)
                    result["provenance"] = provenance.record(argv=getattr(args, "argv", None),
                                                             inputs=input_files([path]), started=started,
                                                             stages=stages.times, wall_s=stages.elapsed())
                    outs.path(target).write_text(json.dumps(result, indent=2, allow_nan=False) + "\n")
                    results[est.method] = result
                outs.commit()
    except BaseException:
        if outs is not None:
            outs.discard()
        raise
    print()
    for line in table(ls, oe, truth, _true_base(truth)):
        print(line)
    t_ls, t_oe = stages.times["fitting (least squares)"], stages.times["fitting (output error)"]
    print(f"least squares: {t_ls:.1f} s, output error: {t_oe:.1f} s (run time {stages.elapsed():.1f} s)")
    for est in (ls, oe):
        for w in est.warnings:
            warn(args, f"({est.method}) {w}")
    if outs is not None:
        print(f"wrote {len(outs.written)} files into {args.out}/ls and {args.out}/output-error "
              "(result.json and figures for each method)")
    print(NEXT_STEP)
    return 0
