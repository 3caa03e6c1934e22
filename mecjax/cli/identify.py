"""``mecjax identify``: estimate masses, inertias and rolling friction from recordings.

Examples::

    mecjax identify run.npz --out fit/
    mecjax identify run1.npz run2.csv --model rigid --method ls --fix m_pc=3.6 --out fit/
    mecjax identify run.npz --method output-error --validate heldout.npz --out fit/ --overwrite

Prints the parameter table and writes ``DIR/result.json`` (keys ``model``,
``method``, ``parameters``, ``base_parameters``, ``fit``, ``validation`` when
asked, ``identifiability``) and the figures. Everything is written into a
temporary folder beside ``DIR`` and moved into place at the end: a failure
(a bad recording, a failed fit) leaves no partial output.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
from pathlib import Path

METHODS = ("ls", "output-error")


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
    p.add_argument("recordings", nargs="+", metavar="RECORDING", help="recording files of one robot")
    p.add_argument("--model", choices=("rigid", "paper"), default="rigid", help="model to fit (default: rigid)")
    p.add_argument("--method", choices=METHODS, default="ls",
                   help="ls: inverse-dynamics least squares; output-error: simulation-error fit (default: ls)")
    p.add_argument("--fix", action="append", default=[], metavar="NAME=VALUE",
                   help="a known value (SI), e.g. --fix m_pc=3.6 --fix I_k=5e-4; repeatable")
    p.add_argument("--validate", metavar="HELDOUT", default=None, help="a held-out recording to predict")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (result.json and figures)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing, non-empty DIR")
    p.add_argument("--cutoff", type=float, default=None, metavar="HZ",
                   help="zero-phase low-pass cut-off for least squares [Hz] (default: 5)")
    p.add_argument("--filter", choices=("butterworth", "savgol", "none"), default="butterworth",
                   help="zero-phase filter for least squares (default: butterworth)")
    p.add_argument("--motion", choices=("auto", "phi", "phi_dot", "pose"), default="auto",
                   help="motion group least squares differentiates (default: phi, else phi_dot, else pose)")
    p.add_argument("--segments", type=int, default=None, metavar="N",
                   help="output error: multiple-shooting segments per recording (default: one per second; 1: single shooting)")
    p.add_argument("--max-iter", type=int, default=100, help="output error: iteration limit (default: 100)")
    p.add_argument("--no-figures", action="store_true", help="write result.json only")
    for key, unit in (("R", "m"), ("r", "m"), ("s_x", "m"), ("s_y", "m"), ("g", "m/s^2")):
        p.add_argument(f"--{key.replace('_', '-')}", dest=f"geom_{key}", type=float, default=None,
                       metavar="VALUE", help=f"override the sidecar's {key} [{unit}]")
    p.set_defaults(func=run)
    return p


def _check_out(out: Path, overwrite: bool) -> None:
    if out.exists():
        if not out.is_dir():
            raise FileExistsError(f"--out {str(out)!r} exists and is not a folder")
        if any(out.iterdir()) and not overwrite:
            raise FileExistsError(f"--out {str(out)!r} exists and is not empty; pass --overwrite to replace it")
    parent = out.absolute().parent
    if not parent.exists():
        raise FileNotFoundError(f"the folder {str(parent)!r} for --out does not exist")


def _load(paths, overrides):
    from mecjax import recording

    recs = []
    for path in paths:
        try:
            rec = recording.load(path)
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}") from None
        if overrides:
            rec = rec.replace(geometry={**rec.geometry, **overrides})
        missing = [k for k in ("R", "r", "s_x", "s_y") if k not in rec.geometry]
        if missing:
            raise ValueError(f"{path}: the geometry lacks {', '.join(missing)} (add it to the sidecar or pass the flags)")
        if not rec.is_uniform():
            raise ValueError(f"{path}: the samples are not uniformly spaced in t; resample the recording first")
        recs.append(rec)
    return recs


def fit(recs, args):
    """Run the chosen estimator (shared with ``mecjax demo``)."""
    from identification import least_squares
    from identification.base_parameters import parse_fixed
    from identification.differentiation import FilterSpec

    fixed = parse_fixed(args.fix)
    if args.method == "ls":
        spec = FilterSpec(args.filter, args.cutoff if args.cutoff is not None else 5.0)
        return least_squares.fit_least_squares(recs, model=args.model, fixed=fixed, spec=spec, source=args.motion)
    try:
        from identification.output_error import fit_output_error
    except ImportError as exc:  # pragma: no cover - the module ships with the package
        raise ValueError(f"--method output-error is not available: {exc}") from None
    return fit_output_error(recs, model=args.model, fixed=fixed, segments=args.segments,
                            max_iter=args.max_iter, progress=sys.stderr.isatty())


def write_outputs(est, recs, paths, out: Path, *, heldout=None, heldout_path=None, figures=True,
                  overwrite=False, spec=None, truth=None) -> dict:
    """Validate, then write result.json and the figures into a temp folder moved to ``out``."""
    from identification import report, validation

    prediction, series = [], []
    for path, rec in zip(paths, recs):
        v = validation.validate(est, rec, spec=spec, return_series=figures)
        series.append(v.pop("series", None))
        prediction.append({"recording": str(path), **v})
    val = None
    val_series = None
    if heldout is not None:
        val = validation.validate(est, heldout, spec=spec, return_series=figures)
        val_series = val.pop("series", None)
        val = {"recording": str(heldout_path), **val}
    result = report.result_dict(est, validation=val, recordings=paths, prediction=prediction)
    if truth:
        result["truth"] = report.jsonable(truth)
    out = Path(out)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.absolute().parent))
    try:
        (tmp / "result.json").write_text(json.dumps(result, indent=2, allow_nan=False) + "\n")
        if figures:
            report.figures(est, tmp, [s for s in series if s is not None], validation_series=val_series)
        if out.exists():
            if any(out.iterdir()) and not overwrite:
                raise FileExistsError(f"--out {str(out)!r} appeared while fitting; not replacing it")
            shutil.rmtree(out)
        tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return result


def run(args) -> int:
    """Run ``mecjax identify`` with parsed arguments; returns the exit status (0 on success).

    Args:
        args: the parsed ``argparse.Namespace`` (``recordings``, ``model``,
            ``method``, ``fix``, ``validate``, ``out``, ``overwrite``,
            ``cutoff`` [Hz], ``filter``, ``motion``, ``segments``,
            ``max_iter``, ``no_figures`` and the geometry overrides
            ``geom_R, geom_r, geom_s_x, geom_s_y`` [m], ``geom_g`` [m/s^2]).

    Returns:
        0 on success (a bad recording or option raises ``ValueError``,
        an existing ``--out`` ``FileExistsError``; :func:`mecjax.cli.main`
        turns them into exit status 1).
    """
    from identification import report
    from identification.base_parameters import parse_fixed
    from identification.differentiation import FilterSpec

    out = Path(args.out)
    _check_out(out, args.overwrite)
    parse_fixed(args.fix)  # bad --fix: fail before any work
    overrides = {k: getattr(args, f"geom_{k}") for k in ("R", "r", "s_x", "s_y", "g") if getattr(args, f"geom_{k}") is not None}
    recs = _load(args.recordings, overrides)
    heldout = _load([args.validate], overrides)[0] if args.validate else None
    est = fit(recs, args)
    spec = FilterSpec(args.filter, args.cutoff if args.cutoff is not None else 5.0)
    truth = report.truth_of((recs[0].meta or {}).get("truth"))
    write_outputs(est, recs, args.recordings, out, heldout=heldout, heldout_path=args.validate,
                  figures=not args.no_figures, overwrite=args.overwrite, spec=spec)
    print(report.table(est, truth=truth))
    print(f"wrote {out / 'result.json'}")
    return 0
