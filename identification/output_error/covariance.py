"""Uncertainty at the optimum: the log-parameters' covariance and the per-group residual statistics.

:func:`_covariance`: the Gauss-Newton information with the initial states
marginalised, projected on the free directions; the model-based covariance
(Cramer-Rao bound times the variance factor, or the torque-noise sandwich) and,
with enough segments, the cluster-robust sandwich over the segments.
:func:`_group_statistics`: RMS, variance factor and lag-1 autocorrelation per
motion group.
"""

from __future__ import annotations

import math

import numpy as np

from .normal_equations import _torque_information, _unpack
from .parameterisation import INFO_RTOL, _marginal_information
from .states import _GROUPS


def _surrogate_jacobian(F):
    """A (p, p) matrix ``B`` with ``B^T B = F`` (for the SVD-based helpers)."""
    e, V = np.linalg.eigh(F)
    return np.sqrt(np.clip(e, 0.0, None))[:, None] * V.T


def _normal_pinv(ev, layout, coords):
    """The pieces of the covariance at ``ev`` on the free directions ``coords.free_dirs``.

    Returns:
        ``(cond, crb, proj, Efull, A_pinv)``: the conditioning of the free directions' information
        (initial states marginalised), its pseudo-inverse (the Cramer-Rao bound at unit noise), the
        projection (p, p) on its determined subspace, the projection (n_var, n_var) of all variables on
        the free ones and the Jacobi-scaled generalised inverse (n_var, n_var) of the normal matrix.
    """
    from .. import uncertainty as unc

    p = layout.p
    E = coords.free_dirs
    Pi = np.eye(p) if E is None else E @ E.T
    Er = np.eye(p) if E is None else E
    # B (r, p) with B^T B the information on the free directions: exactly rank <= r
    B = _surrogate_jacobian(Er.T @ _marginal_information(ev.A, p) @ Er) @ Er.T
    free_names = coords.names or tuple(f"z{j}" for j in range(p))
    cond = unc.conditioning(B, names=free_names, scale=np.ones(p), rtol=math.sqrt(INFO_RTOL))
    crb, _ = unc.information_pinv(B, cond=cond)
    R = cond.row_space
    Dn = cond.column_scale
    proj = (Dn[:, None] * (R @ R.T)) / Dn[None, :]
    # generalised inverse of the full normal matrix (Jacobi-scaled), for the sandwiches
    Afull = ev.A.copy()
    Efull = np.eye(layout.n_var)
    Efull[:p, :p] = Pi
    Afull = Efull @ Afull @ Efull
    diag = np.diag(Afull)
    # a variable with (next to) no information, e.g. a held loss coefficient driven to 0, is left out of
    # the scaling (its row of rounding noise would otherwise be scaled to infinity)
    empty = diag <= 1e-25 * max(float(diag.max()), np.finfo(float).tiny)
    dA = np.where(empty, 1.0, np.sqrt(np.maximum(diag, np.finfo(float).tiny)))
    As = 0.5 * (Afull + Afull.T) / dA[:, None] / dA[None, :]
    As[empty, :] = 0.0
    As[:, empty] = 0.0
    e, V = np.linalg.eigh(As)
    keep = e > 1e-13 * e.max()
    A_pinv = ((V[:, keep] / e[keep]) @ V[:, keep].T) / dA[:, None] / dA[None, :]
    return cond, crb, proj, Efull, A_pinv


def _covariance(ev, recs, layout, opts, coords, x, S_ref, dof, torque=True):
    """Covariance of the log-parameters at the optimum ``ev``.

    The information of the log-parameters (initial states marginalised) is
    projected on the free directions ``coords.free_dirs`` (held directions
    carry none). The model-based covariance is the Cramer-Rao bound at the
    given noise levels times the variance factor ``2 cost / dof`` (or, with
    the torque noise known, the torque sandwich); with at least
    :data:`~identification.uncertainty.MIN_CLUSTERS` segments the reported
    covariance is the cluster-robust sandwich over the segments
    ``A^+ (sum_k g_k g_k^T) A^+`` (``g_k`` the segment's gradient), taken
    at least as large as the model-based one in every direction
    (:func:`identification.uncertainty.at_least`).

    Returns:
        ``(cov_log, kind, crb, cond, sigma2, n_clusters)``.
    """
    from .. import uncertainty as unc

    p = layout.p
    z, S_fit = _unpack(x, recs, S_ref, p)
    cond, crb, proj, Efull, A_pinv = _normal_pinv(ev, layout, coords)
    sigma2 = 2.0 * ev.cost / dof
    torque_known = torque and all(r.torque_var > 0 for r in recs)
    if torque_known:
        Bm = _torque_information(z, S_fit, recs, layout, opts, coords)
        full = A_pinv + A_pinv @ Bm @ A_pinv
        cov_model = proj @ (0.5 * (full[:p, :p] + full[:p, :p].T)) @ proj.T
        kind = "sandwich (sensor noise + input noise as process noise)"
    else:
        cov_model = sigma2 * crb
        kind = "Gauss-Newton, scaled by the a-posteriori variance factor"
    G = 0 if ev.scores is None else ev.scores.shape[0]
    if G >= unc.MIN_CLUSTERS:
        Sc = ev.scores @ Efull.T
        robust = unc.cluster_robust(A_pinv, Sc)[:p, :p]
        robust = proj @ robust @ proj.T
        cov = unc.at_least(robust, cov_model, cond)
        kind = f"cluster-robust sandwich over {G} segments (at least the {kind.split(' (')[0].lower()})"
    else:
        cov = cov_model
    return cov, kind, crb, cond, sigma2, G


def _constant_sensitivity(ev, dgrad, layout, coords) -> np.ndarray:
    """``dz/dc`` (p,) of the log-parameters at the optimum ``ev`` to a model constant ``c``.

    The implicit function theorem: at the optimum the gradient ``g(x, c) = J^T r``
    of the cost is 0 in the free directions, so ``dx/dc = -A^+ dg/dc`` with ``A``
    the Gauss-Newton normal matrix on the free variables (initial states
    included: they move with ``c`` too), projected on the determined subspace
    of the log-parameters (held directions do not move).

    Args:
        ev: the evaluation at the optimum (with its normal matrix).
        dgrad: (n_var,) ``dg/dc``, the change of the cost's gradient per unit of ``c``.
        layout, coords: the fit's variable layout and coordinates.

    Returns:
        (p,) ``dz/dc``.
    """
    _, _, proj, Efull, A_pinv = _normal_pinv(ev, layout, coords)
    dx = -A_pinv @ (Efull @ np.asarray(dgrad, dtype=np.float64))
    return proj @ dx[: layout.p]


def _group_statistics(ev, recs, dof_share):
    """Per motion group: unweighted RMS, relative RMS, variance factor (mean squared weighted residual,
    per degree of freedom) and the lag-1 autocorrelation of the residuals."""
    out = {}
    for name, sl in _GROUPS.items():
        se = sy = sw = 0.0
        n = 0
        num = den = 0.0
        for r, res in zip(recs, ev.residuals):
            w = r.w[..., sl]
            m = w > 0
            if not m.any():
                continue
            e = np.where(m, res[..., sl] / np.where(m, w, 1.0), 0.0)
            se += float(np.sum(e[m] ** 2))
            sy += float(np.sum(r.y[..., sl][m] ** 2))
            sw += float(np.sum(res[..., sl][m] ** 2))
            n += int(m.sum())
            # lag 1 within each segment (K, Ls, c)
            ee = np.where(m, res[..., sl], np.nan)
            ee = ee - np.nanmean(ee, axis=1, keepdims=True)
            prod = ee[:, 1:] * ee[:, :-1]
            num += float(np.nansum(prod))
            den += float(np.nansum(ee**2))
        if n:
            rms = math.sqrt(se / n)
            out[name] = {
                "rms": rms,
                "relative_rms": rms / math.sqrt(sy / n) if sy > 0 else math.nan,
                "relative": rms / math.sqrt(sy / n) if sy > 0 else math.nan,
                "n": n,
                "variance_factor": sw / max(n * (1.0 - dof_share), 1.0),
                "lag1_autocorrelation": num / den if den > 0 else math.nan,
            }
    return out
