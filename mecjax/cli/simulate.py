"""``mecjax simulate``: write a simulated recording (data file + JSON sidecar) with known truth.

Examples::

    mecjax simulate --out run.npz
    mecjax simulate --out run.csv --model paper --scenario turn --duration 10 --rate 200
    mecjax simulate --out noisy.npz --torque-noise-rel 0.02 --encoder-counts 4096 --seed 3
    mecjax simulate --out robot.csv --preset competition --input duty --voltage 12 --rate 40 \
        --integration-rate 1000 --jitter 0.2 --stale 0.02 --delay 0.02 --record pose,twist
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

SCENARIOS = ("excitation", "straight", "paper", "turn")
PRESETS = ("paper", "competition")
# --input's choices -> the recording's input kind.
INPUT_CHOICES = {"torque": "tau", "current": "current", "duty": "duty"}
_MOTOR_FIELDS = ("gear_ratio", "k_t", "k_e", "resistance")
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
    p.add_argument("--preset", choices=PRESETS, default="paper",
                   help="the simulated robot: paper (the paper's 3.6 kg robot, default) or competition (a 13 kg "
                        "chassis with 12 V gear motors, RobotParams.competition)")
    p.add_argument("--method", choices=("rk4", "semi_implicit_euler", "euler"), default="rk4",
                   help="integrator (default: rk4)")
    p.add_argument("--gearbox-coulomb", type=str, default=None, metavar="NM",
                   help="gearbox Coulomb friction tau_c sgn(phi_dot) at each wheel [N m]: one number or four, "
                        "tau_c1,..,tau_c4 (RobotParams.losses; default: none)")
    p.add_argument("--gearbox-viscous", type=str, default=None, metavar="NMS",
                   help="gearbox viscous friction b phi_dot at each wheel [N m s/rad]: one number or four")
    p.add_argument("--body-damping", type=str, default=None, metavar="D",
                   help="the rollers' body-frame viscous damping d_x,d_y,d_beta [N s/m, N s/m, N m s/rad] (or one "
                        "number for all three)")
    p.add_argument("--input", choices=tuple(INPUT_CHOICES), default="torque", dest="input_kind",
                   help="what the log records as input: torque (wheel torques tau, default), current (motor "
                        "currents, tau = G k_t i) or duty (duty cycles in [-1, 1] with the supply voltage, a DC "
                        "motor with back-EMF in the loop)")
    p.add_argument("--voltage", type=float, default=None, metavar="V",
                   help="supply (battery) voltage [V] of --input duty (default: 12)")
    p.add_argument("--zero-power", choices=("brake", "coast"), default=None,
                   help="what the motor driver does at zero duty, --input duty only (default: brake)")
    p.add_argument("--motor-json", type=str, default=None, metavar="FILE",
                   help="JSON object of motor constants (gear_ratio, k_t [N m/A], k_e [V s/rad], resistance "
                        "[Ohm]) overriding the goBILDA 5203 312 rpm motor's, for --input current or duty")
    p.add_argument("--input-hold", "--torque-hold", choices=("function", "zoh", "linear"), default=None,
                   dest="torque_hold",
                   help="how the actuator sees the input between samples. function: the scenario's input "
                        "function at the integrator's stages (torque or current); zoh / linear: the logged "
                        "samples held / interpolated, as a controller commands them (then replaying the "
                        "recording reproduces it). Default: function for torque logged at the integration "
                        "rate without --jitter or --delay, zoh otherwise")
    p.add_argument("--rate", type=float, default=1000.0, metavar="HZ",
                   help="log (sample) rate [Hz] (default: 1000)")
    p.add_argument("--integration-rate", type=float, default=None, metavar="HZ",
                   help="integration rate [Hz], a whole multiple of --rate (default: --rate; e.g. 1000 for a "
                        "40 Hz log)")
    p.add_argument("--jitter", type=float, default=0.0, metavar="FRAC",
                   help="timing jitter: each sample interval is the period times 1 + FRAC U, U uniform in "
                        "[-1, 1], rounded to the integration step (e.g. 0.2 for +-20 %%; in [0, 1))")
    p.add_argument("--stale", type=float, default=0.0, metavar="FRAC",
                   help="fraction of rows (in [0, 1)) whose motion repeats the previous row's while the "
                        "inputs are fresh, as a logger that missed a sensor update writes them")
    p.add_argument("--stops", type=int, default=0, metavar="N",
                   help="N stops of --stop-length seconds, evenly spread over the run, in which the commanded "
                        "input is exactly zero: the motors brake or coast (--zero-power) (default: 0)")
    p.add_argument("--stop-length", type=float, default=0.5, metavar="S", help="length of each stop [s] (default: 0.5)")
    p.add_argument("--delay", type=float, default=0.0, metavar="S",
                   help="input delay [s]: the actuator sees each logged input this long after its row's time")
    p.add_argument("--torque-noise-rel", type=float, default=0.0, metavar="FRAC",
                   help="torque noise sd as a fraction of the RMS torque (e.g. 0.02)")
    p.add_argument("--torque-noise-sd", type=float, default=0.0, metavar="NM", help="absolute torque noise sd [N m]")
    p.add_argument("--encoder-counts", type=int, default=None, metavar="N", help="encoder resolution [counts/rev]")
    p.add_argument("--speed-noise", type=float, default=0.0, metavar="RAD_S", help="wheel speed noise sd [rad/s]")
    p.add_argument("--pose-noise", type=str, default="0", metavar="SD",
                   help="pose noise sd: one number, or x,y,beta [m, m, rad]")
    p.add_argument("--twist-noise", type=str, default="0", metavar="SD",
                   help="odometry twist noise sd: one number, or v_x,v_y,beta_dot [m/s, m/s, rad/s]")
    p.add_argument("--yaw-rate-noise", type=float, default=0.0, metavar="RAD_S", help="gyro yaw-rate noise sd [rad/s]")
    p.add_argument("--current-noise", type=float, default=0.0, metavar="A", help="motor current noise sd [A]")
    p.add_argument("--voltage-noise", type=float, default=0.0, metavar="V",
                   help="noise sd of the logged supply voltage [V] (the motor sees the true voltage)")
    p.add_argument("--roller-ripple", type=float, default=0.0, metavar="NM",
                   help="amplitude of the roller-passing torque ripple in the torque readings [N m]")
    p.add_argument("--n-rollers", type=int, default=8, metavar="N", help="rollers per wheel (default: 8)")
    p.add_argument("--record", type=str, default="phi,phi_dot,pose", metavar="GROUPS",
                   help="motion groups to record, comma-separated, of phi, phi_dot, pose, twist (odometry "
                        "body-frame v_x, v_y, beta_dot) and yaw_rate (gyro) (default: phi,phi_dot,pose)")
    p.add_argument("--seed", type=int, default=0, help="noise seed (default: 0)")
    p.add_argument("--params-json", type=str, default=None, metavar="FILE",
                   help="JSON object of RobotParams fields overriding the preset's values (SI units)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing FILE and its sidecar")
    p.set_defaults(func=run)
    return p


def _json_numbers(path, flag, fields, what) -> dict:
    """The JSON object of numbers in ``path`` (keys some of ``fields``), for ``flag``'s messages."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{flag}: no such file {str(path)!r}")
    try:
        values = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{flag} {path}: not valid JSON ({exc})") from None
    if not isinstance(values, dict):
        raise ValueError(f"{flag} {path}: expected a JSON object of {what} {fields}")
    unknown = sorted(set(values) - set(fields))
    if unknown:
        raise ValueError(f"{flag} {path}: unknown field(s) {unknown}; expected some of {fields}")
    for key, value in values.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"{flag} {path}: {key!r} must be a number, got {value!r}")
        try:
            finite = math.isfinite(float(value))
        except OverflowError:
            finite = False
        if not finite:
            raise ValueError(f"{flag} {path}: {key!r} must be a finite number in SI units, got {str(value)[:40]}")
    return {k: float(v) for k, v in values.items()}


def _params(path, preset="paper"):
    from ..params import EXTRA_FIELDS, FIELDS, RobotParams

    make = {"paper": RobotParams.paper, "competition": RobotParams.competition}[preset]
    if path is None:
        return make()
    # lateral_gain (the rollers' kinematic gain, rigid model) beside the paper's fields; the sidecar records it
    return make(**_json_numbers(path, "--params-json", FIELDS + EXTRA_FIELDS, "RobotParams fields"))


def _motor(path):
    """The goBILDA 5203 312 rpm motor's constants, overridden by ``--motor-json``."""
    import dataclasses

    from ..params import MotorParams

    motor = MotorParams.gobilda_5203_312rpm()
    if path is None:
        return motor
    values = _json_numbers(path, "--motor-json", _MOTOR_FIELDS, "motor constants")
    for key, value in values.items():
        if value <= 0:
            raise ValueError(f"--motor-json {path}: {key!r} must be positive, got {value:g}")
    return dataclasses.replace(motor, **values)


def _pose_sd(text, flag="--pose-noise", columns="x,y,beta"):
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise ValueError(f"{flag} must be one number or {columns}, got {text!r}") from None
    if len(values) not in (1, 3):
        raise ValueError(f"{flag} must be one number or {columns}, got {text!r}")
    return values[0] if len(values) == 1 else tuple(values)


def _numbers(text, flag, n, columns):
    """One non-negative number, or ``n`` comma-separated ones (``columns`` names them), as a tuple of ``n``."""
    expected = f"one non-negative number or {n} ({columns})"
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise ValueError(f"{flag} must be {expected}, got {text!r}") from None
    if len(values) not in (1, n):
        raise ValueError(f"{flag} must be {expected}, got {text!r}")
    for i, v in enumerate(values):
        if not (math.isfinite(v) and v >= 0):
            where = f" (column {i + 1}, {columns.split(',')[i]})" if len(values) > 1 else ""
            raise ValueError(f"{flag} must be {expected}, got {v:g}{where}")
    return tuple(values * n if len(values) == 1 else values)


def _losses(args):
    """The ``--gearbox-coulomb/--gearbox-viscous/--body-damping`` losses, or ``None`` without any."""
    given = {"tau_c": (args.gearbox_coulomb, "--gearbox-coulomb", 4, "tau_c1,tau_c2,tau_c3,tau_c4"),
             "b": (args.gearbox_viscous, "--gearbox-viscous", 4, "b1,b2,b3,b4"),
             "d": (args.body_damping, "--body-damping", 3, "d_x,d_y,d_beta")}
    values = {k: _numbers(text, flag, n, cols) for k, (text, flag, n, cols) in given.items() if text is not None}
    if not values:
        return None
    from ..losses import Losses

    return Losses(**values)


def _fraction(value, flag, what):
    if not (math.isfinite(value) and 0 <= value < 1):
        raise ValueError(f"{flag} must be {what} in [0, 1), got {value:g}")
    return value


def _check_log_options(args, kind):
    """One-line errors for the options of the input kind and the log timing."""
    if kind != "duty":
        for flag, value in (("--voltage", args.voltage), ("--zero-power", args.zero_power)):
            if value is not None:
                raise ValueError(f"{flag} applies to --input duty, not --input {args.input_kind}")
        if args.voltage_noise:
            raise ValueError(f"--voltage-noise applies to --input duty, not --input {args.input_kind}")
    if kind == "tau" and args.motor_json is not None:
        raise ValueError("--motor-json applies to --input current or duty, not --input torque")
    if kind != "current" and args.current_noise:
        raise ValueError(f"--current-noise applies to --input current, not --input {args.input_kind}")
    if kind != "tau":
        for flag, value in (("--torque-noise-rel", args.torque_noise_rel), ("--torque-noise-sd", args.torque_noise_sd),
                            ("--roller-ripple", args.roller_ripple)):
            if value:
                raise ValueError(f"{flag} applies to --input torque, not --input {args.input_kind} "
                                 "(see --current-noise and --voltage-noise)")
    if args.voltage is not None and not (math.isfinite(args.voltage) and args.voltage > 0):
        raise ValueError(f"--voltage must be a positive number of volts, got {args.voltage:g}")
    if args.integration_rate is not None and not (math.isfinite(args.integration_rate) and args.integration_rate > 0):
        raise ValueError(f"--integration-rate must be a positive number of Hz, got {args.integration_rate:g}")
    _fraction(args.jitter, "--jitter", "a fraction of the sample period")
    _fraction(args.stale, "--stale", "a fraction of the rows")
    if args.stops < 0:
        raise ValueError(f"--stops must be a non-negative number of stops, got {args.stops}")
    if not (math.isfinite(args.stop_length) and args.stop_length > 0):
        raise ValueError(f"--stop-length must be a positive number of seconds, got {args.stop_length:g}")
    if args.stops and args.torque_hold == "function":
        raise ValueError("--stops need a held input: --input-hold zoh or linear")
    if not (math.isfinite(args.delay) and args.delay >= 0):
        raise ValueError(f"--delay must be a non-negative number of seconds, got {args.delay:g}")
    if kind == "duty" and args.torque_hold == "function":
        raise ValueError("--input-hold function needs --input torque or current: a duty log is held by its driver "
                         "(zoh or linear)")


def run(args) -> int:
    """Simulate the recording that ``args`` describe and write it; returns the exit status.

    Args:
        args: the parsed ``argparse.Namespace`` (``out``, ``model``,
            ``scenario``, ``duration`` [s], ``preset``, ``method``,
            ``input_kind`` (torque, current, duty), ``voltage`` [V],
            ``zero_power``, ``motor_json``, ``torque_hold`` (the input hold),
            ``rate`` [Hz], ``integration_rate`` [Hz], ``jitter``, ``stale``,
            ``delay`` [s], ``torque_noise_rel``, ``torque_noise_sd`` [N m],
            ``encoder_counts`` [counts/rev], ``speed_noise`` [rad/s],
            ``pose_noise`` [m, m, rad], ``twist_noise`` [m/s, m/s, rad/s],
            ``yaw_rate_noise`` [rad/s], ``current_noise`` [A],
            ``voltage_noise`` [V], ``roller_ripple`` [N m], ``n_rollers``,
            ``record``, ``seed``, ``params_json``, ``overwrite``).

    Returns:
        0 on success (bad options raise ``ValueError``, an existing output
        :class:`~mecjax.cli.outputs.OutputExistsError`; :func:`mecjax.cli.main`
        turns them into exit status 1 and 2). The recording and its sidecar
        are written through :class:`~mecjax.cli.outputs.Outputs`: both or
        neither, and nothing else.
    """
    from .. import excitation, recording, trajectories
    from ..robot_logs import mark_stale, random_stream, simulate_log
    from ..sensors import SensorNoise
    from ..simulation import _set_state0, simulate_excitation, simulate_set_trajectory
    from . import provenance
    from ..outputs import Outputs
    from .progress import Stages

    out = Path(args.out)
    if out.suffix.lower() not in (".npz", ".csv"):
        raise ValueError(f"--out must end in .npz or .csv, got {args.out!r}")
    side = recording.sidecar_path(out)
    inputs = [Path(f) for f in (args.params_json, args.motor_json) if f]
    outputs = Outputs([out, side], overwrite=args.overwrite, inputs=inputs)
    kind = INPUT_CHOICES[args.input_kind]
    _check_log_options(args, kind)
    if not (math.isfinite(args.rate) and args.rate > 0):
        raise ValueError(f"--rate must be a positive number of Hz, got {args.rate}")
    integration_rate = args.rate if args.integration_rate is None else args.integration_rate
    duration = _DEFAULT_DURATION[args.scenario] if args.duration is None else args.duration
    if not (math.isfinite(duration) and duration > 0):
        raise ValueError(f"--duration must be a positive number of seconds, got {duration}")
    legacy = (kind == "tau" and integration_rate == args.rate and args.jitter == 0 and args.delay == 0
              and not args.stops)
    if legacy:
        n = round(duration * args.rate)
        if n < 1 or not math.isclose(n, duration * args.rate, rel_tol=1e-9, abs_tol=1e-9):
            raise ValueError(f"--duration {duration} s is not a whole number of samples at --rate {args.rate} Hz")
    else:
        n = round(duration * integration_rate)
        if n < 1 or not math.isclose(n, duration * integration_rate, rel_tol=1e-9, abs_tol=1e-9):
            raise ValueError(f"--duration {duration} s is not a whole number of integration steps at "
                             f"--integration-rate {integration_rate:g} Hz")
        every = round(integration_rate / args.rate)
        if args.jitter == 0 and not math.isclose(every, integration_rate / args.rate, rel_tol=1e-9):
            raise ValueError(f"--integration-rate {integration_rate:g} Hz must be a whole multiple of --rate "
                             f"{args.rate:g} Hz")
        if integration_rate < args.rate:
            raise ValueError(f"--integration-rate {integration_rate:g} Hz must be at least --rate {args.rate:g} Hz")
    stops = _stops(args.stops, args.stop_length, duration)
    dt = 1.0 / args.rate
    noise = SensorNoise(
        torque_sd=args.torque_noise_sd,
        torque_sd_rel=args.torque_noise_rel,
        encoder_counts=args.encoder_counts,
        speed_sd=args.speed_noise,
        pose_sd=_pose_sd(args.pose_noise),
        roller_ripple=args.roller_ripple,
        n_rollers=args.n_rollers,
        twist_sd=_pose_sd(args.twist_noise, "--twist-noise", "v_x,v_y,beta_dot"),
        yaw_rate_sd=args.yaw_rate_noise,
        current_sd=args.current_noise,
        voltage_sd=args.voltage_noise,
    )
    record = tuple(g.strip() for g in args.record.split(",") if g.strip())
    params = _params(args.params_json, args.preset)
    losses = _losses(args)
    if losses is not None:
        params = params.replace(losses=losses)
    motor = _motor(args.motor_json) if kind != "tau" else None
    hold = args.torque_hold or ("function" if legacy else "zoh")
    meta = {"scenario": args.scenario, "preset": args.preset, "command": "mecjax simulate",
            "provenance": provenance.record(argv=getattr(args, "argv", None), inputs=inputs,
                                            started=provenance.utc_now())}
    stages = Stages("simulate", 2, quiet=getattr(args, "quiet", False))
    rate_text = f"{args.rate:g} Hz" + ("" if integration_rate == args.rate else f" (integrated at {integration_rate:g} Hz)")
    with stages, outputs:
        with stages.stage(f"simulating {duration:g} s at {rate_text} ({args.model} model, {args.scenario})"):
            if legacy:
                common = dict(model=args.model, method=args.method, torque_hold=hold,
                              noise=None if noise.is_zero else noise, seed=args.seed, record=record, meta=meta)
                if args.scenario == "paper":
                    rec = simulate_set_trajectory(params, trajectories.StraightLine().pose, n * dt, dt, **common)
                else:
                    rec = simulate_excitation(params, _excitation(excitation, args.scenario, n * dt), dt, **common)
                if args.stale:
                    rec, _ = mark_stale(rec, args.stale, random_stream(args.seed, "stale"))
            else:
                duration = n / integration_rate
                if args.scenario == "paper":
                    pose_fn = trajectories.StraightLine().pose
                    design = trajectories.set_torques(params, pose_fn, model=args.model)
                    state0 = _set_state0(pose_fn, params, 0.0)
                else:
                    exc = _excitation(excitation, args.scenario, duration)
                    design, state0 = exc.torques(params, model=args.model), exc.initial_state(params)
                    meta["excitation"] = exc.describe()
                rec = simulate_log(
                    params, design, state0, duration, input_kind=kind, motor=motor,
                    voltage=12.0 if args.voltage is None else args.voltage, zero_power=args.zero_power or "brake",
                    rate=args.rate, integration_rate=integration_rate, jitter=args.jitter, stale=args.stale,
                    delay=args.delay, stops=stops, hold=hold, record=record, noise=None if noise.is_zero else noise,
                    seed=args.seed, model=args.model, method=args.method, meta=dict(meta, torque_hold=hold),
                )
        with stages.stage("writing the recording"):
            recording.save(rec, outputs.path(out))
    extras = [f"input {args.input_kind}"]
    if args.jitter:
        extras.append(f"jitter +-{100 * args.jitter:g} %")
    if args.stale:
        extras.append(f"{len(rec.meta['stale_rows'])} stale rows")
    if args.delay:
        extras.append(f"delay {args.delay:g} s")
    print(
        f"wrote {out} and {side}: {rec.n} samples over {rec.duration:g} s at {rec.sample_rate:g} Hz, "
        f"model {args.model}, scenario {args.scenario}, groups {', '.join(rec.motion_groups)}, {', '.join(extras)}"
        + ("" if noise.is_zero else f", noise {noise.to_dict()} (seed {args.seed})")
    )
    return 0


def _stops(n, length, duration):
    """``n`` stops of ``length`` s centred at ``(k + 1/2) duration / n``: a list of ``(start, end)`` [s]."""
    if n * length >= duration:
        raise ValueError(f"--stops {n} of --stop-length {length:g} s do not fit in --duration {duration:g} s")
    return [((k + 0.5) * duration / n - length / 2, (k + 0.5) * duration / n + length / 2) for k in range(n)]


def _excitation(excitation, scenario, duration):
    make = {"excitation": excitation.default_excitation, "straight": excitation.straight_excitation,
            "turn": excitation.turn_excitation}[scenario]
    return make(duration)
