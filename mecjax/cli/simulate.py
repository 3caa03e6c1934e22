"""``mecjax simulate``: write a simulated recording (data file + JSON sidecar) with known truth.

Examples::

    mecjax simulate --out run.npz
    mecjax simulate --out run.csv --model paper --scenario turn --duration 10 --rate 200
    mecjax simulate --out noisy.npz --torque-noise-rel 0.02 --encoder-counts 4096 --seed 3
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

SCENARIOS = ("excitation", "straight", "paper", "turn")
_DEFAULT_DURATION = {"excitation": 30.0, "straight": 30.0, "turn": 30.0, "paper": 10.0}


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register the ``simulate`` sub-command (``func=run``).

    Args:
        subparsers: the ``argparse`` sub-parsers action of ``mecjax``
            (``ArgumentParser.add_subparsers()``).

    Returns:
        The ``argparse.ArgumentParser`` of ``mecjax simulate``.
    """
    p = subparsers.add_parser(
        "simulate",
        help="simulate a recording with known parameters (and optional sensor noise)",
        description=(
            "Simulate the robot under the torques that drive a scenario (inverse dynamics of the chosen "
            "model) and write the recording FILE.npz or FILE.csv with its sidecar FILE.json "
            "(geometry, and the true parameters under meta.truth)."
        ),
    )
    p.add_argument("--out", required=True, metavar="FILE", help="output recording, ending in .npz or .csv")
    p.add_argument("--model", choices=("rigid", "paper"), default="rigid", help="simulated model (default: rigid)")
    p.add_argument(
        "--scenario",
        choices=SCENARIOS,
        default="excitation",
        help=(
            "excitation: the default multi-sine excitation (turning while translating); straight: back and "
            "forth on a line; paper: the paper's Section 5 straight line; turn: turning on the spot "
            "(default: excitation)"
        ),
    )
    p.add_argument("--duration", type=float, default=None, metavar="S", help="length [s] (default: 30, paper: 10)")
    p.add_argument("--method", choices=("rk4", "semi_implicit_euler", "euler"), default="rk4",
                   help="integrator (default: rk4)")
    p.add_argument("--torque-hold", choices=("function", "zoh", "linear"), default="function",
                   help="function: torques evaluated at the integrator's stages (default); zoh/linear: the "
                        "sampled torques held, so that replaying the recording reproduces it exactly")
    p.add_argument("--rate", type=float, default=1000.0, metavar="HZ", help="sample rate = integration rate [Hz] (default: 1000)")
    p.add_argument("--torque-noise-rel", type=float, default=0.0, metavar="FRAC",
                   help="torque noise sd as a fraction of the RMS torque (e.g. 0.02)")
    p.add_argument("--torque-noise-sd", type=float, default=0.0, metavar="NM", help="absolute torque noise sd [N m]")
    p.add_argument("--encoder-counts", type=int, default=None, metavar="N", help="encoder resolution [counts/rev]")
    p.add_argument("--speed-noise", type=float, default=0.0, metavar="RAD_S", help="wheel speed noise sd [rad/s]")
    p.add_argument("--pose-noise", type=str, default="0", metavar="SD",
                   help="pose noise sd: one number, or x,y,beta [m, m, rad]")
    p.add_argument("--roller-ripple", type=float, default=0.0, metavar="NM",
                   help="amplitude of the roller-passing torque ripple in the torque readings [N m]")
    p.add_argument("--n-rollers", type=int, default=8, metavar="N", help="rollers per wheel (default: 8)")
    p.add_argument("--record", type=str, default="phi,phi_dot,pose", metavar="GROUPS",
                   help="motion groups to record, comma-separated (default: phi,phi_dot,pose)")
    p.add_argument("--seed", type=int, default=0, help="noise seed (default: 0)")
    p.add_argument("--params-json", type=str, default=None, metavar="FILE",
                   help="JSON object of RobotParams fields overriding the paper's values (SI units)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing FILE and its sidecar")
    p.set_defaults(func=run)
    return p


def _params(path):
    from ..params import FIELDS, RobotParams

    if path is None:
        return RobotParams.paper()
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"--params-json: no such file {str(path)!r}")
    try:
        values = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"--params-json {path}: not valid JSON ({exc})") from None
    if not isinstance(values, dict):
        raise ValueError(f"--params-json {path}: expected a JSON object of RobotParams fields {FIELDS}")
    unknown = sorted(set(values) - set(FIELDS))
    if unknown:
        raise ValueError(f"--params-json {path}: unknown field(s) {unknown}; expected some of {FIELDS}")
    for key, value in values.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"--params-json {path}: {key!r} must be a number, got {value!r}")
        try:
            finite = math.isfinite(float(value))
        except OverflowError:
            finite = False
        if not finite:
            raise ValueError(f"--params-json {path}: {key!r} must be a finite number in SI units, got {str(value)[:40]}")
    return RobotParams.paper(**{k: float(v) for k, v in values.items()})


def _pose_sd(text):
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise ValueError(f"--pose-noise must be one number or x,y,beta, got {text!r}") from None
    if len(values) not in (1, 3):
        raise ValueError(f"--pose-noise must be one number or x,y,beta, got {text!r}")
    return values[0] if len(values) == 1 else tuple(values)


def run(args) -> int:
    """Simulate the recording that ``args`` describe and write it; returns the exit status.

    Args:
        args: the parsed ``argparse.Namespace`` (``out``, ``model``,
            ``scenario``, ``duration`` [s], ``method``, ``torque_hold``,
            ``rate`` [Hz], ``torque_noise_rel``, ``torque_noise_sd`` [N m],
            ``encoder_counts`` [counts/rev], ``speed_noise`` [rad/s],
            ``pose_noise`` [m, m, rad], ``roller_ripple`` [N m],
            ``n_rollers``, ``record``, ``seed``, ``params_json``,
            ``overwrite``).

    Returns:
        0 on success (bad options raise ``ValueError``, an existing output
        :class:`~mecjax.cli.outputs.OutputExistsError`; :func:`mecjax.cli.main`
        turns them into exit status 1 and 2). The recording and its sidecar
        are written through :class:`~mecjax.cli.outputs.Outputs`: both or
        neither, and nothing else.
    """
    from .. import excitation, recording, trajectories
    from ..sensors import SensorNoise
    from ..simulation import simulate_excitation, simulate_set_trajectory
    from . import provenance
    from ..outputs import Outputs
    from .progress import Stages

    out = Path(args.out)
    if out.suffix.lower() not in (".npz", ".csv"):
        raise ValueError(f"--out must end in .npz or .csv, got {args.out!r}")
    side = recording.sidecar_path(out)
    inputs = [Path(args.params_json)] if args.params_json else []
    outputs = Outputs([out, side], overwrite=args.overwrite, inputs=inputs)
    if not (math.isfinite(args.rate) and args.rate > 0):
        raise ValueError(f"--rate must be a positive number of Hz, got {args.rate}")
    duration = _DEFAULT_DURATION[args.scenario] if args.duration is None else args.duration
    if not (math.isfinite(duration) and duration > 0):
        raise ValueError(f"--duration must be a positive number of seconds, got {duration}")
    n = round(duration * args.rate)
    if n < 1 or not math.isclose(n, duration * args.rate, rel_tol=1e-9, abs_tol=1e-9):
        raise ValueError(f"--duration {duration} s is not a whole number of samples at --rate {args.rate} Hz")
    dt = 1.0 / args.rate
    duration = n * dt
    noise = SensorNoise(
        torque_sd=args.torque_noise_sd,
        torque_sd_rel=args.torque_noise_rel,
        encoder_counts=args.encoder_counts,
        speed_sd=args.speed_noise,
        pose_sd=_pose_sd(args.pose_noise),
        roller_ripple=args.roller_ripple,
        n_rollers=args.n_rollers,
    )
    record = tuple(g.strip() for g in args.record.split(",") if g.strip())
    params = _params(args.params_json)
    meta = {"scenario": args.scenario, "command": "mecjax simulate",
            "provenance": provenance.record(argv=getattr(args, "argv", None), inputs=inputs,
                                            started=provenance.utc_now())}
    common = dict(model=args.model, method=args.method, torque_hold=args.torque_hold,
                  noise=None if noise.is_zero else noise, seed=args.seed, record=record, meta=meta)
    stages = Stages("simulate", 2, quiet=getattr(args, "quiet", False))
    with stages, outputs:
        with stages.stage(f"simulating {duration:g} s at {args.rate:g} Hz ({args.model} model, {args.scenario})"):
            if args.scenario == "paper":
                rec = simulate_set_trajectory(params, trajectories.StraightLine().pose, duration, dt, **common)
            else:
                make = {"excitation": excitation.default_excitation, "straight": excitation.straight_excitation,
                        "turn": excitation.turn_excitation}[args.scenario]
                rec = simulate_excitation(params, make(duration), dt, **common)
        with stages.stage("writing the recording"):
            recording.save(rec, outputs.path(out))
    print(
        f"wrote {out} and {side}: {rec.n} samples over {rec.duration:g} s at {rec.sample_rate:g} Hz, "
        f"model {args.model}, scenario {args.scenario}, groups {', '.join(rec.groups)}"
        + ("" if noise.is_zero else f", noise {noise.to_dict()} (seed {args.seed})")
    )
    return 0
