"""Issue 13's acceptance study: identify a simulated competition robot from the logs it really has.

Two variants, each over N seeds (default 20):

* ``voltage-40Hz``: the 13 kg competition chassis (``RobotParams.competition``,
  goBILDA 5203 312 rpm motors) driven by duty cycles at a 12 V supply, logged
  at 40 Hz with +-20 % timing jitter (1 ms timestamps on a 1 kHz integration),
  2 % stale rows, odometry pose and twist only (no encoders), a 20 ms input
  delay, and gearbox friction where ``mecjax simulate`` offers it (Coulomb
  0.06 N m, about the motor's no-load friction torque at the wheel, and viscous
  0.004 N m s/rad per wheel, fitted with ``--friction coulomb-viscous``);
* ``current-1kHz``: the same robot driven by motor currents logged at 1 kHz
  (no jitter: an industrial base's fixed-rate log), the same stale rows,
  odometry and delay.

For each seed it writes a fit log and a held-out log with ``mecjax simulate``
(the default excitation, 30 s; held out: 20 s of the same excitation family,
another noise seed), and fits the fit log with ``mecjax identify``, the total
mass fixed as weighed (``--fix m_pc=13``), with what ``identify`` offers:
``--delay auto`` and ``--validate HELDOUT --horizons 1`` are passed when its
parser has them. What ``identify`` refuses is reported as not yet supported,
with its one-line error, instead of failing the study.

Reported per variant: for each identified (identifiable, not fixed)
parameter whose truth is known, the share of seeds within 3 % and the
coverage of its 95 % interval (acceptance: every one within 3 % and covered
in at least 90 % of the seeds); the delay within 2 ms and its coverage; and
the k-step prediction at 1 s of the held-out log against what the true
parameters achieve (acceptance: within 10 %), the true parameters' figure
computed with ``identification.prediction.predict`` where it exists.

Usage::

    python experiments/real_robot_study.py --quick                 # 2 seeds, 10 s logs
    python experiments/real_robot_study.py                          # 20 seeds, writes the docs table
    python experiments/real_robot_study.py --seeds 5 --variants voltage-40Hz --method ls

Writes the table between its own markers in ``docs/identification_study.md``
(``--doc``; ``--no-doc`` to print only) and every seed's numbers to
``--json`` (default ``docs/real_robot_study.json``); refuses to overwrite
the JSON without ``--overwrite``.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
BEGIN = "<!-- begin: written by experiments/real_robot_study.py -->"
END = "<!-- end: written by experiments/real_robot_study.py -->"
WEIGHED_MASS = "m_pc"  # the total mass [kg], fixed as weighed
PARAM_TOL = 0.03  # acceptance: every identifiable parameter within 3 %
DELAY_TOL = 0.002  # [s] acceptance: delay within 2 ms
COVERAGE = 0.90  # acceptance: 95 % intervals cover the truth in at least 90 % of the seeds
PREDICTION_TOL = 0.10  # acceptance: 1 s prediction within 10 % of the true parameters'
HORIZON = 1.0  # [s]

# mecjax simulate options of each variant (the friction options are added where simulate has them).
NOISE = ["--pose-noise", "0.002,0.002,0.004", "--twist-noise", "0.01,0.01,0.02"]
VARIANTS = {
    "voltage-40Hz": ["--input", "duty", "--voltage", "12", "--rate", "40", "--integration-rate", "1000",
                     "--jitter", "0.2", "--stale", "0.02", "--delay", "0.02", "--record", "pose,twist", *NOISE],
    "current-1kHz": ["--input", "current", "--rate", "1000", "--integration-rate", "1000", "--stale", "0.02",
                     "--delay", "0.02", "--record", "pose,twist", "--current-noise", "0.05", *NOISE],
}
TRUE_DELAY = 0.02  # [s]
# Gearbox friction, per wheel: (simulate option, value), used where `mecjax simulate` has the option.
FRICTION_OPTIONS = (("--gearbox-coulomb", "0.06"), ("--gearbox-viscous", "0.004"))


# ----------------------------------------------------------------------------------------------------------
# What the command line offers


def options_of(command: str) -> set[str]:
    """The option strings (``--delay``, ...) of ``mecjax COMMAND``, from its argparse parser."""
    from mecjax.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    return {s for action in sub.choices[command]._actions for s in action.option_strings}


def capabilities() -> dict:
    """Which of the study's features the installed ``mecjax`` offers (name -> bool)."""
    sim, ident = options_of("simulate"), options_of("identify")
    try:
        from identification import prediction  # noqa: F401

        has_predict = hasattr(prediction, "predict")
    except ImportError:
        has_predict = False
    return {
        "gearbox friction (simulate)": all(flag in sim for flag, _ in FRICTION_OPTIONS),
        "delay estimate (identify --delay auto)": "--delay" in ident,
        "k-step prediction (identify --horizons)": "--horizons" in ident,
        "prediction with the true parameters (identification.prediction.predict)": has_predict,
    }


def call(argv: list[str]) -> tuple[int, str]:
    """``mecjax ARGV`` in this process (compilations are reused across seeds); (status, last stderr line)."""
    from mecjax.cli import main

    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        rc = main([str(a) for a in argv] + ["--quiet"])
    lines = [line for line in err.getvalue().splitlines() if line.strip()]
    return rc, (lines[-1] if lines else "")


# ----------------------------------------------------------------------------------------------------------
# One seed


def truth_values(sidecar: dict) -> dict:
    """Every parameter value a fit could report, from a simulated log's sidecar: the RobotParams fields,
    their combinations (``m_pc``, ``I_pc``, ...) and the motor constants (name -> float)."""
    import mecjax

    truth = dict(sidecar["meta"]["truth"])
    params = mecjax.RobotParams(**truth)
    for name in ("m_pc", "I_pc", "rho", "L"):
        truth[name] = float(getattr(params, name))
    for key, value in (sidecar.get("motor") or {}).items():
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            truth[key] = float(value)
    losses = sidecar["meta"].get("losses")
    if losses:
        # With Coulomb friction least squares replaces the rolling law N f sgn(phi_dot) by per-wheel
        # tau_c,i sgn(phi_dot_i), which then holds both (the same function of the wheel speed), and reports
        # f as the equivalent rolling coefficient mean(tau_c) / N.
        n_f = float(params.N) * truth["f"]
        tau_c, b = np.asarray(losses["tau_c"], float) + n_f, np.asarray(losses["b"], float)
        truth.update({f"tau_c_{i + 1}": float(v) for i, v in enumerate(tau_c)})
        truth.update({f"b_{i + 1}": float(v) for i, v in enumerate(b)})
        truth.update(tau_c=float(tau_c.mean()), b=float(b.mean()), f=float(tau_c.mean() / float(params.N)))
        truth.update({name: float(v) for name, v in zip(("d_x", "d_y", "d_beta"), losses["d"])})
    return truth


def score_parameters(result: dict, truth: dict) -> dict:
    """name -> {value, truth, rel_error, covered} for every identified parameter whose truth is known,
    and the names without a known truth under ``"_no_truth"``."""
    out, no_truth = {}, []
    for name, p in result.get("parameters", {}).items():
        if name == "delay" or p.get("fixed") or not p.get("identifiable") or p.get("value") is None:
            continue  # the delay is scored by score_delay (in seconds, not relative)
        if name not in truth:
            no_truth.append(name)
            continue
        lo, hi = p.get("ci95") or (None, None)
        t = truth[name]
        out[name] = {
            "value": p["value"], "truth": t,
            "rel_error": (p["value"] - t) / t if t else math.nan,
            "covered": None if lo is None or hi is None else bool(lo <= t <= hi),
            "stderr": p.get("stderr"), "ci95": None if lo is None or hi is None else [lo, hi],
        }
    if no_truth:
        out["_no_truth"] = no_truth
    return out


def score_delay(result: dict) -> dict | None:
    """The delay estimate (``result["delay"]``, a number or an object with ``value`` and ``ci95``) scored."""
    d = result.get("delay")
    if d is None:
        return None
    value = d.get("value") if isinstance(d, dict) else d
    ci = d.get("ci95") if isinstance(d, dict) else None
    if value is None:
        return None
    stderr = d.get("stderr") if isinstance(d, dict) else None
    return {"value": float(value), "error": float(value) - TRUE_DELAY,
            "covered": None if not ci or None in ci else bool(ci[0] <= TRUE_DELAY <= ci[1]),
            "ci95": None if not ci or None in ci else [float(ci[0]), float(ci[1])],
            "stderr": None if stderr is None else float(stderr)}


def true_prediction(held: Path, truth_sidecar: dict) -> float | None:
    """Position RMS [m] at 1 s of the held-out log predicted with the true parameters and delay."""
    try:
        from identification.prediction import horizon_key, predict
    except ImportError:
        return None
    import mecjax
    from mecjax.recording import load

    params = mecjax.RobotParams(**truth_sidecar["meta"]["truth"])
    losses = truth_sidecar["meta"].get("losses")
    if losses:  # the true gearbox friction and damping belong to the true robot
        from mecjax.losses import Losses

        params = params.replace(losses=Losses(**{k: np.asarray(v, float) for k, v in losses.items()}))
    out = predict(params, load(held), (HORIZON,), model=truth_sidecar["meta"].get("model", "rigid"),
                  delay=TRUE_DELAY)
    return float(out["prediction"][horizon_key(HORIZON)]["position_rms_m"])


def fitted_prediction(result: dict) -> float | None:
    """Position RMS [m] at 1 s of the first ``--validate`` file in ``result.json``, if it has one."""
    validation = result.get("validation")
    if not isinstance(validation, list) or not validation:
        return None
    pred = validation[0].get("prediction") or {}
    entry = pred.get(f"{HORIZON:.1f}") or pred.get(str(HORIZON)) or pred.get(f"{HORIZON:g}")
    return None if entry is None else float(entry["position_rms_m"])


def simulate_args(variant: str, out: Path, seed: int, duration: float, caps: dict) -> list[str]:
    """The ``mecjax simulate`` command line of one log."""
    args = ["simulate", "--out", out, "--preset", "competition", "--duration", f"{duration:g}", "--seed", seed,
            "--overwrite", *VARIANTS[variant]]
    if caps["gearbox friction (simulate)"]:
        for flag, value in FRICTION_OPTIONS:
            args += [flag, value]
    return args


def identify_args(fit: Path, held: Path, out: Path, mass: float, method: str, caps: dict) -> list[str]:
    """The ``mecjax identify`` command line of one fit, with the options ``identify`` has."""
    args = ["identify", fit, "--out", out, "--fix", f"{WEIGHED_MASS}={mass!r}", "--method", method,
            "--no-figures", "--overwrite"]
    if caps["delay estimate (identify --delay auto)"]:
        args += ["--delay", "auto"]
    if caps["k-step prediction (identify --horizons)"]:
        args += ["--validate", held, "--horizons", f"{HORIZON:g}"]
    if caps["gearbox friction (simulate)"]:
        args += ["--friction", "coulomb-viscous"]
    return args


def run_seed(variant: str, seed: int, work: Path, *, duration: float, held_duration: float, method: str,
             caps: dict) -> dict:
    """Simulate, fit and score one seed of one variant."""
    fit, held, out = work / f"{variant}-{seed}-fit.npz", work / f"{variant}-{seed}-held.npz", work / f"{variant}-{seed}"
    for path, s, d in ((fit, 2 * seed, duration), (held, 2 * seed + 1, held_duration)):
        rc, err = call(simulate_args(variant, path, s, d, caps))
        if rc:
            return {"seed": seed, "status": "simulate failed", "reason": err.replace(str(work) + "/", "")}
    sidecar = json.loads(fit.with_suffix(".json").read_text())
    truth = truth_values(sidecar)
    t0 = time.perf_counter()
    rc, err = call(identify_args(fit, held, out, truth[WEIGHED_MASS], method, caps))
    row = {"seed": seed, "fit_s": time.perf_counter() - t0}
    if rc:
        return dict(row, status="not supported", reason=err.replace(str(work) + "/", ""))
    # --method both writes DIR/ls/result.json and DIR/output-error/result.json: the row scores output error's
    # (started from least squares, with its delay), and least squares' goes under row["ls"]
    methods = ("ls", "output-error") if method == "both" else (method,)
    true_m = None
    for m in methods:
        result = json.loads((out / (f"{m}/" if method == "both" else "") / "result.json").read_text())
        scored = {"status": "ok", "parameters": score_parameters(result, truth), "delay": score_delay(result)}
        # the delay as result.json reports it (its profile, variance kind) and the fit's variance factor, for
        # diagnosing the delay's interval from the JSON
        scored["delay_report"] = result.get("delay")
        scored["variance_factor"] = (result.get("fit") or {}).get("variance_factor")
        stages = (result.get("provenance") or {}).get("stages_s") or {}
        label = "least squares" if m == "ls" else "output error"
        scored["fit_s"] = sum(v for k, v in stages.items() if k.startswith(f"fitting ({label}"))
        fitted = fitted_prediction(result)
        if fitted is not None:
            scored["prediction_fitted_m"] = fitted
            try:
                true_m = true_m if true_m is not None else true_prediction(held, sidecar)
                scored["prediction_true_m"] = true_m
            except Exception as exc:  # noqa: BLE001 - reported, the study goes on
                scored["prediction_true_error"] = " ".join(str(exc).split())[:200]
        if m == "ls" and method == "both":
            row["ls"] = dict(seed=seed, **scored)
        else:
            row.update(scored)
    return row


# ----------------------------------------------------------------------------------------------------------
# Summary


def summarise(rows: list[dict]) -> dict:
    """Acceptance figures of one variant's seeds."""
    ok = [r for r in rows if r["status"] == "ok"]
    out = {"seeds": len(rows), "fitted": len(ok), "reasons": sorted({r["reason"] for r in rows if r["status"] != "ok"})}
    names = sorted({n for r in ok for n in r["parameters"] if not n.startswith("_")})
    out["no_truth"] = sorted({n for r in ok for n in r["parameters"].get("_no_truth", [])})
    params = {}
    for name in names:
        scored = [r["parameters"][name] for r in ok if name in r["parameters"]]
        err = np.array([s["rel_error"] for s in scored])
        cov = [s["covered"] for s in scored if s["covered"] is not None]
        params[name] = {"n": len(scored), "within": float(np.mean(np.abs(err) <= PARAM_TOL)),
                        "coverage": float(np.mean(cov)) if cov else None,
                        "worst": float(np.max(np.abs(err))), "mean": float(np.mean(err))}
    out["parameters"] = params
    times = [r["fit_s"] for r in ok if r.get("fit_s")]
    if times:
        out["fit_s"] = {"mean": float(np.mean(times)), "max": float(np.max(times))}
    delays = [r["delay"] for r in ok if r.get("delay")]
    if delays:
        err = np.array([d["error"] for d in delays])
        cov = [d["covered"] for d in delays if d["covered"] is not None]
        out["delay"] = {"n": len(delays), "within": float(np.mean(np.abs(err) <= DELAY_TOL)),
                        "coverage": float(np.mean(cov)) if cov else None, "worst": float(np.max(np.abs(err)))}
    preds = [(r["prediction_fitted_m"], r["prediction_true_m"]) for r in ok
             if r.get("prediction_fitted_m") is not None and r.get("prediction_true_m") is not None]
    if preds:
        ratio = np.array([f / t for f, t in preds])
        out["prediction"] = {"n": len(preds), "within": float(np.mean(ratio <= 1 + PREDICTION_TOL)),
                             "worst_ratio": float(ratio.max()),
                             "fitted_m": float(np.mean([f for f, _ in preds])), "true_m": float(np.mean([t for _, t in preds]))}
    return out


def _pct(x) -> str:
    return "n/a" if x is None else f"{100 * x:.0f} %"


def table(summaries: dict, caps: dict, settings: dict) -> str:
    """The Markdown section written into the docs."""
    lines = [
        "## Issue 13's acceptance study: a simulated competition robot from its real logs",
        "",
        f"Written by `experiments/real_robot_study.py` ({settings['seeds']} seeds, {settings['duration']:g} s fit logs, "
        f"{settings['held_duration']:g} s held-out logs, `mecjax identify --method {settings['method']}` with "
        f"`--fix {WEIGHED_MASS}` at the weighed 13 kg; commit {settings.get('commit', 'unknown')}). Acceptance: every identifiable parameter within "
        f"{100 * PARAM_TOL:g} %, the delay within {1000 * DELAY_TOL:g} ms, 95 % intervals covering the truth in at "
        f"least {100 * COVERAGE:g} % of the seeds, and the 1 s prediction within {100 * PREDICTION_TOL:g} % of the "
        "true parameters'.",
        "",
        "What the installed mecjax offers for it:",
        "",
    ]
    lines += [f"- {name}: {'yes' if have else '**not yet**'}" for name, have in caps.items()]
    for variant, s in summaries.items():
        friction = [x for pair in FRICTION_OPTIONS for x in pair] if caps.get("gearbox friction (simulate)") else []
        base = s.get("variant", variant)
        lines += ["", f"### {variant}", "", f"`mecjax simulate ... {' '.join(VARIANTS[base] + friction)}`", ""]
        if not s["fitted"]:
            lines.append("Not yet supported: `mecjax identify` refused the fit" + (" (the first seed; the others "
                         "were not tried)" if s["seeds"] == 1 else "") + ":")
            lines += [""] + [f"    {reason}" for reason in s["reasons"]]
            continue
        if s["reasons"]:
            lines += [f"{s['seeds'] - s['fitted']} of {s['seeds']} fits failed: " + "; ".join(f"`{r}`" for r in s["reasons"]), ""]
        lines += ["| parameter | seeds | within 3 % | 95 % coverage | mean error | worst error | accepted |",
                  "|---|---|---|---|---|---|---|"]
        for name, p in s["parameters"].items():
            accepted = p["within"] == 1.0 and p["coverage"] is not None and p["coverage"] >= COVERAGE
            lines.append(f"| `{name}` | {p['n']} | {_pct(p['within'])} | {_pct(p['coverage'])} | "
                         f"{100 * p['mean']:+.2f} % | {100 * p['worst']:.2f} % | {'yes' if accepted else 'no'} |")
        d = s.get("delay")
        if d:
            accepted = d["within"] == 1.0 and d["coverage"] is not None and d["coverage"] >= COVERAGE
            lines.append(f"| delay | {d['n']} | {_pct(d['within'])} (2 ms) | {_pct(d['coverage'])} | | "
                         f"{1000 * d['worst']:.2f} ms | {'yes' if accepted else 'no'} |")
        else:
            lines.append("| delay | | | | | | not estimated |")
        pr = s.get("prediction")
        lines.append("")
        if pr:
            lines.append(f"1 s prediction of the held-out logs: fitted {pr['fitted_m']:.4f} m against the true "
                         f"parameters' {pr['true_m']:.4f} m (mean position RMS); within 10 % in {_pct(pr['within'])} "
                         f"of {pr['n']} seeds (worst ratio {pr['worst_ratio']:.3f}).")
        else:
            lines.append("1 s prediction: not reported (needs `identify --horizons` and "
                         "`identification.prediction.predict`).")
        if s.get("fit_s"):
            lines.append(f"Fit time (the estimator's stage of `mecjax identify`, compilation included): mean "
                         f"{s['fit_s']['mean']:.1f} s, at most {s['fit_s']['max']:.1f} s.")
        if s["no_truth"]:
            lines.append(f"Identified without a known truth (not scored): {', '.join(s['no_truth'])}.")
    return "\n".join(lines) + "\n"


def within_markers(page: str, text: str) -> str:
    """``page`` with the part between :data:`BEGIN` and :data:`END` replaced by ``text`` (appended, with
    the markers, to a page that lacks them; the rest of the page unchanged)."""
    block = f"{BEGIN}\n{text.rstrip()}\n{END}\n"
    if BEGIN in page and END in page and page.index(BEGIN) < page.index(END):
        head, rest = page.split(BEGIN, 1)
        return head + block + rest.split(END, 1)[1].lstrip("\n")
    return page.rstrip("\n") + "\n\n" + block


def _commit() -> str:
    """The checkout's commit (short), for the table's header; ``"unknown"`` outside git."""
    import subprocess

    try:
        out = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True,
                             text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return out.stdout.strip() or "unknown"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--quick", action="store_true", help="2 seeds of 10 s logs (held out: 6 s)")
    parser.add_argument("--duration", type=float, default=30.0, help="fit log length [s] (default 30)")
    parser.add_argument("--held-duration", type=float, default=20.0, help="held-out log length [s] (default 20)")
    parser.add_argument("--variants", nargs="+", choices=tuple(VARIANTS), default=list(VARIANTS))
    parser.add_argument("--method", choices=("ls", "output-error", "both"), default="ls")
    parser.add_argument("--doc", type=Path, default=ROOT / "docs" / "identification_study.md")
    parser.add_argument("--no-doc", action="store_true", help="print the table, write no docs")
    parser.add_argument("--json", type=Path, default=ROOT / "docs" / "real_robot_study.json")
    parser.add_argument("--overwrite", action="store_true")
    args = parser.parse_args(argv)
    if args.quick:
        args.seeds, args.duration, args.held_duration = min(args.seeds, 2), 10.0, 6.0
    if args.seeds < 1:
        parser.error("--seeds must be at least 1")
    if not args.no_doc and args.json.exists() and not args.overwrite:
        parser.error(f"{args.json} exists; pass --overwrite")
    caps = capabilities()
    settings = {"seeds": args.seeds, "duration": args.duration, "held_duration": args.held_duration,
                "method": args.method, "commit": _commit()}
    rows = {}
    with tempfile.TemporaryDirectory(prefix="real_robot_study-") as tmp:
        for variant in args.variants:
            rows[variant] = []
            for seed in range(args.seeds):
                t0 = time.perf_counter()
                row = run_seed(variant, seed, Path(tmp), duration=args.duration, held_duration=args.held_duration,
                               method=args.method, caps=caps)
                rows[variant].append(row)
                print(f"{variant} seed {seed}: {row['status']} ({time.perf_counter() - t0:.1f} s)"
                      + (f": {row['reason']}" if row.get("reason") else ""), file=sys.stderr)
                if row["status"] != "ok" and seed == 0 and row["status"] == "not supported":
                    break  # identify refuses this kind of log: the same for every seed
    summaries = {v: summarise(r) for v, r in rows.items()}
    if args.method == "both":  # least squares' own scores, beside output error's
        for v, r in rows.items():
            summaries[f"{v} (least squares)"] = dict(summarise([x.get("ls", x) for x in r]), variant=v)
    text = table(summaries, caps, settings)
    print(text)
    if not args.no_doc:
        args.doc.write_text(within_markers(args.doc.read_text() if args.doc.exists() else "", text))
        args.json.write_text(json.dumps({"settings": settings, "capabilities": caps, "rows": rows,
                                         "summaries": summaries}, indent=1, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
