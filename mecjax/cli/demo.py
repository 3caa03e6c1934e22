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
import shutil
import tempfile
import time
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
    p.add_argument("--out", default=None, metavar="DIR", help="also write result.json and figures per method into DIR")
    p.add_argument("--overwrite", action="store_true", help="replace an existing, non-empty DIR")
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


def _row(name, truth, estimates):
    import math

    def cell(pe):
        if pe is None or not math.isfinite(pe.value):
            return f"{'-':>11s} {'':>9s}"
        rel = (pe.value - truth) / truth if truth else float("nan")
        return f"{pe.value:11.5g} {rel:+9.2%}"

    t = f"{truth:11.5g}" if truth is not None else f"{'-':>11s}"
    return f"{name:8s} {t} " + " ".join(cell(e.parameters.get(name)) for e in estimates)


def run(args) -> int:
    """Run ``mecjax demo`` with parsed arguments; returns the exit status (0 on success).

    Args:
        args: the parsed ``argparse.Namespace`` (``out``, ``overwrite``,
            ``recording``).

    Returns:
        0 on success (errors raise, and :func:`mecjax.cli.main` turns them
        into exit status 1).
    """
    from identification import report
    from identification.least_squares import fit_least_squares
    from identification.output_error import fit_output_error
    from mecjax import recording

    from .identify import _check_out, write_outputs

    if args.out:
        _check_out(Path(args.out), args.overwrite)
    path = Path(args.recording) if args.recording else demo_recording_path()
    rec = recording.load(path)
    truth = report.truth_of((rec.meta or {}).get("truth")) or {}
    print(f"recording: {path.name}: {rec.n} samples, {rec.duration:.1f} s at {rec.sample_rate:.0f} Hz, "
          f"groups {', '.join(rec.groups)}")
    noise = (rec.meta or {}).get("noise")
    if noise:
        print(f"sensor noise: {noise}")
    t0 = time.perf_counter()
    ls = fit_least_squares(rec, model="rigid")
    t_ls = time.perf_counter() - t0
    t0 = time.perf_counter()
    oe = fit_output_error(rec, model="rigid")
    t_oe = time.perf_counter() - t0
    print()
    print(f"{'':8s} {'true':>11s} {'least squares':>21s} {'output error':>21s}")
    for name in ("m_pc", "I_pc", "I_k", "f"):
        print(_row(name, truth.get(name), (ls, oe)))
    print("base parameters (what the data determine):")
    true_base = _true_base(truth)
    for j, name in enumerate(ls.base_names):
        tv = float(true_base[j]) if true_base is not None else None
        cells = []
        for est in (ls, oe):
            v = float(est.base_values[j])
            cells.append(f"{v:11.5g} {((v - tv) / tv if tv else float('nan')):+9.2%}")
        t = f"{tv:11.5g}" if tv is not None else f"{'-':>11s}"
        print(f"{name:8s} {t} " + " ".join(cells))
    print("(m_p, m_k, I_pzp, I_kzp enter only through m_pc and I_pc: not identifiable unless one of a pair is fixed)")
    print(f"least squares: {t_ls:.1f} s, output error: {t_oe:.1f} s")
    for est in (ls, oe):
        for w in est.warnings:
            print(f"warning ({est.method}): {w}")
    if args.out:
        out = Path(args.out)
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.absolute().parent))
        try:
            for est in (ls, oe):
                write_outputs(est, [rec], [str(path)], tmp / est.method, truth=truth)
            if out.exists():
                shutil.rmtree(out)
            tmp.rename(out)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        print(f"wrote {out}/ls and {out}/output-error")
    return 0
