"""Compiled per-segment residuals and Jacobian assembly by forward mode.

:func:`_blocks` gives each segment's normal-equation blocks ``J^T J``,
``J^T r``, its cost, end state and end-state Jacobian, from ``jax.jvp`` pushed
along the few parameter and state directions that enter the dynamics (the
columns of the initial wheel angles and position are the weights: the motion
depends on them additively); :func:`_torque_blocks` how white torque noise
moves the right-hand side; :func:`_residuals` the residuals alone.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from .simulate import _segments
from .states import _additive, _n_state

# XLA's CPU compiler spends most of a fit's compile time generating code for the
# rollout's fused kernels; its older loop emitters do the same work in about 60 %
# of the time and give the same kernels' speed (the results agree to 1e-12).
_CPU_COMPILER_OPTIONS = {"xla_cpu_use_fusion_emitters": False}


def _jit(fn=None, *, static_argnames=()):
    """``jax.jit`` compiled with :data:`_CPU_COMPILER_OPTIONS` on the CPU backend
    (plain ``jax.jit`` elsewhere, or where this XLA does not know the options)."""
    if fn is None:
        return functools.partial(_jit, static_argnames=static_argnames)
    plain = jax.jit(fn, static_argnames=static_argnames)
    quick = jax.jit(fn, static_argnames=static_argnames, compiler_options=_CPU_COMPILER_OPTIONS)
    state = {"options": True}

    @functools.wraps(fn)
    def call(*args, **kwargs):
        if state["options"] and jax.default_backend() == "cpu":
            try:
                return quick(*args, **kwargs)
            except jax.errors.JaxRuntimeError as exc:
                if "compile option" not in str(exc):
                    raise
                state["options"] = False
        return plain(*args, **kwargs)

    return call


def _directions(p, S, model):
    """The forward-mode tangent directions of the block variables ``[theta, s_k]``
    (``P = p + ns``) that are not :func:`_additive`: one per log-parameter and one
    per state coordinate, that coordinate of every segment at once (segment
    ``k`` depends on its own initial state only, so one tangent gives every
    segment's column).

    Returns:
        ``computed`` (n,) those variables' indices among the ``P``, and the
        directions ``d_theta`` (n, p) and ``d_S`` (n, K, ns).
    """
    computed = np.setdiff1d(np.arange(p + S.shape[1]), p + _additive(model)[0])
    eye = jnp.eye(p + S.shape[1], dtype=S.dtype)[computed]
    return computed, eye[:, :p], jnp.broadcast_to(eye[:, None, p:], (len(computed),) + S.shape)


def _tangents(theta_free, S, model, fn):
    """``fn(theta, S) = (residuals (K, Ls, 15), end states (K, ns))`` and their
    derivatives along :func:`_directions` (tangent axis last).

    Returns:
        ``(r, end), (J_r, J_end), computed``.
    """
    computed, d_theta, d_S = _directions(theta_free.shape[0], S, model)
    out = jax.vmap(lambda a, b: jax.jvp(fn, (theta_free, S), (a, b)), out_axes=(None, -1))(d_theta, d_S)
    return out + (computed,)


def _full_residual_jacobian(Jc, computed, w, model, p):
    """The residuals' Jacobian (K, Ls, 11, P) with respect to ``[theta, s_k]``: the
    tangents ``Jc`` (K, Ls, 11, n) in the ``computed`` columns, and the
    :func:`_additive` coordinates' columns, the weights of their channels."""
    additive, channels = _additive(model)
    Jr = jnp.zeros(Jc.shape[:-1] + (p + _n_state(model),), Jc.dtype).at[..., computed].set(Jc)
    return Jr.at[:, :, channels, p + additive].set(w[:, :, channels].astype(Jc.dtype))


@_jit(static_argnames=("model", "method", "sign", "hold", "actuator"))
def _blocks(theta_free, lin, S, tau, y, w, geometry, dt, slope, *, model, method, sign, hold, actuator=None):
    """Per-segment normal-equation blocks by forward mode.

    Returns ``A`` (K, P, P), ``g`` (K, P), ``cost`` (K,), ``end`` (K, ns),
    ``J_end`` (K, ns, P) and the residuals (K, Ls, 15), with ``P = p + ns`` the
    (free physical, state) variables.
    """
    def f(th, s):
        return _segments(th, s, tau, y, w, geometry, dt, slope, model, method, sign, lin, hold, actuator)

    (r, end), (Jc, Jec), computed = _tangents(theta_free, S, model, f)
    p, (K, ns) = theta_free.shape[0], S.shape
    # the additive coordinates' columns are the weights of their channels: J_a[k, t, c_j, j] = w[k, t, c_j]
    additive, channels = _additive(model)
    wa = w[:, :, channels].astype(r.dtype)  # (K, Ls, n_a)
    cross = jnp.einsum("ktjp,ktj->kpj", Jc[:, :, channels], wa)  # (K, n_c, n_a)
    A = jnp.concatenate([
        jnp.concatenate([jnp.einsum("ktcp,ktcq->kpq", Jc, Jc), cross], axis=2),
        jnp.concatenate([jnp.swapaxes(cross, 1, 2), jax.vmap(jnp.diag)(jnp.sum(wa**2, axis=1))], axis=2),
    ], axis=1)
    g = jnp.concatenate([jnp.einsum("ktcp,ktc->kp", Jc, r), jnp.sum(wa * r[:, :, channels], axis=1)], axis=1)
    Je = jnp.concatenate([Jec, jnp.broadcast_to(jnp.eye(ns, dtype=end.dtype)[:, additive], (K, ns, len(additive)))],
                         axis=2)
    # from the order [computed, additive] to the variables' order [theta, s]
    back = np.argsort(np.concatenate([computed, p + additive]))
    A, g, Je = A[:, back][:, :, back], g[:, back], Je[:, :, back]
    return A, g, 0.5 * jnp.sum(r**2, axis=(1, 2)), end, Je, r


@_jit(static_argnames=("model", "method", "sign", "hold", "actuator"))
def _torque_blocks(theta_free, lin, S, tau, y, w, geometry, dt, slope, *, model, method, sign, hold, actuator=None):
    """Per-segment ``G G^T`` (K, P, P) with ``G = J^T dr/dtau`` (P, Ls*4): how white
    noise on the recorded torques moves the normal equations' right-hand side."""
    def f(th, s, tq):
        return _segments(th, s, tq, y, w, geometry, dt, slope, model, method, sign, lin, hold, actuator)[0]

    # one linearisation serves both the tangents along [theta, s] and, transposed, the cotangents on tau
    _, f_lin = jax.linearize(f, theta_free, S, tau)
    computed, d_theta, d_S = _directions(theta_free.shape[0], S, model)
    Jc = jax.vmap(lambda a, b: f_lin(a, b, jnp.zeros_like(tau)), out_axes=-1)(d_theta, d_S)
    Jr = _full_residual_jacobian(Jc, computed, w, model, theta_free.shape[0])  # (K, Ls, 11, P)
    transpose = jax.linear_transpose(lambda dtq: f_lin(jnp.zeros_like(theta_free), jnp.zeros_like(S), dtq), tau)
    G = jax.vmap(lambda ct: transpose(ct)[0])(jnp.moveaxis(Jr, -1, 0))  # (P, K, Ls, 4)
    return jnp.einsum("pkla,qkla->kpq", G, G)


@_jit(static_argnames=("model", "method", "sign", "hold", "actuator"))
def _input_gradients(theta_free, lin, S, tau, y, w, geometry, dt, slope, *, model, method, sign, hold, actuator):
    """For a recording simulated through its actuator (``tau`` = ``(micro, motor map)``, :func:`.simulate._segment`):
    ``G_a, G_b`` (P, K, Lm, 4), ``J^T dr/da`` and ``J^T dr/db`` of every segment, with ``a, b`` the actuator's input
    at each sub-step's start and end (:class:`.inputs.Micro`): how noise on the recorded input (torque, current,
    applied voltage) moves the normal equations' right-hand side, through the actuator's gain."""
    (h, a, b, out, end), mlin = tau

    def f(th, s, aa, bb):
        return _segments(th, s, ((h, aa, bb, out, end), mlin), y, w, geometry, dt, slope, model, method, sign, lin,
                         hold, actuator)[0]

    _, f_lin = jax.linearize(f, theta_free, S, a, b)
    computed, d_theta, d_S = _directions(theta_free.shape[0], S, model)
    za, zb = jnp.zeros_like(a), jnp.zeros_like(b)
    Jc = jax.vmap(lambda d1, d2: f_lin(d1, d2, za, zb), out_axes=-1)(d_theta, d_S)
    Jr = _full_residual_jacobian(Jc, computed, w, model, theta_free.shape[0])  # (K, Ls, 15, P)
    transpose = jax.linear_transpose(lambda da, db: f_lin(jnp.zeros_like(theta_free), jnp.zeros_like(S), da, db), a, b)
    return jax.vmap(transpose)(jnp.moveaxis(Jr, -1, 0))


@_jit(static_argnames=("model", "method", "sign", "hold", "actuator"))
def _input_vjp(theta_free, lin, S, tau, y, w, geometry, dt, slope, cot, *, model, method, sign, hold, actuator=None):
    """``(dr/du)^T cot``: how the recorded input moves the residuals' projection on one cotangent ``cot``
    (K, Ls, 15) (for the delay: the residuals' slope along its profile).

    Returns:
        a torque recording: (K, Ls, 4) like ``tau``; one simulated through its actuator: ``(g_a, g_b)``, each
        (K, Lm, 4) like the sub-steps' start and end inputs ``a, b`` (:class:`.inputs.Micro`).
    """
    if actuator is None:
        def f_tau(tq):
            return _segments(theta_free, S, tq, y, w, geometry, dt, slope, model, method, sign, lin, hold, actuator)[0]

        return jax.vjp(f_tau, tau)[1](cot)[0]
    (h, a, b, out, end), mlin = tau

    def f(aa, bb):
        return _segments(theta_free, S, ((h, aa, bb, out, end), mlin), y, w, geometry, dt, slope, model, method, sign,
                         lin, hold, actuator)[0]

    return jax.vjp(f, a, b)[1](cot)


def _on_samples(ga, gb, ia, ib, wa, wb):
    """Gradients with respect to the sub-steps' start and end inputs ``a, b`` summed onto the recorded samples
    they interpolate (:class:`.inputs.Sources`: ``a = (1 - wa) u[ia] + wa u[ia + 1]``, ``b`` likewise).

    Args:
        ga, gb: (M, ...) the gradients of M sub-steps' ``a`` and ``b``.
        ia, ib: (M,) the samples before each; wa, wb: (M,) the weights of the sample after.

    Returns:
        ``(samples, G)``: the (S,) sample indices with a non-zero weight, sorted, and (S, ...) their gradients.
    """
    idx = np.concatenate([ia, ia + 1, ib, ib + 1])
    wts = np.concatenate([1 - wa, wa, 1 - wb, wb])
    G = np.concatenate([ga, ga, gb, gb]) * wts.reshape((-1,) + (1,) * (ga.ndim - 1))
    keep = wts != 0
    samples, inv = np.unique(idx[keep], return_inverse=True)
    Gs = np.zeros((samples.size,) + ga.shape[1:])
    np.add.at(Gs, inv, G[keep])
    return samples, Gs


def _input_noise_blocks(Ga, Gb, sources, var, direction=None) -> np.ndarray:
    """Per-segment ``sum_s var G_s G_s^T`` (K, P, P) over the recorded input samples ``s``.

    Args:
        Ga, Gb: (P, K, Lm, 4) from :func:`_input_gradients`.
        sources: :class:`.inputs.Sources`, the samples feeding each sub-step's input.
        var: the noise variance of one input sample's channel (white, independent between samples).
        direction: ``None``: the 4 channels of a sample are independent (torques [N m], currents [A]);
            else (N, 4): one noise per sample along this direction (a duty log's supply voltage, read once
            for all wheels: the applied voltage ``u V`` moves by ``u dV``, ``direction`` = the duties).

    Returns:
        (K, P, P).
    """
    Ga, Gb = np.asarray(Ga), np.asarray(Gb)
    P, K = Ga.shape[:2]
    out = np.zeros((K, P, P))
    for k in range(K):
        uniq, Gs = _on_samples(np.moveaxis(Ga[:, k], 0, 1), np.moveaxis(Gb[:, k], 0, 1), sources.ia[k], sources.ib[k],
                               sources.wa[k], sources.wb[k])  # (S, P, 4)
        if direction is None:
            out[k] = var * np.einsum("spc,sqc->pq", Gs, Gs)
        else:
            g = np.einsum("spc,sc->sp", Gs, np.asarray(direction)[uniq])
            out[k] = var * g.T @ g
    return out


@_jit(static_argnames=("model", "method", "sign", "hold", "actuator"))
def _residuals(theta_free, lin, S, tau, y, w, geometry, dt, slope, *, model, method, sign, hold, actuator=None):
    """Weighted residuals (K, Ls, 15), end states (K, ns) and cost (K,) of all segments."""
    r, end = _segments(theta_free, S, tau, y, w, geometry, dt, slope, model, method, sign, lin, hold, actuator)
    return r, end, 0.5 * jnp.sum(r**2, axis=(1, 2))
