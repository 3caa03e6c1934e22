"""Output error's Levenberg-Marquardt: the hand-written loop against optimistix's (with lineax).

    python experiments/lm_comparison.py            # the demo recording and a 30 s, 1 kHz log
    python experiments/lm_comparison.py --quick    # the demo recording only

Both solve the same problem, the one :func:`identification.output_error.fit_output_error`
solves at its default settings (rigid model, start from least squares, one
shooting segment per second, the undetermined directions held): the
weighted residuals of every segment and the continuity residuals between
segments, over the free log-parameter directions and the segments' free
initial states.

* **hand**: :func:`identification.output_error.optimiser._levenberg_marquardt`,
  the default: normal equations assembled from per-segment blocks by forward
  mode along the ``p + ns - 6`` directions that enter the dynamics (one
  tangent per state coordinate serves every segment; the initial angles'
  and position's columns are the weights), Marquardt's diagonal scaling.
* **optimistix**: ``optimistix.least_squares`` with
  ``optimistix.LevenbergMarquardt`` (its default linear solver, ``lineax.QR``,
  on the Jacobian that forward mode materialises: one tangent per variable)
  on the same residual function, the variables Jacobi-scaled once at the
  start (``lambda I`` damping in scaled variables is Marquardt's scaling frozen
  at the start), the whole solve compiled into one XLA loop.

Each is run twice on each recording; the second (warm, compiled) call is
timed. Printed: iterations, final cost, the largest relative difference of
``m_pc, I_pc, I_k, f`` between the two, warm and first-call wall times, and
the ratios optimistix / hand (whole solve, and per iteration) measured in the same run. The numbers are in
``docs/performance.md`` ("Output error's optimiser").
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time

import numpy as np


def problem(rec, model="rigid"):
    """The output-error problem of ``rec`` as :func:`fit_output_error` sets it up (defaults).

    Returns:
        dict with ``recs`` (prepared recordings), ``layout``, ``opts``, ``coords`` (held
        directions set), ``S_ref``, ``x0`` (the start), ``ev0`` (its normal equations).
    """
    from identification.output_error import data, normal_equations as ne, parameterisation as par
    from identification.output_error.options import OutputErrorOptions

    start, source = par._default_init([rec], model, {})
    geometry = data._geometry(rec, 0)
    geometry0 = dict(zip(data.GEOMETRY, geometry))
    names, M, c, z0 = par._coordinates(model, {}, start, geometry0)
    ref = par._robot(geometry, np.array(M @ np.exp(z0) + c))
    hold = data._resolve_hold([rec], "auto")
    recs = [data._prepare(rec, 0, model, None, None, ref, None, hold)]
    opts = OutputErrorOptions(model=model, hold=hold)
    coords = par.Coordinates(names, M, c)
    layout = ne._layout(recs, coords.p)
    S_ref = [r.S0 for r in recs]
    x0 = ne._pack(z0, S_ref, recs)
    ev0 = ne._evaluate(*ne._unpack(x0, recs, S_ref, layout.p), recs, layout, opts, coords)
    n_obs = sum(r.n_obs for r in recs) + sum(int(r.free_state.sum()) * (r.S0.shape[0] - 1) for r in recs)
    dof = max(n_obs - layout.n_var, 1)
    structural, _ = par._structural_holds(model, [rec], M, c, z0, geometry0)
    s2 = 2.0 * ev0.cost / dof if source.startswith("least squares") else 1.0
    held = par._weak_directions(ev0, layout.p, s2, structural)
    coords = dataclasses.replace(coords, free_dirs=par._complement(held, layout.p))
    return dict(recs=recs, layout=layout, opts=opts, coords=coords, S_ref=S_ref, x0=x0, ev0=ev0, n_res=n_obs)


def _physical(x, pr):
    q = pr["coords"].M @ np.exp(np.asarray(x)[: pr["layout"].p]) + pr["coords"].c
    return np.array([q[0], q[1], q[2], q[3] / q[0]])


def hand(pr):
    """The hand-written LM from the start; returns ``(x, cost, iterations, wall_s)``."""
    from identification.output_error.optimiser import _levenberg_marquardt

    t = time.perf_counter()
    x, ev, trace, converged, n_eval = _levenberg_marquardt(pr["x0"], pr["recs"], pr["layout"], pr["opts"],
                                                           pr["coords"], pr["S_ref"], pr["ev0"])
    return np.asarray(x), float(ev.cost), len(trace) - 1, time.perf_counter() - t


def _free_basis(pr):
    """(n_var, r + n_s): the free log-parameter directions and every free initial state."""
    p, n = pr["layout"].p, pr["layout"].n_var
    Et = pr["coords"].free_dirs
    E = np.zeros((n, Et.shape[1] + n - p))
    E[:p, : Et.shape[1]] = Et
    E[p:, Et.shape[1]:] = np.eye(n - p)
    return E


def optimistix_solver(pr, rtol=1e-10, atol=1e-10, max_steps=100):
    """A compiled ``u0 -> (x, num_steps)`` running optimistix's LM on the problem (scaled variables ``u``)."""
    import jax
    import jax.numpy as jnp
    import optimistix as optx

    from identification.output_error.simulate import _segments

    recs, opts, coords, S_ref = pr["recs"], pr["opts"], pr["coords"], pr["S_ref"]
    p = pr["layout"].p
    E = _free_basis(pr)
    A0 = E.T @ pr["ev0"].A @ E
    D = np.sqrt(np.maximum(np.diag(A0), 1e-12 * np.max(np.diag(A0))))
    Ej, Dj, x0 = jnp.asarray(E), jnp.asarray(D), jnp.asarray(pr["x0"])
    st = opts.static()
    S_j = [jnp.asarray(S) for S in S_ref]

    def x_of(u):
        return x0 + Ej @ (u / Dj)

    def residuals(u, args):
        x = x_of(u)
        parts, k = [], p
        for r, S0 in zip(recs, S_j):
            K, nf = S0.shape[0], int(r.free_state.sum())
            S = S0.at[:, np.flatnonzero(r.free_state)].set(x[k: k + K * nf].reshape(K, nf))
            k += K * nf
            res, end = _segments(x[:p], S, r.tau, r.y, r.w, r.geometry, r.dt, opts.slope, st["model"], st["method"],
                                 st["sign"], coords.lin, st["hold"])
            parts += [res.reshape(-1), (r.wc * (end[:-1] - S[1:])).reshape(-1)]
        return jnp.concatenate(parts)

    solver = optx.LevenbergMarquardt(rtol=rtol, atol=atol)

    @jax.jit
    def solve(u0):
        sol = optx.least_squares(residuals, solver, u0, max_steps=max_steps, throw=False)
        return x_of(sol.value), sol.stats["num_steps"], sol.result == optx.RESULTS.successful

    return solve, E.shape[1]


def compare(rec, name, model="rigid", optimistix_steps=100) -> dict:
    """Both optimisers on ``rec``, each twice (the second timed); one row of the table.

    ``optimistix_steps`` caps optimistix's steps (``max_steps``): below its need, only the
    time per step is compared (``ratio_per_step``), not the whole solve."""
    import jax.numpy as jnp

    from identification.output_error import normal_equations as ne

    pr = problem(rec, model)
    row = dict(recording=name, samples=int(rec.n), variables=int(pr["layout"].n_var), residuals=int(pr["n_res"]))
    first = hand(pr)
    x_h, cost_h, it_h, wall_h = hand(pr)
    row.update(hand_first_s=first[3], hand_warm_s=wall_h, hand_iterations=it_h, hand_cost=cost_h)
    t = time.perf_counter()
    solve, n_free = optimistix_solver(pr, max_steps=optimistix_steps)
    u0 = jnp.zeros(n_free)
    out = solve(u0)
    out[0].block_until_ready()
    row["optimistix_first_s"] = time.perf_counter() - t
    t = time.perf_counter()
    x_o, steps, ok = solve(u0)
    x_o.block_until_ready()
    row["optimistix_warm_s"] = time.perf_counter() - t
    x_o = np.asarray(x_o)
    ev = ne._evaluate(*ne._unpack(x_o, pr["recs"], pr["S_ref"], pr["layout"].p), pr["recs"], pr["layout"], pr["opts"],
                      pr["coords"], with_jacobian=False)
    row.update(optimistix_steps=int(steps), optimistix_converged=bool(ok), optimistix_cost=float(ev.cost),
               start_cost=float(pr["ev0"].cost))
    ph, po = _physical(x_h, pr), _physical(x_o, pr)
    row["max_rel_diff_physical"] = float(np.max(np.abs(po - ph) / np.abs(ph)))
    row["optimistix_capped"] = int(steps) >= optimistix_steps and not ok
    row["ratio_warm"] = row["optimistix_warm_s"] / row["hand_warm_s"]
    row["hand_s_per_iteration"] = row["hand_warm_s"] / max(it_h, 1)
    row["optimistix_s_per_step"] = row["optimistix_warm_s"] / max(int(steps), 1)
    row["ratio_per_step"] = row["optimistix_s_per_step"] / row["hand_s_per_iteration"]
    return row


def table(rows) -> str:
    head = ("| recording | samples | variables | hand: iterations, cost, warm [s] | optimistix: steps, cost, warm [s] "
            "| max rel. diff. of m_pc, I_pc, I_k, f | first call hand / optimistix [s] "
            "| warm ratio optimistix / hand: solve, per iteration |")
    lines = [head, "|" + "---|" * 8]
    for r in rows:
        lines.append(
            f"| {r['recording']} | {r['samples']} | {r['variables']} | {r['hand_iterations']}, {r['hand_cost']:.6e}, "
            f"{r['hand_warm_s']:.2f} | {r['optimistix_steps']}"
            f"{' (capped)' if r['optimistix_capped'] else '' if r['optimistix_converged'] else ' (not converged)'},"
            f" {r['optimistix_cost']:.6e}, {r['optimistix_warm_s']:.2f} | "
            f"{'(capped)' if r['optimistix_capped'] else format(r['max_rel_diff_physical'], '.1e')} | "
            f"{r['hand_first_s']:.1f} / {r['optimistix_first_s']:.1f} | "
            f"{'-' if r['optimistix_capped'] else format(r['ratio_warm'], '.0f')}, {r['ratio_per_step']:.0f} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    import jax

    jax.config.update("jax_enable_x64", True)
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="the demo recording only")
    ap.add_argument("--json", default=None, help="also write the rows to this JSON file")
    ap.add_argument("--long-steps", type=int, default=3,
                    help="optimistix's step cap on the 30 s log (default 3: its time per step; a full solve "
                         "there takes hours on 2 cores)")
    args = ap.parse_args(argv)

    import warnings

    from mecjax.cli.demo import demo_recording_path
    from mecjax.params import RobotParams
    from mecjax.recording import load
    from mecjax.sensors import SensorNoise
    from mecjax.simulation import simulate_excitation

    warnings.simplefilter("ignore")  # the stability and float warnings are not what is measured here
    cases = [("demo (12 s, 250 Hz, phi)", load(demo_recording_path()), 100)]
    if not args.quick:
        noise = SensorNoise(torque_sd_rel=0.02, encoder_counts=4096)
        cases.append(("30 s, 1 kHz, 2 % torque noise", simulate_excitation(RobotParams.paper(), dt=1e-3, noise=noise,
                                                                            seed=1), args.long_steps))
    rows = []
    for name, rec, steps in cases:
        rows.append(compare(rec, name, optimistix_steps=steps))
        print(json.dumps(rows[-1]), file=sys.stderr, flush=True)
    print(table(rows))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
