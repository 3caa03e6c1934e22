"""The optimisers: Levenberg-Marquardt on the normal equations (default), optax's L-BFGS or Adam.

Both minimise the same cost of :mod:`.normal_equations` over the flat
variable vector; LM moves only in :attr:`Coordinates.free_dirs` of the
log-parameters (and all initial states).

Why a hand-written LM and not ``optimistix.LevenbergMarquardt`` (with
lineax): on the same problem (``experiments/lm_comparison.py``, the demo
recording) optimistix reaches the same optimum (parameters equal to 2e-11)
in 47 steps against 7 iterations and takes 440-880 times as long warm
(65 times per iteration; 42 per iteration on a 30 s, 1 kHz log): it materialises the Jacobian with one tangent per
variable and factorises it by QR, where this loop needs a few tangents shared
by all segments and solves block-assembled normal equations with Marquardt's
scaling. See ``docs/performance.md``, "Output error's optimiser".
"""

from __future__ import annotations

import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from .normal_equations import _evaluate, _unpack
from .simulate import _segments


def _say(progress, msg):
    if progress:
        print(msg, file=sys.stderr, flush=True)


def _levenberg_marquardt(x0, recs, layout, opts, coords, S_ref, ev0=None):
    """Levenberg-Marquardt on the normal equations, restricted to the directions
    ``coords.free_dirs`` (p, r) of the log-parameters (orthonormal; the others are
    held at their start values) and all initial states."""
    p = layout.p
    x = np.array(x0)
    lam = 1e-3
    t0 = time.perf_counter()
    ev = _evaluate(*_unpack(x, recs, S_ref, p), recs, layout, opts, coords) if ev0 is None else ev0
    E_t = coords.free_dirs
    if E_t is None:
        E_t = np.eye(p)
    n_s = layout.n_var - p
    E = np.zeros((layout.n_var, E_t.shape[1] + n_s))
    E[:p, : E_t.shape[1]] = E_t
    E[p:, E_t.shape[1]:] = np.eye(n_s)
    trace = [dict(iteration=0, cost=ev.cost, time=0.0, lam=lam)]
    _say(opts.progress, f"[output-error lm] iter   0  cost {ev.cost:.6e}")
    converged, n_eval = False, 1
    # Trial points are evaluated with their normal equations (one compiled function, and an
    # accepted step needs no second evaluation) until a step is first rejected; from then on
    # by their cost alone (a rejected step then costs one rollout, not a Jacobian).
    trial_jacobian = True
    for it in range(1, opts.max_iter + 1):
        A, g = E.T @ ev.A @ E, E.T @ ev.g
        d = np.diag(A).copy()
        d = np.maximum(d, 1e-12 * max(d.max(), 1e-300))
        accepted = False
        for _ in range(30):
            step = E @ np.linalg.solve(A + lam * np.diag(d), -g)
            x_new = x + step
            trial = _evaluate(*_unpack(x_new, recs, S_ref, p), recs, layout, opts, coords,
                              with_jacobian=trial_jacobian)
            n_eval += 1
            if np.isfinite(trial.cost) and trial.cost <= ev.cost:
                accepted = True
                break
            lam *= 10.0
            trial_jacobian = False
        if not accepted:
            break
        old = ev.cost
        x = x_new
        lam = max(lam * 0.3, 1e-12)
        if trial.A is not None:
            ev = trial
        else:
            ev = _evaluate(*_unpack(x, recs, S_ref, p), recs, layout, opts, coords)
            n_eval += 1
        dt_ = time.perf_counter() - t0
        trace.append(dict(iteration=it, cost=ev.cost, time=dt_, lam=lam))
        _say(opts.progress, f"[output-error lm] iter {it:3d}  cost {ev.cost:.6e}  lambda {lam:.1e}  "
                               f"max|d theta| {np.max(np.abs(step[:p])) if p else 0:.2e}  {dt_:.1f} s")
        small_step = p == 0 or np.max(np.abs(step[:p])) < opts.xtol
        if ev.cost <= 1e-300 or small_step or (old - ev.cost) <= opts.ftol * old:
            converged = True
            break
    return x, ev, trace, converged, n_eval


def _total_cost_fn(recs, opts, coords):
    """The cost as a jax function of the flat variable vector (for optax)."""
    p = coords.p
    st = opts.static()
    masks = [jnp.asarray(r.free_state) for r in recs]

    def cost(x, S_ref):
        theta = x[:p]
        total = 0.0
        k = p
        for r, S0, m in zip(recs, S_ref, masks):
            K, nf = S0.shape[0], int(r.free_state.sum())
            S = S0.at[:, np.flatnonzero(r.free_state)].set(x[k : k + K * nf].reshape(K, nf))
            k += K * nf
            res, end = _segments(theta, S, r.tau, r.y, r.w, r.geometry, r.dt, opts.slope, st["model"],
                                 st["method"], st["sign"], coords.lin, st["hold"], r.actuator)
            total = total + 0.5 * jnp.sum(res**2) + 0.5 * jnp.sum((r.wc * (end[:-1] - S[1:])) ** 2)
        return total

    return cost


def _optax_fit(x0, recs, layout, opts, coords, S_ref):
    import optax

    p = layout.p
    ev0 = _evaluate(*_unpack(x0, recs, S_ref, p), recs, layout, opts, coords)
    scale = np.sqrt(np.maximum(np.diag(ev0.A), 1e-12 * np.max(np.diag(ev0.A))))  # Jacobi preconditioner
    cost_x = _total_cost_fn(recs, opts, coords)
    S_ref_j = [jnp.asarray(S) for S in S_ref]
    x0j, scale_j = jnp.asarray(x0), jnp.asarray(scale)

    def f(u):  # u: scaled offsets
        return cost_x(x0j + u / scale_j, S_ref_j)

    if opts.optimizer == "lbfgs":
        opt = optax.lbfgs()
        vg = optax.value_and_grad_from_state(f)

        @jax.jit
        def step(u, state):
            value, grad = vg(u, state=state)
            updates, state = opt.update(grad, state, u, value=value, grad=grad, value_fn=f)
            return optax.apply_updates(u, updates), state, value
    else:
        opt = optax.adam(opts.learning_rate)
        vg = jax.value_and_grad(f)

        @jax.jit
        def step(u, state):
            value, grad = vg(u)
            updates, state = opt.update(grad, state, u)
            return optax.apply_updates(u, updates), state, value

    u = jnp.zeros_like(x0j)
    state = opt.init(u)
    t0 = time.perf_counter()
    trace = [dict(iteration=0, cost=ev0.cost, time=0.0)]
    _say(opts.progress, f"[output-error {opts.optimizer}] iter   0  cost {ev0.cost:.6e}")
    converged, prev = False, ev0.cost
    for it in range(1, opts.max_iter + 1):
        u_new, state, value = step(u, state)
        value = float(value)  # cost at u (before this update)
        dt_ = time.perf_counter() - t0
        if it > 1:
            trace.append(dict(iteration=it - 1, cost=value, time=dt_))
            _say(opts.progress, f"[output-error {opts.optimizer}] iter {it - 1:3d}  cost {value:.6e}  {dt_:.1f} s")
        if not np.all(np.isfinite(np.asarray(u_new))):
            break
        du = np.max(np.abs(np.asarray(u_new - u))) if it > 1 else np.inf
        u = u_new
        if it > 2 and (abs(prev - value) <= opts.ftol * max(prev, 1e-300) and du < 1e-8):
            converged = True
            break
        prev = value
    x = np.asarray(x0j + u / scale_j)
    ev = _evaluate(*_unpack(x, recs, S_ref, p), recs, layout, opts, coords)
    return x, ev, trace, converged, len(trace)
