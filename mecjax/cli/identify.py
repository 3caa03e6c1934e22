"""``mecjax identify``: estimate masses, inertias and rolling friction from recordings.

Examples::

    mecjax identify run.npz --out fit/
    mecjax identify run1.npz run2.csv --model rigid --method ls --fix m_pc=3.6 --out fit/
    mecjax identify run.npz --method output-error --validate heldout.npz --out fit/ --overwrite

Prints the parameter table, then what the fit found (residual per signal
group, variance factor, validation, warnings, run time, the files written),
and writes ``DIR/result.json`` (keys ``model``, ``method``, ``parameters``,
``base_parameters``, ``fit``, ``validation`` (a list, one entry per
``--validate`` file), ``identifiability``, ``warnings``, ``lateral_gain``
(the rollers' kinematic gain used, where it came from, and the one the
wheel and platform motion show), ``truth`` when the
recording knows it, ``provenance``) and the figures. Only those files are
written (see :mod:`mecjax.cli.outputs`): other files in ``DIR`` are never
touched, ``--overwrite`` replaces only this command's files, and a failure
leaves nothing behind.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from .. import outputs as _outputs
from ..outputs import UsageError
from .messages import warn
from .progress import Stages

METHODS = ("ls", "output-error", "both")
FRICTION = ("rolling", "coulomb", "coulomb-viscous")


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``mecjax identify`` on the sub-command parsers; returns its parser.

    Args:
        subparsers: the ``argparse`` sub-parsers action of ``mecjax``
            (``ArgumentParser.add_subparsers()``).

    Returns:
        The ``argparse.ArgumentParser`` of ``mecjax identify``.
    """
    p = subparsers.add_parser(
        "identify",
        help="identify the robot's masses, inertias and rolling friction from recordings",
        description=(
            "Identify the base parameters (and the physical parameters they determine) of one robot from "
            "one or more recordings (NAME.npz or NAME.csv with the sidecar NAME.json holding the geometry)."
        ),
    )
    p.add_argument("recordings", nargs="+", metavar="RECORDING",
                   help="recording files of one robot (or logs: ROS 2 bags, CSV files, with --map)")
    p.add_argument("--map", metavar="MAP", default=None,
                   help="a mapping file (.toml/.yaml, see docs/your-robot.md): read each RECORDING (and HELDOUT) "
                        "as a log, as `mecjax import` does")
    p.add_argument("--model", choices=("rigid", "paper"), default="rigid", help="model to fit (default: rigid)")
    p.add_argument("--method", choices=METHODS, default="ls",
                   help="ls: inverse-dynamics least squares; output-error: simulation-error fit; both: least "
                        "squares, then output error started from it, and where they disagree (default: ls)")
    p.add_argument("--friction", choices=FRICTION, default="rolling",
                   help="wheel friction: rolling (the paper's N f sgn(phi_dot)), coulomb (per-wheel "
                        "tau_c,i sgn(phi_dot_i)) or coulomb-viscous (plus b_i phi_dot_i), for both estimators "
                        "(default: rolling)")
    p.add_argument("--shared-friction", action="store_true",
                   help="one Coulomb (and viscous) coefficient for all four wheels instead of one per wheel")
    p.add_argument("--damping", choices=("none", "body"), default="none",
                   help="body-frame damping of the platform, for both estimators: none, or body (the rollers' viscous "
                        "resistance -diag(d_x, d_y, d_beta) [v_x, v_y, beta_dot], identified >= 0; needs sideways "
                        "or turning motion; default: none)")
    p.add_argument("--com-offset", action="store_true",
                   help="also fit the centre of mass's offset from the platform centre S (rigid model, least squares "
                        "only): the first moments m_pc_c_x, m_pc_c_y [kg m] and c_x, c_y [m]")
    p.add_argument("--fix", action="append", default=[], metavar="NAME=VALUE",
                   help="a known value (SI), e.g. --fix m_pc=3.6 --fix I_k=5e-4; repeatable")
    p.add_argument("--validate", nargs="+", action="extend", default=[], metavar="HELDOUT",
                   help="held-out recordings to predict (one or more)")
    p.add_argument("--horizons", type=_horizons, default=(0.25, 0.5, 1.0), metavar="H1,H2,...",
                   help="k-step-ahead prediction horizons [s] on each HELDOUT: from many start points, the state "
                        "taken from the measurements, the recorded inputs simulated for H seconds (default: 0.25,0.5,1)")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="output folder for result.json and the figures (created if missing; other files in it are kept)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace this command's own files (result.json, figures) if DIR already has them")
    p.add_argument("--cutoff", type=float, default=None, metavar="HZ",
                   help="zero-phase low-pass cut-off for least squares [Hz] (default: 5)")
    p.add_argument("--filter", choices=("butterworth", "savgol", "none"), default="butterworth",
                   help="zero-phase filter for least squares (default: butterworth)")
    p.add_argument("--motion", choices=("auto", "phi", "phi_dot", "twist", "pose"), default="auto",
                   help="motion group least squares differentiates (default: phi, else phi_dot, else twist, else pose)")
    p.add_argument("--delay", default="0", metavar="SECONDS|auto",
                   help="the input delay [s] (the input acting at t is the one logged at t - delay), held fixed, or "
                        "auto: estimated with its interval, by least squares from 0 to 0.2 s and by output error from "
                        "the profile of its cost over the delay (with --method both output error refines least "
                        "squares' estimate, searching around it; alone it starts from its least-squares start's "
                        "estimate) (default: 0)")
    p.add_argument("--low-speed", type=_non_negative("--low-speed", "rad/s"), default=None, metavar="RAD_S",
                   help="least squares: leave out the samples at which some wheel turns slower than this or reverses "
                        "(there the friction law tanh(5 phi_dot) (4.2) does not hold: a slow or sticking wheel's "
                        "friction is anything within +-N f); 0.5 removes the friction law's bias on logs whose wheels stick "
                        "(default: 0, keep every sample)")
    p.add_argument("--low-speed-margin", type=_non_negative("--low-speed-margin", "s"), default=None, metavar="SECONDS",
                   help="least squares: also leave out the samples within this time of a low-speed one (default: 0)")
    p.add_argument("--segments", type=int, default=None, metavar="N",
                   help="output error: multiple-shooting segments per recording (default: one per second; 1: single shooting)")
    p.add_argument("--max-iter", type=int, default=100, help="output error: iteration limit (default: 100)")
    p.add_argument("--noise", nargs="+", action="extend", default=[], metavar="GROUP=SD[,SD...]",
                   help="output error: the sensors' noise sd per motion group, e.g. --noise pose=0.005,0.005,0.01 "
                        "phi=4e-4 phi_dot=0.02 twist=0.01,0.01,0.02 yaw_rate=0.005 (phi [rad], phi_dot [rad/s], pose "
                        "[m, m, rad], twist: odometry's body-frame v_x, v_y, beta_dot [m/s, m/s, rad/s], yaw_rate: a "
                        "gyro [rad/s]; one number for a whole group); 'auto': the "
                        "groups left at the defaults, from the residuals of a first fit (default: the sidecar's "
                        "meta[\"noise\"], else the data's own noise floor, else encoder, motion-capture and odometry defaults; "
                        "result.json's fit.noise says which)")
    p.add_argument("--no-figures", action="store_true", help="write result.json only")
    p.add_argument("--force", action="store_true",
                   help="fit even when a recording's wheel conventions look wrong (a flipped wheel sign or a swapped "
                        "wheel order, see docs/your-robot.md); the finding is then a warning in result.json")
    p.add_argument("--lateral-gain", dest="lateral_gain", default=None, metavar="auto|VALUE",
                   help="the rollers' lateral kinematic gain g_y (sideways motion per wheel turn over the ideal "
                        "wheel's; rigid model): a number in [0.5, 1.5], or auto: measured from recordings with both "
                        "wheel and platform motion (default: the sidecar's geometry lateral_gain, else the formula of "
                        "its n_rollers, else 1)")
    for key, unit in (("R", "m"), ("r", "m"), ("s_x", "m"), ("s_y", "m"), ("g", "m/s^2")):
        p.add_argument(f"--{key.replace('_', '-')}", dest=f"geom_{key}", type=float, default=None,
                       metavar="VALUE", help=f"override the sidecar's {key} [{unit}]")
    p.set_defaults(func=run)
    return p


def _non_negative(flag: str, unit: str):
    """An ``argparse`` type: a finite number >= 0 (``flag`` and ``unit`` for the message)."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number of {unit} >= 0, got {text!r}") from None
        if not (math.isfinite(value) and value >= 0.0):
            raise argparse.ArgumentTypeError(f"expected a finite number of {unit} >= 0, got {text!r}")
        return value

    parse.__name__ = flag
    return parse


def _horizons(text: str) -> tuple[float, ...]:
    """``--horizons``: comma-separated seconds, each positive."""
    from identification.prediction import parse_horizons

    try:
        return parse_horizons(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc).removeprefix("--horizons: ")) from None


def figure_names(n_fit: int, n_validate: int, *, trace: bool = True) -> list[str]:
    """Every figure ``identify`` may write for ``n_fit`` fitted and ``n_validate`` held-out recordings.

    The names are fixed before the fit (so that existing files are checked
    first); a figure that does not apply (no recorded motion, no trace) is
    simply not written.
    """
    from identification.report import figure_names as names

    return names(n_fit, n_validate, trace=trace)


def _load(paths, overrides, map_file=None):
    from mecjax.io.log import read_recording

    recs = []
    for path in paths:
        rec = read_recording(path, map_file)
        if overrides:
            rec = rec.replace(geometry={**rec.geometry, **overrides})
        missing = [k for k in ("R", "r", "s_x", "s_y") if k not in rec.geometry]
        if missing:
            raise ValueError(f"{path}: the geometry lacks {', '.join(missing)} (add it to the sidecar or pass the flags)")
        recs.append(rec)
    return recs


def parse_lateral_gain(text):
    """``--lateral-gain``: ``None`` (not given), ``"auto"`` or a number in [0.5, 1.5]; else a UsageError."""
    if text is None:
        return None
    if str(text).strip().lower() == "auto":
        return "auto"
    try:
        value = float(text)
    except ValueError:
        raise UsageError(f"--lateral-gain {text}: expected a number (e.g. 0.9885) or 'auto'") from None
    if not (math.isfinite(value) and 0.5 <= value <= 1.5):
        raise UsageError(f"--lateral-gain {text}: the lateral kinematic gain g_y must lie in [0.5, 1.5] (1: the ideal "
                         "wheel; 12 rollers: 0.9885)")
    return value


def lateral_gain_setup(recs, heldout, choice, spec, model="rigid"):
    """Apply ``--lateral-gain`` and measure the gain where the recordings allow.

    Args:
        recs, heldout: the fitted and held-out recordings.
        choice: :func:`parse_lateral_gain`'s result.
        spec: least squares' filter (the estimate filters wheel and platform motion with it).
        model: the model fitted (the paper's takes only g_y = 1).

    Returns:
        ``(recs, heldout, info)``: the recordings with ``geometry["lateral_gain"]`` set when
        ``choice`` is a number or ``"auto"`` (``auto`` also sets ``lateral_gain_sd``, the measurement's
        standard error, which both estimators add to their intervals; a number is exact and drops it); ``info`` for ``result.json``'s ``lateral_gain`` (``value``
        used, ``source``, ``estimate``: :func:`identification.kinematic_gain.estimate` or ``None``).
        A measured gain whose interval excludes the one used is the estimators' own warning
        (:func:`identification.kinematic_gain.fit_warning`, in ``Estimate.warnings``).

    Raises:
        ValueError: ``auto`` without a recording that determines the gain.
    """
    from identification import kinematic_gain
    from mecjax.recording import lateral_gain_of

    est = kinematic_gain.estimate(recs, spec)
    if choice == "auto":
        if est is None or not est["determined"]:
            why = ("no recording has both wheel motion (phi or phi_dot) and platform motion (pose or twist)"
                   if est is None else f"their sideways motion determines it only to +-{est['interval'][1] - est['value']:.3g} "
                   f"({est['level']:.0%}; needs +-{kinematic_gain.DETERMINED_HALF_WIDTH:g})")
            raise ValueError(f"--lateral-gain auto: the recordings do not determine the lateral gain: {why}; give the "
                             "value, or the roller count n_rollers in the sidecar's geometry")
        value, source = est["value"], "measured (--lateral-gain auto)"
    elif choice is not None:
        value, source = float(choice), "--lateral-gain"
    else:
        value, source = lateral_gain_of(recs[0].geometry)
    if choice is not None:  # measured: known to its standard error (the estimators widen by it); given: exact
        given = {"lateral_gain": value, "lateral_gain_sd": est["stderr"] if choice == "auto" else None}

        def with_gain(r):
            geometry = {k: v for k, v in {**r.geometry, **given}.items() if v is not None}
            return r.replace(geometry=geometry)

        recs, heldout = [with_gain(r) for r in recs], [with_gain(r) for r in heldout]
    if model == "paper" and value != 1.0:
        raise ValueError(f"the lateral gain {value:.5g} ({source}) needs the rigid model: the paper's model has the ideal "
                         "wheel's kinematics (use --model rigid, or --lateral-gain 1)")
    return recs, heldout, {"value": value, "source": source, "estimate": est}


def check_conventions(paths, recs, *, model="rigid", spec=None, force=False) -> list[str]:
    """Look for a flipped wheel sign or a swapped wheel order in each recording before a fit.

    Args:
        paths, recs: the recordings' paths and the recordings.
        model: the model the fit uses.
        spec: least squares' filter (a :class:`~identification.differentiation.FilterSpec`).
        force: report what is found as warnings instead of refusing.

    Returns:
        The warnings (``path: finding``): notes, and with ``force`` the convention errors.

    Raises:
        ValueError: a convention error (without ``force``), one line naming the file, the wheel(s) and
            the field(s); :func:`mecjax.cli.main` makes it exit status 1.
    """
    from identification import conventions
    from identification.differentiation import FilterSpec

    out = []
    for path, rec in zip(paths, recs):
        found = conventions.check(rec, model=model, spec=spec or FilterSpec())
        if found.problems and not force:
            raise ValueError(f"{path}: {'; '.join(found.problems)}. Fix the wheel order or signs in the recording "
                             "(or in the map's wheels), or pass --force to fit anyway")
        out += [f"{path}: {w}" for w in (*found.problems, *found.notes)]
    return out


def input_files(paths) -> list[Path]:
    """The files a command reads for recordings ``paths``: each data file (or log) and its sidecar."""
    from mecjax import recording

    files = []
    for p in paths:
        files.append(Path(p))
        try:
            files.append(recording.sidecar_path(p))
        except ValueError:
            pass
    return files


def fit(recs, args, *, method: str | None = None, init=None, progress: bool = False):
    """Run one estimator, with the friction family and damping of ``args`` (both estimators fit them).

    Args:
        recs: the recordings.
        args: the parsed arguments (``model``, ``fix``, ``filter``, ``cutoff``,
            ``motion``, ``segments``, ``max_iter``, ``noise``, ``friction``, ``shared_friction``,
            ``low_speed``, ``low_speed_margin``).
        method: ``"ls"`` or ``"output-error"`` (default ``args.method``).
        init: output error's start (an :class:`~identification.result.Estimate`).
        progress: output error prints a line per iteration.
    """
    from identification import least_squares
    from identification.base_parameters import parse_fixed
    from identification.differentiation import FilterSpec

    method = method or args.method
    fixed = parse_fixed(args.fix)
    friction = getattr(args, "friction", "rolling")
    if method == "ls":
        from identification import low_speed

        spec = FilterSpec(args.filter, args.cutoff if args.cutoff is not None else 5.0)
        slow = getattr(args, "low_speed", None)
        margin = getattr(args, "low_speed_margin", None)
        return least_squares.fit_least_squares(recs, model=args.model, fixed=fixed, spec=spec, source=args.motion,
                                               friction=friction,
                                               shared_friction=getattr(args, "shared_friction", False),
                                               damping=getattr(args, "damping", "none"),
                                               com_offset=getattr(args, "com_offset", False),
                                               delay=parse_delay(getattr(args, "delay", "0")),
                                               low_speed=low_speed.DEFAULT_LOW_SPEED if slow is None else slow,
                                               low_speed_margin=low_speed.DEFAULT_MARGIN_S if margin is None else margin)
    from identification.output_error import fit_output_error

    # the input delay: estimated (--delay auto: output error's profile, started from the init's estimate, least
    # squares' of --method both), given (--delay SECONDS), or with an init the init's (the same number)
    delay = parse_delay(getattr(args, "delay", "0"))
    delay = "auto" if delay == "auto" else (None if init is not None else delay)
    return fit_output_error(recs, model=args.model, fixed=fixed, segments=args.segments, init=init, delay=delay,
                            max_iter=args.max_iter, progress=progress, friction=friction,
                            shared_friction=getattr(args, "shared_friction", False),
                            damping=getattr(args, "damping", "none"), weights=noise_weights(getattr(args, "noise", [])))


def parse_delay(text) -> float | str:
    """``--delay``: a number of seconds, or ``"auto"``; :class:`~mecjax.outputs.UsageError` otherwise."""
    if isinstance(text, (int, float)):
        return float(text)
    if str(text).strip().lower() == "auto":
        return "auto"
    try:
        value = float(text)
    except ValueError:
        raise UsageError(f"--delay {text}: expected a number of seconds (e.g. 0.02) or 'auto'") from None
    if not math.isfinite(value):
        raise UsageError(f"--delay {text}: expected a finite number of seconds (e.g. 0.02) or 'auto'")
    return value


def noise_weights(items):
    """``--noise`` -> :func:`~identification.output_error.fit_output_error`'s ``weights``
    (``None`` without it, ``"auto"`` for ``--noise auto``)."""
    from identification.output_error import NOISE_AUTO, parse_noise

    items = list(items or [])
    if not items:
        return None
    if NOISE_AUTO in items:
        if len(items) > 1:
            raise ValueError(f"--noise {NOISE_AUTO} takes no other values, got {' '.join(items)}")
        return NOISE_AUTO
    return parse_noise(items)


def physical_warnings(est) -> list[str]:
    """Warnings for reported values no robot can have (a negative mass, inertia or friction)."""
    out = []
    for name in ("m_pc", "I_pc", "I_k", "f", "m_p", "m_k", "I_pzp", "I_kzp"):
        pe = est.parameters.get(name)
        if pe is None or pe.fixed or not math.isfinite(pe.value):
            continue
        strict = name in ("m_pc", "I_pc", "m_p")
        if pe.value < 0 or (strict and pe.value == 0):
            out.append(f"{name} = {pe.value:.4g} is physically impossible (it must be {'>' if strict else '>='} 0): "
                       "the model does not explain these data (check the wheel order and signs, the units, "
                       "and the excitation)")
    return out


def fit_and_report(est, recs, paths, *, stages, staging, validate=(), validate_paths=(), figures=True,
                   spec=None, truth=None, horizons=(0.25, 0.5, 1.0)) -> dict:
    """Validate, then write the figures into ``staging``; returns the content of ``result.json``.

    Args:
        est: the :class:`~identification.result.Estimate`.
        recs, paths: the fitted recordings and their paths.
        stages: the run's :class:`~mecjax.cli.progress.Stages`.
        staging: the folder to draw the figures in (the outputs' staging folder).
        validate, validate_paths: held-out recordings and their paths.
        figures: draw the figures.
        spec: least squares' filter (validation differentiates with it).
        truth: the true parameters when the recordings know them.
        horizons: k-step-ahead prediction horizons [s] on the held-out recordings
            (:func:`identification.prediction.predict_estimate`).
    """
    from identification import prediction as _prediction
    from identification import report, validation

    # every path (residuals, k-step prediction, figures) simulates the fitted system of
    # identification.fitted: the robot with its fitted losses, the fitted motor, the delay
    prediction, series = [], []
    with stages.stage("predicting the fitted recordings"):
        for path, rec in zip(paths, recs):
            v = validation.validate(est, rec, spec=spec, return_series=figures)
            series.append(v.pop("series", None))
            prediction.append({"recording": str(path), **v})
    held, held_series = [], []
    if validate:
        with stages.stage(f"validating on {len(validate)} held-out recording(s)"):
            for path, rec in zip(validate_paths, validate):
                v = validation.validate(est, rec, spec=spec, return_series=figures)
                held_series.append(v.pop("series", None))
                v.update(report.jsonable(_prediction.predict_estimate(est, rec, horizons, spec=spec)))
                held.append({"file": str(path), "recording": str(path), **v})
    result = report.result_dict(est, validation=held or None, recordings=paths, prediction=prediction)
    warnings = list(result.get("warnings") or [])
    for w in physical_warnings(est):
        if w not in warnings:
            warnings.append(w)
    result["warnings"] = warnings
    if truth:
        result["truth"] = report.jsonable(truth)
    if figures:
        with stages.stage("drawing figures"):
            report.figures(est, staging, [s for s in series if s is not None],
                           validation_series=[s for s in held_series if s is not None],
                           labels=[Path(p).name for p in paths],
                           validation_labels=[Path(p).name for p in validate_paths])
    return result


def _pct(x) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{100 * x:.3g} %"


def findings(result: dict) -> list[str]:
    """The lines ``identify`` prints after the table: residuals per signal group, variance factor, validation.

    Args:
        result: the content of ``result.json``.
    """
    fit = result.get("fit") or {}
    lines = []
    gain = result.get("lateral_gain")
    if gain:
        line = f"lateral kinematic gain g_y = {gain['value']:.5f} ({gain['source']})"
        est = gain.get("estimate")
        if est and est.get("value") is not None and None not in est["interval"]:
            lo, hi = est["interval"]
            line += (f"; the wheel and platform motion show {est['value']:.5f} ({est['level']:.0%} interval {lo:.5f} "
                     f"to {hi:.5f}{'' if est['determined'] else ', not determined'})")
        lines.append(line)
    groups = fit.get("groups")
    if groups:
        parts = []
        for g, s in groups.items():
            part = f"{g} {_pct(s.get('relative_rms'))}"
            if s.get("lag1_autocorrelation") is not None:
                part += f" (lag-1 autocorrelation {s['lag1_autocorrelation']:.2f})"
            parts.append(part)
        lines.append("relative residual RMS: " + ", ".join(parts))
    elif fit.get("residual_relative") is not None:
        lines.append(f"relative residual RMS: torque {_pct(fit['residual_relative'])}")
    vf = fit.get("variance_factor", (result.get("identifiability") or {}).get("variance_factor"))
    if vf is not None:
        lines.append(f"variance factor {vf:.3g} (about 1 when the residuals match the assumed noise)")
    noise = fit.get("noise")
    if isinstance(noise, dict) and noise:
        lines.append("noise levels from: " + ", ".join(f"{g} {v.get('source')}" for g, v in noise.items()))
        lines += [f"  {g}: {v['note']}" for g, v in noise.items() if v.get("note")]
    for v in result.get("validation") or []:
        parts = []
        tq = v.get("torque") or {}
        if tq.get("relative") is not None:
            parts.append(f"torque {_pct(tq['relative'])}")
        for g, s in (v.get("motion") or {}).items():
            if isinstance(s, dict) and s.get("relative") is not None:
                parts.append(f"{g} {_pct(s['relative'])}")
        err = (v.get("motion") or {}).get("error")
        if err:
            parts.append(f"motion not simulated ({err})")
        lines.append(f"validation {Path(v['file']).name}: relative residual RMS " + (", ".join(parts) or "-"))
        lines += prediction_table(v)
    return lines


def _num(x) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{x:.3g}"


def prediction_table(entry: dict) -> list[str]:
    """The k-step-ahead prediction lines of one ``result.json`` ``validation`` entry (none without one).

    Args:
        entry: one item of ``result["validation"]`` (``file``, ``prediction``, ``baseline``,
            ``prediction_skipped``).
    """
    name = Path(entry["file"]).name
    if entry.get("prediction_skipped"):
        return [f"prediction {name}: not predicted ({entry['prediction_skipped']})"]
    pred, base = entry.get("prediction"), entry.get("baseline") or {}
    if not pred:
        return []
    lines = [f"prediction {name}: RMS error at the horizon, model (constant velocity)",
             f"  {'horizon':>9}  {'position [m]':>18}  {'heading [rad]':>18}  starts"]
    for key, s in pred.items():
        b = base.get(key) or {}
        pos = f"{_num(s.get('position_rms_m'))} ({_num(b.get('position_rms_m'))})"
        head = f"{_num(s.get('heading_rms_rad'))} ({_num(b.get('heading_rms_rad'))})"
        lines.append(f"  {key + ' s':>9}  {pos:>18}  {head:>18}  {s.get('n_starts', 0)}")
    return lines


def run(args) -> int:
    """Run ``mecjax identify`` with parsed arguments; returns the exit status (0 on success).

    Args:
        args: the parsed ``argparse.Namespace`` (``recordings``, ``map``,
            ``model``, ``method``, ``friction``, ``shared_friction``, ``fix``,
            ``validate`` (a list), ``horizons`` [s], ``out``, ``overwrite``, ``cutoff`` [Hz],
            ``filter``, ``motion``, ``delay`` (seconds or "auto"), ``low_speed`` [rad/s], ``low_speed_margin`` [s]
            (``None``: the defaults), ``segments``, ``max_iter``, ``noise``, ``no_figures``, ``force``,
            ``quiet`` and the geometry overrides ``geom_R, geom_r, geom_s_x,
            geom_s_y`` [m], ``geom_g`` [m/s^2]).

    Returns:
        0 on success (errors raise; :func:`mecjax.cli.main` turns them into
        exit status 1 for bad data, 2 for bad usage). With ``--method both``
        each estimator writes into ``DIR/ls`` and ``DIR/output-error`` and
        their comparison goes to ``DIR/comparison.json``.
    """
    from identification import report
    from identification.base_parameters import parse_fixed
    from identification.differentiation import FilterSpec

    from . import provenance

    started = provenance.utc_now()
    quiet = getattr(args, "quiet", False)
    methods = ("ls", "output-error") if args.method == "both" else (args.method,)
    per_method = 2 + bool(args.validate) + (not args.no_figures)
    stages = Stages("identify", 2 + len(methods) * per_method + (args.method == "both"), quiet=quiet)
    parse_fixed(args.fix)  # bad --fix: fail before any work
    if getattr(args, "com_offset", False):
        if args.method != "ls":
            raise UsageError("--com-offset: output error does not fit the centre-of-mass offset yet; use --method ls")
        if args.model != "rigid":
            raise UsageError("--com-offset needs --model rigid: the paper's model has the centre of mass at S")
    gain_choice = parse_lateral_gain(getattr(args, "lateral_gain", None))
    if getattr(args, "noise", None):
        if args.method == "ls":
            raise UsageError("--noise sets output error's noise levels; least squares does not use them "
                             "(use --method output-error or both)")
        try:
            noise_weights(args.noise)
        except ValueError as exc:
            raise UsageError(str(exc)) from None
    out = Path(args.out)
    figures = [] if args.no_figures else figure_names(len(args.recordings), len(args.validate))
    prefix = {m: (f"{m}/" if len(methods) > 1 else "") for m in methods}
    names = [prefix[m] + n for m in methods for n in ["result.json", *figures]]
    names += ["comparison.json"] if len(methods) > 1 else []
    targets = _outputs.in_folder(out, names)
    inputs = input_files([*args.recordings, *args.validate]) + ([Path(args.map)] if args.map else [])
    results, estimates = {}, {}
    with stages, _outputs.Outputs(targets, overwrite=args.overwrite, inputs=inputs) as outs:
        overrides = {k: getattr(args, f"geom_{k}") for k in ("R", "r", "s_x", "s_y", "g") if getattr(args, f"geom_{k}") is not None}
        with stages.stage("loading recordings"):
            recs = _load(args.recordings, overrides, args.map)
            heldout = _load(args.validate, overrides, args.map) if args.validate else []
        spec = FilterSpec(args.filter, args.cutoff if args.cutoff is not None else 5.0)
        with stages.stage("checking wheel conventions"):
            convention_warnings = check_conventions([*args.recordings, *args.validate], [*recs, *heldout],
                                                    model=args.model, spec=spec, force=args.force)
            recs, heldout, gain_info = lateral_gain_setup(recs, heldout, gain_choice, spec, args.model)
        truth = report.truth_of((recs[0].meta or {}).get("truth"))
        for m in methods:
            label = "least squares" if m == "ls" else "output error"
            with stages.stage(f"fitting ({label}, {args.model} model)"):
                estimates[m] = fit(recs, args, method=m, init=estimates.get("ls"))
            target = out / (prefix[m] + "result.json")
            results[m] = fit_and_report(estimates[m], recs, args.recordings, stages=stages,
                                        staging=outs.path(target).parent, validate=heldout,
                                        validate_paths=args.validate, figures=not args.no_figures,
                                        spec=spec, truth=truth,
                                        horizons=getattr(args, "horizons", (0.25, 0.5, 1.0)))
            results[m]["warnings"] = [*convention_warnings, *results[m]["warnings"]]
            results[m]["lateral_gain"] = report.jsonable(gain_info)
        comparison = None
        if len(methods) > 1:
            from identification import adequacy

            with stages.stage("comparing least squares and output error"):
                comparison = {"warnings": adequacy.compare(estimates["ls"], estimates["output-error"],
                                                           held_out=heldout or None),
                              "parameters": {name: {m: results[m]["parameters"][name] for m in methods}
                                             for name in ("m_pc", "I_pc", "I_k", "f")}}
        with stages.stage("writing result.json"):
            record = provenance.record(argv=getattr(args, "argv", None), inputs=[p for p in inputs if p.exists()],
                                       started=started, stages=stages.times, wall_s=stages.elapsed())
            for m in methods:
                results[m]["provenance"] = record
                text = json.dumps(results[m], indent=2, allow_nan=False) + "\n"
                outs.path(out / (prefix[m] + "result.json")).write_text(text)
            if comparison is not None:
                comparison["provenance"] = record
                outs.path(out / "comparison.json").write_text(json.dumps(report.jsonable(comparison), indent=2,
                                                                         allow_nan=False) + "\n")
    for m in methods:
        if len(methods) > 1:
            print(f"== {'least squares' if m == 'ls' else 'output error (started from least squares)'}")
        print(report.table(estimates[m], truth=truth, show_warnings=False))
        for line in findings(results[m]):
            print(line)
        for w in results[m]["warnings"]:
            warn(args, w)
    if comparison is not None:
        print("== least squares against output error")
        if comparison["warnings"]:
            print(f"{len(comparison['warnings'])} model-error signal(s), on stderr and in comparison.json")
            for w in comparison["warnings"]:
                warn(args, w)
        else:
            print("they agree within their combined 95 % intervals, and output error predicts the held-out "
                  "recordings no worse than its start" if heldout else
                  "they agree within their combined 95 % intervals")
    times = ", ".join(f"{k} {v:.1f}" for k, v in stages.times.items())
    print(f"run time {stages.elapsed():.1f} s ({times})")
    print("wrote " + ", ".join(str(p) for p in outs.written))
    return 0
