"""Monte Carlo study of the identification estimators.

For each model (rigid, paper), noise level (torque noise sd as a fraction of
the RMS torque, with 4096-count encoders) and recording length, simulate the
paper's robot driven by the bundled Fourier excitation (its inverse-dynamics
torques sampled at the log rate and held over each sample, plus a small
counter-spinning component along ``n = [1, 1, -1, -1]`` that only the paper's
model feels), record the encoder angles, add the sensor noise for each seed,
and identify with least squares (``ls``) and output error (``oe``). Reports:

* relative error of each base parameter (mean, RMS, share within 2 %),
* coverage of the 95 % intervals,
* the ratio of the observed RMS error to the estimator's Cramer-Rao bound
  (for ``ls`` at the given torque noise; for ``oe`` at the given encoder
  noise, see the discussion in ``docs/identification_study.md``),
* the joint acceptance rate: every base parameter within 2 % *and* inside
  its 95 % interval.

Usage::

    python experiments/identification_study.py --quick            # minutes
    python experiments/identification_study.py --acceptance        # the issue's setting, LS: 50 seeds
    python experiments/identification_study.py --acceptance --estimators ls oe --seeds 20
    python experiments/identification_study.py --benchmark         # LM vs optax on the 30 s / 1 kHz log
    python experiments/identification_study.py --estimators ls --out /tmp/ls_grid.md   # the grid, LS only
    python experiments/identification_study.py --combine a.json b.json --overwrite     # the doc from earlier runs

Writes ``--out`` (default ``docs/identification_study.md`` with figures in
``docs/figures/``) and a JSON of every row; refuses to overwrite them
without ``--overwrite``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
NULL_AMPLITUDE = 0.02  # [N m] of the counter-spinning torque component


def simulate_clean(model: str, duration: float, rate: float, params=None):
    """The clean recording (encoder angles, exact) of the bundled excitation."""
    import jax.numpy as jnp

    import mecjax
    from mecjax.excitation import default_excitation
    from mecjax.kinematics import null_space_direction
    from mecjax.simulation import simulate_recording

    p = mecjax.RobotParams.paper() if params is None else params
    exc = default_excitation(duration)
    dt = 1.0 / rate
    n = int(round(duration * rate))
    t = np.arange(n) * dt
    tau = np.asarray(exc.torque_samples(p, jnp.asarray(t), model=model))
    tau = tau + NULL_AMPLITUDE * np.sin(2 * np.pi * 0.37 * t)[:, None] * np.asarray(null_space_direction())
    rec = simulate_recording(p, tau, dt, model=model, state0=exc.initial_state(p), record=("phi",),
                             meta={"excitation": exc.describe()})
    return rec, p


def truth_base(params, model):
    from identification import base_parameters as bp

    return np.asarray(bp.base_parameters(model).base_from_physical(params), dtype=np.float64)


def run_one(estimator, rec, model, segments_per_s=1.0):
    """Fit one noisy recording; returns (base_values, base_stderr, crb_stderr, seconds, info)."""
    from identification.least_squares import fit_least_squares
    from identification.output_error import fit_output_error

    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if estimator == "ls":
            est = fit_least_squares(rec, model=model, noise_sd=rec.meta["noise"]["torque_sd_total"])
            crb = est.extra.get("crb_base_stderr", np.full(len(est.base_names), np.nan))
            info = {}
        else:
            ls = fit_least_squares(rec, model=model)
            init = {k: ls.parameters[k].value for k in ("m_pc", "I_pc", "I_k", "f")}
            init = {k: v for k, v in init.items() if np.isfinite(v) and v > 0}
            segments = max(1, int(round(rec.duration * segments_per_s)))
            est = fit_output_error(rec, model=model, init=init or None, segments=segments)
            crb = est.extra["base_stderr_crb"]
            info = {"iterations": est.extra["iterations"], "variance_factor": est.extra["variance_factor"]}
    return est, np.asarray(est.base_values), est.base_stderr(), np.asarray(crb), time.perf_counter() - t0, info


def study(models, estimators, noises, durations, seeds, rate, progress=True):
    from identification import base_parameters as bp
    from identification import uncertainty as unc
    from mecjax.sensors import SensorNoise, apply_noise

    rows = []
    q = unc.quantile(0.95)
    for model in models:
        names = bp.base_parameters(model).names
        for duration in durations:
            clean, p = simulate_clean(model, duration, rate)
            truth = truth_base(p, model)
            for noise_rel in noises:
                noise = SensorNoise(torque_sd_rel=noise_rel, encoder_counts=4096)
                for estimator in estimators:
                    vals, ses, crbs, times, infos = [], [], [], [], []
                    for seed in range(seeds):
                        rec = apply_noise(clean, noise, seed)
                        _, b, se, crb, dt_, info = run_one(estimator, rec, model)
                        vals.append(b)
                        ses.append(se)
                        crbs.append(crb)
                        times.append(dt_)
                        infos.append(info)
                        if progress:
                            rel = np.abs(b / truth - 1)
                            print(f"[study] {model:6s} {estimator} T={duration:g}s noise={noise_rel:.3f} seed={seed:2d} "
                                  f"max rel err {rel.max():.2e}  {dt_:.1f} s", file=sys.stderr, flush=True)
                    vals, ses, crbs = np.array(vals), np.array(ses), np.array(crbs)
                    rel = vals / truth - 1
                    inside = np.abs(vals - truth) <= q * ses
                    within = np.abs(rel) <= 0.02
                    rms_err = np.sqrt(np.mean((vals - truth) ** 2, axis=0))
                    rows.append(dict(
                        model=model, estimator=estimator, duration=duration, noise=noise_rel, seeds=seeds,
                        rate=rate, names=list(names), truth=truth.tolist(),
                        mean_rel_error=np.mean(rel, axis=0).tolist(),
                        rms_rel_error=np.sqrt(np.mean(rel**2, axis=0)).tolist(),
                        max_abs_rel_error=np.max(np.abs(rel), axis=0).tolist(),
                        within_2pct=np.mean(within, axis=0).tolist(),
                        coverage=np.mean(inside, axis=0).tolist(),
                        accept_joint=float(np.mean(np.all(within & inside, axis=1))),
                        error_over_crb=(rms_err / np.mean(crbs, axis=0)).tolist(),
                        error_over_stderr=(rms_err / np.mean(ses, axis=0)).tolist(),
                        time_mean_s=float(np.mean(times)),
                        variance_factor=float(np.mean([i.get("variance_factor", np.nan) for i in infos])),
                        values=vals.tolist(), stderr=ses.tolist(),
                    ))
    return rows


def benchmark(duration=30.0, rate=1000.0, seed=0, segments=30):
    """LM vs optax L-BFGS (and Adam) on the standard noisy recording, both from the same start."""
    import mecjax
    from identification.output_error import fit_output_error
    from mecjax.sensors import SensorNoise, apply_noise

    clean, p = simulate_clean("rigid", duration, rate)
    rec = apply_noise(clean, SensorNoise.realistic(), seed)
    truth = truth_base(p, "rigid")
    init = {"m_pc": 1.1 * 3.6, "I_pc": 0.9 * float(p.I_pc), "I_k": 1.1 * float(p.I_k), "f": 0.9 * float(p.f)}
    out = {}
    ref = None
    for key, method, max_iter in (("lm", "lm", 100), ("lm_warm", "lm", 100), ("lbfgs", "lbfgs", 200),
                                  ("adam", "adam", 200)):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            t0 = time.perf_counter()
            est = fit_output_error(rec, model="rigid", init=init, segments=segments, method=method, max_iter=max_iter)
            wall = time.perf_counter() - t0
        if ref is None:
            ref = est
        trace = est.trace
        c_opt = ref.trace[-1]["cost"]
        # time and iterations until the cost is within 1e-6 (relative) of LM's optimum
        hit = next((row for row in trace if row["cost"] <= c_opt * (1 + 1e-6)), None)
        out[key] = dict(
            wall_s=wall,
            optimise_s=est.extra["time_s"],
            compile_and_setup_s=wall - est.extra["time_s"],
            iterations=est.extra["iterations"],
            converged=bool(est.extra["converged"]),
            final_cost=trace[-1]["cost"],
            cost_over_lm_optimum=trace[-1]["cost"] / c_opt,
            iterations_to_lm_optimum=None if hit is None else hit["iteration"],
            time_to_lm_optimum_s=None if hit is None else hit["time"],
            max_rel_error=float(np.max(np.abs(est.base_values / truth - 1))),
            trace=[(row["iteration"], row["time"], row["cost"]) for row in trace],
        )
        print(f"[benchmark] {key}: {out[key]['iterations']} iterations, {wall:.1f} s wall, "
              f"cost/LM-opt {out[key]['cost_over_lm_optimum']:.6g}", file=sys.stderr, flush=True)
    # compile time: the first (cold) LM fit minus the second (warm, cached) one
    out["compile_s"] = out["lm"]["wall_s"] - out["lm_warm"]["wall_s"]
    out["setting"] = dict(duration=duration, rate=rate, segments=segments, noise="2 % torque, 4096 counts", seed=seed)
    return out


def zoh_check(seeds=4, duration=30.0, rate=1000.0):
    """Least squares on zero-order-hold torque logs, as recorded and with each torque
    replaced by the mean of the two samples around it ((tau_k-1 + tau_k) / 2,
    i.e. re-centred by half a sample): mean (estimate - truth) / stderr per base parameter.

    Both fits take the torques as given (``hold="linear"``); the re-centred row is
    what ``fit_least_squares`` does itself for a zero-order-hold log (``hold="auto"``)."""
    from identification.least_squares import fit_least_squares
    from mecjax.sensors import SensorNoise, apply_noise

    clean, p = simulate_clean("rigid", duration, rate)
    truth = truth_base(p, "rigid")
    out = {}
    for shift in (False, True):
        errs = []
        for seed in range(seeds):
            rec = apply_noise(clean, SensorNoise.realistic(), seed)
            if shift:
                tau = np.array(rec.tau)
                tau[1:] = 0.5 * (rec.tau[1:] + rec.tau[:-1])
                rec = rec.replace(tau=tau)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                est = fit_least_squares(rec, model="rigid", hold="linear")
            errs.append((est.base_values - truth) / est.base_stderr())
        out["half_sample" if shift else "as_recorded"] = np.mean(errs, axis=0).tolist()
    out["names"] = list(est.base_names)
    out["seeds"] = seeds
    return out


# ----------------------------------------------------------------------------
# Output


def _fmt_pct(x):
    return f"{100 * x:.2f}"


def markdown(rows, bench, settings, zoh=None) -> str:
    lines = ["# Identification study", ""]
    acc = acceptance_lines(rows)
    if acc:
        lines += ["## Acceptance setting (rigid model, torque noise 2 % of RMS, 4096-count encoders, 1 kHz, 30 s)", ""]
        lines += acc + [""]
    lines += ["## Results", ""]
    lines.append(
        "Monte Carlo over sensor noise and recording length for the two estimators (`ls`: inverse-dynamics "
        "least squares, `oe`: output error with multiple shooting, one segment per second) and both models. "
        "Generated by `experiments/identification_study.py` "
        f"({settings}). The paper's robot, the bundled Fourier excitation, torques sampled at the log rate "
        "(zero-order hold) plus a small counter-spinning part, 4096-count encoders (angles only), torque noise "
        "of the given share of the RMS torque. Columns per base parameter: mean relative error, RMS relative "
        "error, share of seeds within 2 %, coverage of the 95 % interval, RMS error / Cramer-Rao bound "
        "(`/CRB`) and RMS error / mean reported standard error (`/se`). `joint`: share of seeds with every base "
        "parameter within 2 % and inside its interval.")
    lines.append("")
    lines.append("| model | est | T [s] | noise | seeds | parameter | mean rel err [%] | RMS rel err [%] | within 2 % | coverage 95 % | err/CRB | err/se | joint | time/fit [s] |")
    lines.append("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        for j, name in enumerate(r["names"]):
            first = j == 0
            lines.append(
                "| " + " | ".join([
                    r["model"] if first else "", r["estimator"] if first else "", f"{r['duration']:g}" if first else "",
                    f"{100 * r['noise']:g} %" if first else "", str(r["seeds"]) if first else "", f"`{name}`",
                    f"{100 * r['mean_rel_error'][j]:+.3f}", f"{100 * r['rms_rel_error'][j]:.3f}",
                    _fmt_pct(r["within_2pct"][j]) + " %", _fmt_pct(r["coverage"][j]) + " %",
                    f"{r['error_over_crb'][j]:.2f}", f"{r['error_over_stderr'][j]:.2f}",
                    (_fmt_pct(r["accept_joint"]) + " %") if first else "", f"{r['time_mean_s']:.1f}" if first else "",
                ]) + " |"
            )
    lines.append("")
    if bench:
        lines += ["## Optimiser benchmark (output error, 30 s at 1 kHz)", ""]
        s = bench["setting"]
        lines.append(f"Rigid model, {s['noise']}, {s['segments']} segments, seed {s['seed']}, start +-10 % off; "
                     "'to LM optimum': first iteration whose cost is within 1e-6 (relative) of LM's final cost.")
        lines.append("")
        lines.append("| optimiser | iterations | converged | optimisation [s] | compile + setup [s] | to LM optimum: iterations / s | final cost / LM's | max rel. error |")
        lines.append("|---|---|---|---|---|---|---|---|")
        for m in ("lm", "lm_warm", "lbfgs", "adam"):
            b = bench[m]
            hit = "not reached" if b["iterations_to_lm_optimum"] is None else f"{b['iterations_to_lm_optimum']} / {b['time_to_lm_optimum_s']:.1f}"
            label = {"lm": "LM (cold: includes compilation)", "lm_warm": "LM (warm: compiled)"}.get(m, m)
            lines.append(f"| {label} | {b['iterations']} | {b['converged']} | {b['optimise_s']:.1f} | {b['compile_and_setup_s']:.1f} | {hit} | {b['cost_over_lm_optimum']:.6g} | {100 * b['max_rel_error']:.3f} % |")
        lines.append("")
        lines.append(f"Compilation (cold minus warm LM fit): {bench['compile_s']:.1f} s. Wall times were measured "
                     "on the shared 2-core machine while other jobs ran, so they are upper bounds.")
        lines.append("")
    if zoh:
        lines += ["## Least squares and the zero-order hold", ""]
        lines.append(
            "The logs hold each torque over its sample interval, so the torque that acts around sample k is "
            "on average half a sample older than the sample. Mean (estimate - truth) / standard error of least "
            f"squares over {zoh['seeds']} seeds at the acceptance setting, both fits taking the torques as given "
            "(`hold=\"linear\"`):")
        lines.append("")
        lines.append("| torques | " + " | ".join(f"`{n}`" for n in zoh["names"]) + " |")
        lines.append("|---|" + "---|" * len(zoh["names"]))
        lines.append("| as recorded | " + " | ".join(f"{v:+.2f}" for v in zoh["as_recorded"]) + " |")
        lines.append("| re-centred, (tau_k-1 + tau_k)/2 | " + " | ".join(f"{v:+.2f}" for v in zoh["half_sample"]) + " |")
        lines.append("")
        lines.append(
            "A bias of 1-3 standard errors (0.04 % of the value, far inside 2 %) is what broke the least-squares "
            "coverage at the acceptance setting (4 % for `m_e`, 2 % for `m_pc_f`); re-centring the torques by half "
            "a sample removes it. `fit_least_squares` now does this itself for zero-order-hold logs: its default "
            "`hold=\"auto\"` reads `Recording.torque_hold` and, for `\"zoh\"`, fits `(tau_k-1 + tau_k)/2` (the "
            "second row), and every least-squares row above is computed that way. The output-error fit "
            "simulates the hold itself and never had this bias.")
        lines.append("")
    lines.append(DISCUSSION)
    return "\n".join(lines) + "\n"


def acceptance_lines(rows) -> list:
    """Lines for the rows at the issue's acceptance setting (rigid, 2 %, 30 s, 1 kHz).

    Two readings of "within 2 % and inside their 95 % intervals in at least 90 %
    of the seeds": per base parameter (each one separately, the natural reading
    for 95 % intervals), and jointly (all four in the same seed, which calibrated
    individual 95 % intervals meet only in about 0.95^4 = 81 % of the seeds).
    """
    from identification import uncertainty as unc

    q = unc.quantile(0.95)
    out = []
    at = [r for r in rows if r["model"] == "rigid" and r["noise"] == 0.02 and r["duration"] == 30.0
          and r["rate"] == 1000.0]
    most = {e: max(r["seeds"] for r in at if r["estimator"] == e) for e in {r["estimator"] for r in at}}
    for r in at:
        if r["seeds"] == most[r["estimator"]]:
            vals, ses, truth = np.array(r["values"]), np.array(r["stderr"]), np.array(r["truth"])
            ok = (np.abs(vals / truth - 1) <= 0.02) & (np.abs(vals - truth) <= q * ses)
            per = ok.mean(axis=0)
            verdict = "PASS" if per.min() >= 0.9 else "FAIL"
            out.append(
                f"- **{r['estimator']}**, {r['seeds']} seeds: within 2 % and inside the 95 % interval, per "
                "parameter: " + ", ".join(f"`{n}` {100 * c:.0f} %" for n, c in zip(r["names"], per))
                + f" (required: 90 % each) -> **{verdict}**; all four in the same seed: "
                f"{100 * ok.all(axis=1).mean():.0f} %. Within 2 % alone: "
                f"{100 * np.mean(np.abs(vals / truth - 1) <= 0.02):.0f} % of all estimates; worst relative error "
                f"{100 * max(r['max_abs_rel_error']):.3f} %."
            )
    return out


DISCUSSION = """
## How to read this

* **Least squares** (`ls`) regresses the generalised forces `J^T tau` on the base-parameter regressor built
  from zero-phase-filtered encoder derivatives; its Cramer-Rao bound is computed at the true torque noise,
  so `err/CRB` near 1 means it is efficient for that noise; above 1 reflects the filter's and the
  differentiation's bias/variance (encoder quantisation) that the torque-noise bound does not contain.
  Zero-order-hold torques are re-centred on the sample times first (`hold="auto"`, see the section on
  the hold): with that the rigid model's estimates are unbiased and their intervals calibrated
  (`err/CRB` 0.8-1.1, `err/se` 0.4-1.2).
* **Output error** (`oe`) simulates the model from the *recorded* (noisy) torques and fits the encoder
  angles, one multiple-shooting segment per second, each with its own estimated initial state. Its
  `err/CRB` column uses the bound for the encoder noise alone (exact torques), which is the information the
  angles carry; with torque noise the simulation is driven by noisy inputs (errors in the variables,
  process noise) and the achieved error is far above that bound. The reported standard errors therefore
  use the sandwich covariance `A^-1 (A + sigma_tau^2 G G^T) A^-1` with `A = J^T J` and
  `G = J^T dr/dtau` (the torque noise level is read from the recording's metadata), and `err/se` near 1
  shows that they are calibrated.
* For the paper's model, least squares keeps a bias, independent of the noise level: 0.15-0.55 % in
  `m_e`, `I_e` and `m_pc f`, and 1.1-1.5 % in `I_k` (inside 2 %, but up to about 6 standard errors, so the
  intervals of `m_e` (10 s), `m_pc f` (30 s) and `I_k` miss and no seed passes jointly). Re-centring the
  held torques changed it by at most about 0.1 percentage point, so it is not the hold: it is the 5 Hz
  filter's error on the derivatives of the counter-spinning wheels, whose mode in that model is fast
  (see "Measured accuracy" in [the identification page](identification.md): the same `I_k` error on
  noise-free angles at 5 Hz). A hand check on the 10 s log at 2 % noise (3 seeds, `FilterSpec(cutoff_hz=...)`):
  mean errors of at most 0.11 % at a 20 Hz cut-off, while at 50 Hz the differentiated 4096-count encoder
  noise spoils the fit (errors up to 12 %). Output error is unbiased there too.
* Coverage is the share of seeds whose 95 % interval contains the truth; with 50 seeds its binomial
  standard error at 95 % is about 3 percentage points.
"""


def plots(rows, bench, figdir: Path) -> list:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figdir.mkdir(parents=True, exist_ok=True)
    written = []
    for model in sorted({r["model"] for r in rows}):
        sub = [r for r in rows if r["model"] == model]
        names = sub[0]["names"]
        fig, axes = plt.subplots(1, 2, figsize=(11, 4))
        for r in sub:
            label = f"{r['estimator']} T={r['duration']:g}s noise={100 * r['noise']:g}%"
            x = np.arange(len(names))
            axes[0].plot(x, 100 * np.array(r["rms_rel_error"]), "o-", label=label)
            axes[1].plot(x, 100 * np.array(r["coverage"]), "o-", label=label)
        for ax in axes:
            ax.set_xticks(np.arange(len(names)))
            ax.set_xticklabels(names)
            ax.set_xlabel("base parameter")
        axes[0].set_yscale("log")
        axes[0].set_ylabel("RMS relative error [%]")
        axes[0].axhline(2.0, color="k", lw=0.8, ls="--")
        axes[1].set_ylabel("coverage of the 95 % interval [%]")
        axes[1].axhline(95.0, color="k", lw=0.8, ls="--")
        axes[1].set_ylim(0, 102)
        axes[0].legend(fontsize=7)
        fig.suptitle(f"{model} model: accuracy and interval calibration")
        fig.tight_layout()
        path = figdir / f"identification_study_{model}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
        # error distribution at each setting: relative errors per seed
        fig, ax = plt.subplots(figsize=(11, 4))
        pos = 0
        ticks, labels = [], []
        for r in sub:
            vals = np.array(r["values"]) / np.array(r["truth"]) - 1
            for j in range(len(names)):
                ax.plot(np.full(vals.shape[0], pos), 100 * vals[:, j], ".", alpha=0.5)
                ticks.append(pos)
                labels.append(f"{names[j]}\n{r['estimator']} {r['duration']:g}s {100 * r['noise']:g}%")
                pos += 1
            pos += 1
        ax.axhline(2.0, color="k", lw=0.8, ls="--")
        ax.axhline(-2.0, color="k", lw=0.8, ls="--")
        ax.set_xticks(ticks)
        ax.set_xticklabels(labels, fontsize=5, rotation=90)
        ax.set_ylabel("relative error [%]")
        ax.set_title(f"{model} model: relative error of each base parameter, one dot per seed")
        fig.tight_layout()
        path = figdir / f"identification_study_{model}_errors.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    if bench:
        fig, ax = plt.subplots(figsize=(6, 4))
        c_opt = bench["lm"]["final_cost"]
        for m in ("lm", "lbfgs", "adam"):
            tr = np.array(bench[m]["trace"])
            ax.semilogy(tr[:, 1], tr[:, 2] / c_opt - 1 + 1e-16, ".-", label=m)
        ax.set_xlabel("optimisation time [s]")
        ax.set_ylabel("cost / LM optimum - 1")
        ax.set_title("output error, 30 s at 1 kHz: convergence")
        ax.legend()
        fig.tight_layout()
        path = figdir / "identification_optimisers.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    return written


# The part of --out this script writes; the rest of the page (the mismatch
# study's section, written by experiments/mismatch_study.py and by hand) is kept.
BEGIN = "<!-- begin: written by experiments/identification_study.py -->"
END = "<!-- end: written by experiments/identification_study.py -->"


def within_markers(page: str, text: str) -> str:
    """``page`` with the part between :data:`BEGIN` and :data:`END` replaced by ``text``.

    A page without the markers is new to this script: it becomes ``text``
    between the markers, followed by the page's old content unchanged (nothing
    this script did not write is ever dropped).
    """
    block = f"{BEGIN}\n{text.rstrip()}\n{END}\n"
    if BEGIN in page and END in page and page.index(BEGIN) < page.index(END):
        head, rest = page.split(BEGIN, 1)
        tail = rest.split(END, 1)[1].lstrip("\n")
        return head + block + ("\n" + tail if tail else "")
    return block + (("\n" + page) if page.strip() else "")


def main(argv=None) -> int:
    import jax

    jax.config.update("jax_enable_x64", True)
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="small setting (minutes)")
    ap.add_argument("--acceptance", action="store_true", help="the issue's setting: 2 %% noise, 1 kHz, 30 s, rigid, 50 seeds")
    ap.add_argument("--benchmark", action="store_true", help="LM vs optax on the 30 s / 1 kHz recording")
    ap.add_argument("--models", nargs="+", default=None, choices=("rigid", "paper"))
    ap.add_argument("--estimators", nargs="+", default=None, choices=("ls", "oe"))
    ap.add_argument("--noises", nargs="+", type=float, default=None, help="torque noise sd / RMS torque")
    ap.add_argument("--durations", nargs="+", type=float, default=None, help="recording lengths [s]")
    ap.add_argument("--seeds", type=int, default=None)
    ap.add_argument("--rate", type=float, default=None, help="sample rate [Hz]")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "identification_study.md")
    ap.add_argument("--figures", type=Path, default=None, help="figure folder (default: docs/figures beside --out)")
    ap.add_argument("--overwrite", action="store_true")
    ap.add_argument("--zoh-check", action="store_true",
                    help="least squares on zero-order-hold logs, as recorded vs re-centred by half a sample")
    ap.add_argument("--combine", nargs="+", type=Path, default=None,
                    help="write --out from the JSON files of earlier runs (rows and benchmark) instead of running")
    args = ap.parse_args(argv)

    if args.quick:
        d = dict(models=["rigid", "paper"], estimators=["ls", "oe"], noises=[0.02], durations=[6.0], seeds=3, rate=500.0)
    elif args.acceptance:
        d = dict(models=["rigid"], estimators=["ls"], noises=[0.02], durations=[30.0], seeds=50, rate=1000.0)
    else:
        d = dict(models=["rigid", "paper"], estimators=["ls", "oe"], noises=[0.005, 0.02, 0.05], durations=[10.0, 30.0],
                 seeds=20, rate=1000.0)
    for k in d:
        v = getattr(args, k)
        if v is not None:
            d[k] = v
    out = args.out
    figdir = args.figures or out.parent / "figures"
    js = out.with_suffix(".json")
    for path in (out, js):
        if path.exists() and not args.overwrite:
            print(f"identification_study: {path} exists; pass --overwrite to replace it", file=sys.stderr)
            return 1
    settings = (f"models {d['models']}, estimators {d['estimators']}, torque noise {d['noises']} of RMS, "
                f"durations {d['durations']} s, {d['seeds']} seeds, {d['rate']:g} Hz")
    t0 = time.perf_counter()
    if args.combine:
        rows, bench, parts, zoh = [], None, [], None
        for path in args.combine:
            data = json.loads(Path(path).read_text())
            rows += data["rows"]
            bench = data["benchmark"] or bench
            zoh = data.get("zoh") or zoh
            if data["rows"]:
                parts.append(data.get("settings_text", ""))
        settings = "; ".join(p for p in parts if p)
    else:
        rows = None
    if rows is None:
        rows = study(d["models"], d["estimators"], d["noises"], d["durations"], d["seeds"], d["rate"]) if not (
        (args.benchmark or args.zoh_check) and not (args.quick or args.acceptance)) else []
    if not args.combine:
        bench = benchmark() if args.benchmark else None
        zoh = zoh_check() if args.zoh_check else None
    out.parent.mkdir(parents=True, exist_ok=True)
    text = markdown(rows, bench, settings, zoh)
    figs = plots(rows, bench, figdir) if (rows or bench) else []
    if figs:
        text += "\n" + "\n".join(f"![{p.stem}]({p.relative_to(out.parent).as_posix()})" for p in figs) + "\n"
    out.write_text(within_markers(out.read_text() if out.exists() else "", text))
    js.write_text(json.dumps({"settings": d, "settings_text": settings, "rows": rows, "benchmark": bench, "zoh": zoh},
                             indent=1))
    print(text)
    print(f"identification_study: wrote {out}, {js} and {len(figs)} figures in {time.perf_counter() - t0:.0f} s",
          file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
