"""The normal equations over all recordings and segments.

The variables are ``[z (p), free initial states of every segment]``
(:class:`_Layout`, :func:`_pack`, :func:`_unpack`); :func:`_evaluate` sums the
per-segment blocks of :mod:`.jacobian` and the continuity penalties between
consecutive segments into ``A = J^T J``, ``g = J^T r`` and the cost, and keeps
each segment's gradient (its score, for the cluster-robust covariance).
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from .jacobian import (_blocks, _input_gradients, _input_noise_blocks, _input_vjp, _on_samples, _residuals,
                       _torque_blocks)


class _Layout(NamedTuple):
    p: int  # free physical parameters
    offsets: tuple  # per recording, index of its first state variable
    index: tuple  # per recording, (K, n_free_state) variable indices of its free states
    n_var: int


def _layout(recs, p) -> _Layout:
    offsets, index, k = [], [], p
    for r in recs:
        nf = int(r.free_state.sum())
        K = r.S0.shape[0]
        offsets.append(k)
        index.append(k + np.arange(K * nf).reshape(K, nf))
        k += K * nf
    return _Layout(p, tuple(offsets), tuple(index), k)


def _pack(theta_free, S_list, recs) -> np.ndarray:
    parts = [np.asarray(theta_free)]
    for S, r in zip(S_list, recs):
        parts.append(np.asarray(S)[:, r.free_state].reshape(-1))
    return np.concatenate(parts)


def _unpack(x, recs, S_ref, p):
    theta = np.asarray(x[:p])
    S_list, k = [], p
    for S, r in zip(S_ref, recs):
        K, nf = S.shape[0], int(r.free_state.sum())
        S = np.array(S)
        S[:, r.free_state] = x[k : k + K * nf].reshape(K, nf)
        S_list.append(S)
        k += K * nf
    return theta, S_list


class _Eval(NamedTuple):
    cost: float
    A: np.ndarray | None
    g: np.ndarray | None
    residuals: list  # per recording, the weighted residuals (K, Ls, 15)
    scores: np.ndarray | None = None  # (segments, n_var) each segment's gradient J_k^T r_k (continuity included)
    segment_costs: np.ndarray | None = None  # (segments,) each segment's cost (with its continuity to the next)


def _continuity(end, S, r):
    """Continuity residuals (K-1, ns): ``wc * (end_j - s_j+1)``."""
    return r.wc * (end[:-1] - S[1:])


def _evaluate(theta_free, S_list, recs, layout, opts, coords, with_jacobian=True) -> _Eval:
    """The cost at ``(theta_free, S_list)``, with the normal equations ``A``, ``g``
    of all recordings and segments unless ``with_jacobian`` is false."""
    p, n = layout.p, layout.n_var
    A = np.zeros((n, n)) if with_jacobian else None
    g = np.zeros(n) if with_jacobian else None
    cost, residuals = 0.0, []
    scores, seg_costs = [], []
    th = jnp.asarray(theta_free)
    for r, S, idx in zip(recs, S_list, layout.index):
        args = (th, coords.lin, jnp.asarray(S), r.tau, r.y, r.w, r.geometry, r.dt, opts.slope)
        if not with_jacobian:
            res, end, ck = (np.asarray(a) for a in _residuals(*args, **opts.static(), actuator=r.actuator))
            residuals.append(res)
            cc = 0.5 * np.sum(_continuity(end, S, r) ** 2, axis=1)
            cost += float(np.sum(ck)) + float(np.sum(cc))
            seg_costs.append(np.asarray(ck, dtype=np.float64) + np.append(cc, 0.0))
            continue
        Ak, gk, ck, end, Je, res = (np.asarray(a) for a in _blocks(*args, **opts.static(), actuator=r.actuator))
        residuals.append(res)
        fs = r.free_state
        cols = np.concatenate([np.arange(p), p + np.flatnonzero(fs)])  # block columns that are free
        K = S.shape[0]
        first = len(scores)
        for k in range(K):
            vi = np.concatenate([np.arange(p), idx[k]])
            A[np.ix_(vi, vi)] += Ak[k][np.ix_(cols, cols)]
            g[vi] += gk[k][cols]
            sc = np.zeros(n)
            sc[vi] = gk[k][cols]
            scores.append(sc)
        cost += float(np.sum(ck))
        # continuity between segment k (its theta and state) and the next state
        c = _continuity(end, S, r)
        cost += 0.5 * float(np.sum(c**2))
        seg_costs.append(np.asarray(ck, dtype=np.float64) + np.append(0.5 * np.sum(c**2, axis=1), 0.0))
        for k in range(K - 1):
            Jc_own = (r.wc[:, None] * Je[k])[fs][:, cols]  # (nf, p + nf)
            Jc_next = -np.diag(r.wc)[fs][:, fs]  # (nf, nf)
            ck_ = c[k][fs]
            vi = np.concatenate([np.arange(p), idx[k]])
            vj = idx[k + 1]
            A[np.ix_(vi, vi)] += Jc_own.T @ Jc_own
            A[np.ix_(vj, vj)] += Jc_next.T @ Jc_next
            cross = Jc_own.T @ Jc_next
            A[np.ix_(vi, vj)] += cross
            A[np.ix_(vj, vi)] += cross.T
            g[vi] += Jc_own.T @ ck_
            g[vj] += Jc_next.T @ ck_
            scores[first + k][vi] += Jc_own.T @ ck_
            scores[first + k][vj] += Jc_next.T @ ck_
    return _Eval(cost, A, g, residuals, np.array(scores) if with_jacobian else None, np.concatenate(seg_costs))


def _torque_information(theta_free, S_list, recs, layout, opts, coords) -> np.ndarray:
    """``sum_k var G_k G_k^T`` over all segments, in the global variable layout: the recorded input's noise
    (variance ``r.torque_var``) moving the right-hand side, the torques directly or, for a recording simulated
    through its actuator, the torque, current or applied voltage samples through the actuator
    (:func:`.jacobian._input_noise_blocks`); the continuity residuals' dependence on the input is neglected."""
    p, n = layout.p, layout.n_var
    Bm = np.zeros((n, n))
    for r, S, idx in zip(recs, S_list, layout.index):
        args = (jnp.asarray(theta_free), coords.lin, jnp.asarray(S), r.tau, r.y, r.w, r.geometry, r.dt, opts.slope)
        if r.actuator is None:
            blocks = np.asarray(_torque_blocks(*args, **opts.static(), actuator=None)) * r.torque_var
        else:  # the recorded input (torque, current, voltage) through the actuator in the loop
            Ga, Gb = _input_gradients(*args, **opts.static(), actuator=r.actuator)
            sources, direction = r.input_noise
            blocks = _input_noise_blocks(Ga, Gb, sources, r.torque_var, direction)
        cols = np.concatenate([np.arange(p), p + np.flatnonzero(r.free_state)])
        for k in range(S.shape[0]):
            vi = np.concatenate([np.arange(p), idx[k]])
            Bm[np.ix_(vi, vi)] += blocks[k][np.ix_(cols, cols)]
    return Bm



def _input_sample_gradients(theta_free, S_list, recs, opts, coords, cotangents) -> list:
    """``(dr/du_s)^T c`` for every recorded input sample ``u_s`` of every recording: how each sample moves the
    residuals' projection on the cotangent ``c`` (one (K, Ls, 15) array per recording).

    Returns:
        per recording: (N, 4) for a torque or current recording (N samples, 4 channels), (N,) along a duty
        log's supply-voltage direction (one reading for all wheels: the applied voltage ``u V`` moves by
        ``u dV``); a torque recording without an actuator: (K, Ls, 4), its segments' samples.
    """
    out = []
    th = jnp.asarray(theta_free)
    for r, S, cot in zip(recs, S_list, cotangents):
        args = (th, coords.lin, jnp.asarray(S), r.tau, r.y, r.w, r.geometry, r.dt, opts.slope, jnp.asarray(cot))
        if r.actuator is None:
            out.append(np.asarray(_input_vjp(*args, **opts.static(), actuator=None)))
            continue
        ga, gb = (np.asarray(g) for g in _input_vjp(*args, **opts.static(), actuator=r.actuator))
        src, direction = r.input_noise
        n = int(max(src.ia.max(), src.ib.max())) + 1  # the samples the sub-steps take (padding: the last)
        samples, gs = _on_samples(ga.reshape(-1, 4), gb.reshape(-1, 4), src.ia.ravel(), src.ib.ravel(),
                                  src.wa.ravel(), src.wb.ravel())  # (w = 0 past the last sample)
        g = np.zeros((n, 4))
        g[samples] = gs
        if direction is not None:
            d = np.asarray(direction, dtype=np.float64)
            g = np.einsum("sc,sc->s", np.pad(g, ((0, d.shape[0] - n), (0, 0))), d)
        out.append(g)
    return out


def _input_score_variance(theta_free, S_list, recs, opts, coords, cotangents):
    """``sum_s var (c^T dr/du_s)^2`` over every recorded input sample ``u_s`` (channel by channel, or along a
    duty log's supply-voltage direction) of every recording (:func:`_input_sample_gradients`): the variance
    that white noise on the recorded input (variance ``r.torque_var``, as :func:`_torque_information`) gives
    the projection of the residuals on the cotangents ``c``; ``None`` unless every recording's input noise is
    known. The continuity residuals' dependence on the input is neglected, as in :func:`_torque_information`.
    """
    if not recs or not all(r.torque_var > 0 for r in recs):
        return None
    grads = _input_sample_gradients(theta_free, S_list, recs, opts, coords, cotangents)
    return float(sum(r.torque_var * np.sum(g**2) for r, g in zip(recs, grads)))
