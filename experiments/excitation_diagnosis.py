"""Why the least-squares intervals of m_pc and I_pc are wide on an excitation (issue 12).

Two views, both for the rigid model and the paper's robot:

1. **The excitation** (no data): the Fisher information of the physical parameters
   ``q = [m_pc, I_pc, I_k, m_pc f]`` along the commanded motion, from the model's own
   inverse dynamics (:func:`identification.design._regressor`, the base-parameter Jacobian,
   times the base transform), with white torque noise of 2 % of the excitation's RMS torque
   (the level of ``SensorNoise.realistic()``) at 1 kHz: the 95 % half-widths this noise alone
   would give (the Cramer-Rao bound), the correlations of the estimates, the variance
   inflation factor of each column of the column-scaled regressor (``1 / (1 - R_j^2)``:
   how much collinearity with the other columns widens it) and the condition number.
2. **The logs** (the study's saved MuJoCo logs, ``--recordings``): per window,
   ``fit_least_squares(rec, model="rigid")`` at default settings (the cluster-robust
   sandwich over 1 s blocks), again with ``covariance="white"`` (the sandwich for white
   residuals through the filter, at the residuals' own level), and the Cramer-Rao bound at
   the log's own torque noise (``noise_sd`` = the sidecar's ``torque_sd_total``; noise-free
   logs: 2 % of the RMS torque). ``white / CRB`` is the share of the width due to the level
   of the residuals above the sensor noise (model error, in the variance factor
   ``residual variance / noise variance``); ``cluster / white`` that due to their
   correlation in time (the square root of the design effect).

Usage::

    python experiments/excitation_diagnosis.py [--recordings DIR] [--names multisine d_optimal]
        [--window 30]
    python experiments/excitation_diagnosis.py --write-design   # (re)write experiments/d_optimal_excitation.json

Prints markdown tables (nothing is written, except by ``--write-design``).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
PHYS = ("m_pc", "I_pc", "I_k", "f")
NOISE_REL = 0.02  # torque noise sd / RMS torque (SensorNoise.realistic())


def _study():
    sys.path.insert(0, str(HERE))
    import mismatch_study

    return mismatch_study


def excitation_information(name, duration=30.0, rate=1000.0):
    """The Cramer-Rao view of one excitation of the mismatch study.

    Args:
        name: a name of ``mismatch_study.MUJOCO_EXCITATIONS`` or ``MUJOCO_OPTIONAL`` (open loop: not
            ``feedback``).
        duration: length [s].
        rate: sample rate [Hz].

    Returns:
        dict: ``half_width`` (4,) relative 95 % half-widths of ``m_pc, I_pc, I_k, f`` [-];
        ``corr`` (4, 4) correlations of their estimates; ``vif`` (4,) variance inflation factors
        of the column-scaled regressor in ``[m_pc, I_pc, I_k, m_pc f]``; ``cond`` its condition
        number; ``tau_rms`` [N m]; ``peaks`` (``mecjax.excitation.peaks``).
    """
    import jax.numpy as jnp

    import mecjax
    from identification import base_parameters as bp
    from identification import design
    from mecjax import excitation as ex

    ms = _study()
    p = mecjax.RobotParams.paper()
    exc = ms._excitation(name, duration)
    t = jnp.arange(int(round(duration * rate))) / rate
    Y, _ = design._regressor(p, exc, t, "rigid")  # d tau / d theta (M, 4, p), base parameters
    g = {k: float(getattr(p, k)) for k in bp.GEOMETRY}
    T = np.asarray(bp.base_parameters("rigid").transform(g))  # theta = T q
    q0 = np.array([float(p.m_pc), float(p.I_pc), float(p.I_k), float(p.m_pc) * float(p.f)])
    A = np.asarray(Y).reshape(-1, 4) @ T * q0  # relative physical columns
    tau = np.asarray(exc.torque_samples(p, t, model="rigid"))
    sd = NOISE_REL * float(np.sqrt(np.mean(tau**2)))
    F = A.T @ A / sd**2
    C = np.linalg.inv(F)
    se = np.sqrt(np.diag(C))
    # m_pc f -> f: rel(f) = rel(m_pc f) - rel(m_pc)
    J = np.eye(4)
    J[3, 0] = -1.0
    Cf = J @ C @ J.T
    d = np.sqrt(np.diag(F))
    Fs = F / d[:, None] / d[None, :]
    return {"half_width": 1.959964 * np.sqrt(np.diag(Cf)), "corr": C / se[:, None] / se[None, :],
            "vif": np.diag(np.linalg.inv(Fs)), "cond": float(math.sqrt(np.linalg.cond(Fs))),
            "tau_rms": float(np.sqrt(np.mean(tau**2))), "peaks": ex.peaks(exc)}


def window_widths(win, truth):
    """Half-widths of one window under three covariances (see the module docstring).

    Args:
        win: a :class:`mecjax.recording.Recording` (its geometry carries the lateral gain).
        truth: ``{m_pc, I_pc, I_k, f}``.

    Returns:
        dict: ``cluster``, ``white``, ``crb``: (4,) relative 95 % half-widths [-];
        ``error`` (4,) relative errors of the default fit; ``variance_factor`` (residual
        variance / the torque noise variance), ``lag1`` (the residuals' lag-1 autocorrelation at
        the decorrelation step), ``noise_sd`` [N m].
    """
    from identification import fit_least_squares

    noise = (win.meta or {}).get("noise") or {}
    sd = noise.get("torque_sd_total")
    if not sd:
        sd = NOISE_REL * float(np.sqrt(np.mean(np.asarray(win.tau) ** 2)))
    tr = np.array([truth[k] for k in PHYS])
    out = {}
    est = fit_least_squares(win, model="rigid", noise_sd=sd)
    half = lambda e: np.array([0.5 * (e.parameters[k].ci95[1] - e.parameters[k].ci95[0]) for k in PHYS]) / tr
    out["cluster"] = half(est)
    out["error"] = np.array([est.parameters[k].value for k in PHYS]) / tr - 1.0
    out["variance_factor"] = float(est.fit["variance_factor"])
    out["lag1"] = float(est.fit["groups"]["torque"]["lag1_autocorrelation"])
    out["noise_sd"] = float(sd)
    # Cramer-Rao bound of z = [m_pc, I_pc, I_k, m_pc f] at the given noise, in relative physical terms
    z = np.asarray(est.extra["z"])
    C = np.asarray(est.extra["crb_cov_z"])
    J = np.diag(1.0 / z)
    J[3, 0] = -1.0 / z[0]  # rel f = rel(m_pc f) - rel(m_pc)
    out["crb"] = 1.959964 * np.sqrt(np.diag(J @ C @ J.T))
    out["white"] = half(fit_least_squares(win, model="rigid", covariance="white"))
    return out


def main(argv=None) -> int:
    import jax

    jax.config.update("jax_enable_x64", True)
    parser = argparse.ArgumentParser(prog="excitation_diagnosis.py", description=__doc__.splitlines()[0])
    parser.add_argument("--recordings", default=None, help="a mismatch-study recordings/ folder (default: no logs)")
    parser.add_argument("--names", nargs="+", default=["multisine", "d_optimal"])
    parser.add_argument("--window", type=float, default=30.0, help="window length [s]")
    parser.add_argument("--write-design", action="store_true",
                        help="design the D-optimal excitations afresh and write them to mismatch_study.D_OPTIMAL_FILE")
    args = parser.parse_args(argv)
    ms = _study()
    if args.write_design:
        out = {}
        for name in ms.D_OPTIMAL_DESIGNS:
            out[name] = d = ms.design_d_optimal(name)
            print(f"{name}: log det {d['logdet_initial']:.3f} -> {d['logdet']:.3f}, peaks {d['peaks']}")
        ms.D_OPTIMAL_FILE.write_text(json.dumps(out, indent=1) + "\n")
        print(f"wrote {ms.D_OPTIMAL_FILE}")
        return 0
    print(f"Excitation only: white torque noise {100 * NOISE_REL:g} % of the RMS torque, {args.window:g} s at 1 kHz\n")
    print("| excitation | RMS torque [N m] | CRB half-width m_pc / I_pc / I_k / f [%] | VIF m_pc / I_pc / I_k / m_pc f "
          "| cond | corr(m_pc, I_k) | corr(I_pc, I_k) | corr(m_pc, I_pc) | peaks v / beta_dot / a / beta_ddot |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name in args.names:
        info = excitation_information(name, args.window)
        hw = " / ".join(f"{100 * x:.3f}" for x in info["half_width"])
        vif = " / ".join(f"{x:.1f}" for x in info["vif"])
        c = info["corr"]
        pk = " / ".join(f"{info['peaks'][k]:.2f}" for k in ("v", "beta_dot", "a", "beta_ddot"))
        print(f"| {name} | {info['tau_rms']:.4f} | {hw} | {vif} | {info['cond']:.1f} | {c[0, 2]:+.3f} | {c[1, 2]:+.3f} "
              f"| {c[0, 1]:+.3f} | {pk} |")
    if args.recordings is None:
        return 0
    from mecjax import recording as rec_io
    from mecjax.recording import lateral_gain_of

    print("\nLogs: least squares, rigid model, default settings (lateral gain from the geometry)\n")
    print("| log | window | error m_pc / I_pc / I_k / f [%] | half-width cluster (default) | white | CRB "
          "| cluster / CRB m_pc, I_pc | VF | lag-1 |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name in args.names:
        path = Path(args.recordings) / f"mujoco_{name}.npz"
        if not path.exists():
            print(f"| {name} | (no log {path}) |", flush=True)
            continue
        rec = rec_io.load(path)
        truth = rec.meta["truth_identification"]
        gain, _ = lateral_gain_of(rec.geometry)
        for T, start, win in ms.windows(rec, [args.window]):
            win = win.replace(pose=None, geometry={**win.geometry, "lateral_gain": gain})
            w = window_widths(win, truth)
            f = lambda x: " / ".join(f"{100 * v:.2f}" for v in x)
            ratio = w["cluster"] / w["crb"]
            print(f"| {name} | {start:g}-{start + T:g} s | {f(w['error'])} | {f(w['cluster'])} | {f(w['white'])} | "
                  f"{f(w['crb'])} | {ratio[0]:.0f}, {ratio[1]:.0f} | {w['variance_factor']:.3g} | {w['lag1']:.2f} |",
                  flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
