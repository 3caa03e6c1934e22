"""Output error's delay and the directions it holds at their start (``I_k`` on issue 13's 40 Hz duty logs,
``experiments/real_robot_study.py``'s ``voltage-40Hz``).

Two ways to make the delay's interval count a held direction were compared:

* ``widen`` (what ``fit_output_error`` does): the profile holds them; the delay's variance adds their
  variance through the delay's sensitivity to them (``extra["delay_held"]``, result.json's
  ``delay.held_directions``);
* ``free``: every direction free in the profile's inner fits (``fit._profile_delay`` given coordinates with
  no held direction, patched here: not an option of the fit), so the profile's curvature is the delay's
  marginal one.

Usage::

    python experiments/oe_delay_held.py widen --seeds 1,8 --json out.json
    python experiments/oe_delay_held.py free --seeds 2,8,11,12,16 --json out.json

Prints one line per seed (delay error and standard error [ms], covered; ``I_k`` as reported) and writes each
seed's row (the study's scores, result.json's ``delay`` and ``I_k``, the warnings) to ``--json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import real_robot_study as study  # noqa: E402


def _free_profile():
    """Patch ``fit._profile_delay`` to run its inner fits with every direction free."""
    from identification.output_error import fit

    original = fit._profile_delay

    def free(x, ev, x0, recs_in, recs, grids, delay_info, delay_range, layout, opts, coords, S_ref, method):
        free_coords = dataclasses.replace(coords, free_dirs=None)
        # the fit at the start delay, continued with every direction free (the profile's first point)
        x, ev, *_ = fit._levenberg_marquardt(x, recs, layout, opts, free_coords, S_ref, ev)
        return original(x, ev, x0, recs_in, recs, grids, delay_info, delay_range, layout, opts, free_coords, S_ref,
                        method)

    fit._profile_delay = free


_ESTIMATES = []


def _keep_estimates():
    """Patch ``fit._make_estimate`` to keep each output-error estimate (its held directions and covariance)."""
    from identification.output_error import fit

    original = fit._make_estimate

    def keep(model, z, values, fixed_all, ev, layout, *args, **kwargs):
        est = original(model, z, values, fixed_all, ev, layout, *args, **kwargs)
        _ESTIMATES.append((est, ev, layout.p))
        return est

    fit._make_estimate = keep


def _held_summary(kept) -> dict:
    """The held directions' loadings on the log coordinates (largest first), the log-sd of ``log I_k`` in
    the reported covariance, with the held directions known, and its shift per unit of each held direction
    and along the start's offset the data see (``fit._delay_held_terms``' gradient, ``held_share``'s step)."""
    import numpy as np

    from identification.output_error import delay_profile, fit

    est, ev, p = kept

    names = list(est.extra.get("free") or [])
    H = np.asarray(est.extra.get("held_directions"))
    out = {"names": names, "held": []}
    if H.ndim == 2:
        for c in range(H.shape[1]):
            order = np.argsort(-np.abs(H[:, c]))[:3]
            out["held"].append({names[j]: round(float(H[j, c]), 3) for j in order})
    if "log I_k" in names:
        j = names.index("log I_k")
        out["log_I_k_sd"] = float(np.sqrt(np.asarray(est.extra["cov_log"])[j, j]))
        if H.ndim == 2 and H.shape[1]:
            # from the Cramer-Rao bound (all non-null directions free): the information F, then log I_k's sd with
            # the held directions known (conditional), its sensitivity to them and their own sd from the data
            s2 = float(est.extra["variance_factor"])
            F = np.linalg.pinv(np.asarray(est.extra["cramer_rao_log"]), rcond=1e-12, hermitian=True)
            Hq = np.linalg.qr(H)[0]
            u, sv, _ = np.linalg.svd(Hq, full_matrices=True)
            E = u[:, Hq.shape[1]:]
            Fee = E.T @ F @ E
            cond = s2 * E @ np.linalg.pinv(Fee, hermitian=True) @ E.T
            T = -E @ np.linalg.pinv(Fee, hermitian=True) @ E.T @ F @ Hq
            Fh = Hq.T @ F @ Hq - Hq.T @ F @ E @ np.linalg.pinv(Fee, hermitian=True) @ E.T @ F @ Hq
            out["log_I_k_sd_model_all_free"] = float(np.sqrt(s2 * np.linalg.pinv(F, hermitian=True)[j, j]))
            out["log_I_k_sd_given_held"] = float(np.sqrt(cond[j, j]))
            out["log_I_k_per_held"] = [float(v) for v in T[j]]
            out["held_sd_from_data"] = [float(v) for v in np.sqrt(s2 * np.diag(np.linalg.pinv(Fh, hermitian=True)))]
            # the start's offset the data see (no delay profiled out here) and log I_k's shift along it
            prof = delay_profile.DelayProfile(0.0, 0.0, 1.0, np.zeros(p), None, None, [], [], (0, 1), False,
                                              tuple((q, (0.0, None, None, ev, None)) for q in (-1.0, 0.0, 1.0)))
            _, F_hh, Hh, grad = fit._delay_held_terms(prof, H, ev, p)
            Sig = np.linalg.inv(F_hh / s2 + np.eye(F_hh.shape[0]) / delay_profile.HELD_PRIOR_LOG_SD**2)
            delta = -Sig @ grad / s2
            T2 = -E @ np.linalg.pinv(Fee, hermitian=True) @ E.T @ F @ Hh
            out["start_offset_log"] = [float(v) for v in delta]
            out["log_I_k_shift_along_offset"] = float(T2[j] @ delta)
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("how", choices=("widen", "free"))
    parser.add_argument("--seeds", default="2,8,11,12,16")
    parser.add_argument("--variant", default="voltage-40Hz", choices=tuple(study.VARIANTS))
    parser.add_argument("--duration", type=float, default=30.0, help="fit log length [s]")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args(argv)
    caps = study.capabilities()
    caps["k-step prediction (identify --horizons)"] = False  # the delay and the parameters only
    if args.how == "free":
        _free_profile()
    _keep_estimates()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in (int(s) for s in args.seeds.split(",")):
            t0 = time.perf_counter()
            row = study.run_seed(args.variant, seed, Path(tmp), duration=args.duration, held_duration=2.0,
                                 method="both", caps=caps)
            row["how"] = args.how
            if row["status"] != "ok":
                print(seed, row["status"], row.get("reason"), flush=True)
                rows.append(row)
                continue
            res = json.loads((Path(tmp) / f"{args.variant}-{seed}" / "output-error" / "result.json").read_text())
            row["I_k_report"] = res["parameters"].get("I_k")
            try:
                row["held_summary"] = _held_summary(_ESTIMATES[-1]) if _ESTIMATES else None
            except Exception as exc:  # noqa: BLE001 - a diagnosis; the row is kept
                row["held_summary"] = {"error": repr(exc), "held": []}
            _ESTIMATES.clear()
            sidecar = json.loads((Path(tmp) / f"{args.variant}-{seed}-fit.json").read_text())
            row["I_k_truth"] = true_ik = study.truth_values(sidecar)["I_k"]
            row["warnings"] = res.get("warnings")
            rows.append(row)
            o, ik = row["delay"], row["I_k_report"] or {}
            held = (row["delay_report"] or {}).get("held_directions") or {}
            print(f"seed {seed} ({time.perf_counter() - t0:.0f} s): delay {1e3 * o['error']:+.2f} ms (se "
                  f"{1e3 * o['stderr']:.2f}, given held {1e3 * held.get('stderr_given_held', float('nan')):.2f}, "
                  f"covered {o['covered']}); I_k {ik.get('value', float('nan')) / true_ik - 1:+.1%} (sd "
                  f"{ik.get('stderr', float('nan')) / max(ik.get('value') or 1, 1e-30):.1%}, identifiable "
                  f"{ik.get('identifiable')}, ci95 {ik.get('ci95')}); held {row['held_summary']['held']}",
                  flush=True)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
