"""Uncertainty of a fitted parameter vector from its residual Jacobian.

Both estimators end with a residual vector ``r(z)`` (torque errors for least
squares, motion errors for output error) and its Jacobian ``A = dr/dz`` at the
optimum (for least squares ``A`` is the regressor). With independent Gaussian
errors of variance ``sigma^2 / w_i`` on row ``i`` the Fisher information is

    F = A^T W A / sigma^2,        W = diag(w),

and the Gauss-Newton covariance of the estimate is ``F^-1``. This is also the
Cramer-Rao bound when ``sigma`` is the true noise level
(:func:`cramer_rao_bound`); with ``sigma`` unknown it is estimated from the
weighted residuals, ``sigma^2 = r^T W r / (n - rank)`` (:func:`noise_variance`).

Conditioning is judged on the column-scaled matrix ``A D`` with
``D = diag(1 / ||A_j||)`` (each column of unit norm), which makes the rank and
condition number independent of the parameters' units. A column whose norm
is negligible (below ``zero_tol`` times the largest after scaling each column
by ``|z_j|`` when a scale is given, or exactly zero) carries no information.
Directions with singular values below ``rtol * s_max`` form the numerical
null space: combinations of the parameters that the data do not determine.
The covariance is the pseudo-inverse restricted to the determined subspace,
so it is exact for every combination the data determine and meaningless for
the others; use :func:`is_determined` to tell which is which.

All functions take and return NumPy float64 arrays (they run after the fit).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

# Default threshold on the singular values of the column-scaled matrix,
# relative to the largest, below which a direction counts as undetermined.
DEFAULT_RTOL = 1e-7
# Condition number of the column-scaled matrix above which a fit is flagged
# as ill-conditioned (standard errors of order kappa * noise / signal).
DEFAULT_COND_WARN = 1e4
# Fewest time blocks (clusters) for which the cluster-robust covariance is the default;
# with fewer, its variance estimate is too noisy and the model-based one is used.
MIN_CLUSTERS = 10
# Variance factor above which a fit warns that the model does not explain the data to the
# noise level: 4 = residuals twice the assumed noise (or, for least squares without a known
# noise level, estimates' variances 4 times those white residuals would give).
VARIANCE_FACTOR_WARN = 4.0


def model_error_warning(variance_factor: float, method: str) -> str:
    """The warning of a fit whose variance factor exceeds :data:`VARIANCE_FACTOR_WARN`."""
    return (
        f"{method}: variance factor {variance_factor:.3g} (> {VARIANCE_FACTOR_WARN:g}): the model does not explain "
        "the data to the noise level; the estimates and their intervals then describe the best fit of this model, "
        "not the truth"
    )


def cluster_robust(P, scores) -> np.ndarray:
    """Cluster-robust sandwich ``G/(G-1) P (sum_b s_b s_b^T) P`` (k, k).

    For an estimate ``z = z0 - P sum_b s_b`` (Gauss-Newton step with the
    inverse information ``P``), the scores ``s_b = A_b^T r_b`` of ``G``
    blocks whose residuals may be correlated within a block but not
    between blocks. Exact in expectation whatever the correlation or the
    scale of the residuals within a block (Liang & Zeger 1986).

    Args:
        P: (k, k) inverse information (pseudo-inverse on the determined subspace).
        scores: (G, k) per-block scores.

    Returns:
        (k, k) covariance.
    """
    S = np.asarray(scores, dtype=np.float64)
    G = S.shape[0]
    if G < 2:
        raise ValueError(f"the cluster-robust covariance needs at least 2 blocks, got {G}")
    S = S - S.mean(axis=0)  # the scores sum to ~0 at an unconstrained optimum
    meat = S.T @ S * (G / (G - 1.0))
    c = P @ meat @ P
    return 0.5 * (c + c.T)


def at_least(cov_robust, cov_model, cond: "Conditioning") -> np.ndarray:
    """The larger of two covariances in every direction of the determined subspace.

    With ``C_m = L L^T`` and the eigen-decomposition ``L^-1 C_r L^-T = V diag(l) V^T``
    (in the column-scaled coordinates of ``cond``, on its row space) the result
    is ``L V diag(max(l, 1)) V^T L^T``: no linear combination gets a smaller
    variance than under either covariance. Used so that the cluster-robust
    covariance, noisy with a few dozen blocks, never claims more precision
    than the model-based one, while it takes over where the residuals are
    correlated (model error).

    Args:
        cov_robust, cov_model: (k, k) covariances of the same estimate.
        cond: the :class:`Conditioning` of the estimate's Jacobian.

    Returns:
        (k, k) covariance.
    """
    if cond.rank == 0:
        return np.asarray(cov_model, dtype=np.float64)
    d = cond.column_scale
    R = cond.row_space
    cr = R.T @ (np.asarray(cov_robust) / d[:, None] / d[None, :]) @ R
    cm = R.T @ (np.asarray(cov_model) / d[:, None] / d[None, :]) @ R
    e, U = np.linalg.eigh(0.5 * (cm + cm.T))
    e = np.maximum(e, 1e-300 * max(e.max(), 1e-300))
    L = U * np.sqrt(e)[None, :]
    Linv = (U / np.sqrt(e)[None, :]).T
    l, V = np.linalg.eigh(Linv @ (0.5 * (cr + cr.T)) @ Linv.T)
    out_r = (L @ V) * np.maximum(l, 1.0)[None, :] @ (L @ V).T
    out = R @ out_r @ R.T
    out = d[:, None] * out * d[None, :]
    return 0.5 * (out + out.T)


def design_effect(cov_robust, cov_model, cond: "Conditioning") -> float:
    """Mean ratio of the robust to the model-based variances over the determined directions.

    Args:
        cov_robust, cov_model: (k, k) covariances.
        cond: the :class:`Conditioning` (its row space, in scaled coordinates).

    Returns:
        ``tr(R^T D^-1 C_r D^-1 R) / tr(R^T D^-1 C_m D^-1 R)`` (``nan`` without determined directions).
    """
    if cond.rank == 0:
        return math.nan
    Dinv = 1.0 / cond.column_scale
    R = cond.row_space
    a = np.trace(R.T @ (Dinv[:, None] * cov_robust * Dinv[None, :]) @ R)
    b = np.trace(R.T @ (Dinv[:, None] * cov_model * Dinv[None, :]) @ R)
    return float(a / b) if b > 0 else math.nan


@dataclasses.dataclass(frozen=True)
class Conditioning:
    """Rank and conditioning of a (n, k) Jacobian / regressor.

    Attributes:
        rank: numerical rank of the column-scaled matrix.
        condition_number: ``s_max / s_min`` of the column-scaled matrix
            (``inf`` when rank-deficient).
        condition_number_determined: ``s_max / s_rank``, the conditioning of
            the part the data determine.
        singular_values: (k,) singular values of the column-scaled matrix.
        column_scale: (k,) the scale ``D_jj = 1 / ||A_j||`` (1 for zero columns).
        zero_columns: indices of columns that carry no information.
        null_space: (k, k - rank) orthonormal basis (in the scaled
            coordinates ``z_s = z / D``) of the undetermined directions.
        row_space: (k, rank) orthonormal basis of the determined directions
            (scaled coordinates).
        warning: a message when the matrix is rank-deficient or ill-conditioned, else ``None``.
    """

    rank: int
    condition_number: float
    condition_number_determined: float
    singular_values: np.ndarray
    column_scale: np.ndarray
    zero_columns: tuple
    null_space: np.ndarray
    row_space: np.ndarray
    warning: str | None = None

    @property
    def full_rank(self) -> bool:
        """Whether the numerical rank equals the number of parameters (columns)."""
        return self.rank == self.singular_values.shape[0]


def _as_2d(jac) -> np.ndarray:
    a = np.asarray(jac, dtype=np.float64)
    if a.ndim != 2:
        raise ValueError(f"the Jacobian must be a (rows, parameters) matrix, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        row, col = np.argwhere(~np.isfinite(a))[0]
        raise ValueError(f"the Jacobian must be finite: row {row}, column {col} is {a[row, col]}")
    return a


def _weighted(jac: np.ndarray, weights) -> np.ndarray:
    if weights is None:
        return jac
    w = np.asarray(weights, dtype=np.float64).reshape(-1)
    if w.shape[0] != jac.shape[0]:
        raise ValueError(f"weights must have one entry per row ({jac.shape[0]}), got {w.shape[0]}")
    if np.any(~np.isfinite(w)) or np.any(w < 0):
        raise ValueError("weights must be finite and non-negative")
    return jac * np.sqrt(w)[:, None]


def conditioning(
    jac,
    *,
    weights=None,
    names=None,
    rtol: float = DEFAULT_RTOL,
    zero_tol: float = 1e-12,
    scale=None,
    cond_warn: float = DEFAULT_COND_WARN,
) -> Conditioning:
    """Numerical rank, condition number and null space of a column-scaled Jacobian.

    Args:
        jac: (n, k) residual Jacobian or regressor.
        weights: optional (n,) row weights (inverse variances up to a factor).
        names: optional k parameter names, used in the warning.
        rtol: singular values below ``rtol * s_max`` count as zero.
        zero_tol: a column counts as empty when ``||A_j|| |scale_j|`` is below
            ``zero_tol`` times the largest such product (with ``scale=None``
            only exactly-zero columns are empty).
        scale: optional (k,) typical magnitude of each parameter; turns a
            column into the size of its contribution to the residual.
        cond_warn: condition number above which a warning is set.

    Returns:
        :class:`Conditioning`.
    """
    a = _weighted(_as_2d(jac), weights)
    k = a.shape[1]
    norms = np.linalg.norm(a, axis=0)
    if scale is not None:
        contrib = norms * np.abs(np.asarray(scale, dtype=np.float64).reshape(k))
        zero = contrib <= zero_tol * max(contrib.max(), np.finfo(float).tiny)
    else:
        zero = norms == 0.0
    zero = zero | (norms == 0.0)
    d = np.where(zero, 1.0, 1.0 / np.where(norms > 0, norms, 1.0))
    a_s = a * d[None, :]
    a_s[:, zero] = 0.0
    if a.shape[0] == 0:
        s = np.zeros(k)
        vt = np.eye(k)
    else:
        _, s, vt = np.linalg.svd(a_s, full_matrices=False)
        if s.shape[0] < k:  # fewer rows than parameters
            s = np.concatenate([s, np.zeros(k - s.shape[0])])
            _, _, vt = np.linalg.svd(np.vstack([a_s, np.zeros((k - a.shape[0], k))]))
    smax = s[0] if s.size and s[0] > 0 else 0.0
    rank = int(np.sum(s > rtol * smax)) if smax > 0 else 0
    cond = float(smax / s[-1]) if (s.size and s[-1] > 0) else math.inf
    cond_det = float(smax / s[rank - 1]) if rank > 0 else math.inf
    v = vt.T
    names = tuple(names) if names is not None else tuple(f"z{j}" for j in range(k))
    warning = None
    if rank < k:
        empty = [names[j] for j in np.flatnonzero(zero)]
        msg = f"rank-deficient: the data determine {rank} of {k} parameter combinations"
        if empty:
            msg += f" ({', '.join(empty)} not excited at all)"
        warning = msg
    elif cond > cond_warn:
        warning = (
            f"ill-conditioned: condition number {cond:.3g} of the column-scaled regressor "
            f"exceeds {cond_warn:.3g}; standard errors are large and estimates sensitive to noise"
        )
    return Conditioning(
        rank=rank,
        condition_number=cond,
        condition_number_determined=cond_det,
        singular_values=s,
        column_scale=d,
        zero_columns=tuple(int(j) for j in np.flatnonzero(zero)),
        null_space=v[:, rank:],
        row_space=v[:, :rank],
        warning=warning,
    )


def noise_variance(residuals, n_params: int, weights=None) -> tuple[float, int]:
    """Unbiased residual variance ``r^T W r / (n - p)`` and its degrees of freedom.

    Args:
        residuals: (n,) residuals at the optimum.
        n_params: ``p``, the number of determined parameter combinations (the rank).
        weights: optional (n,) row weights.

    Returns:
        ``(sigma^2, dof)`` with ``dof = n - p``.
    """
    r = np.asarray(residuals, dtype=np.float64).reshape(-1)
    dof = r.shape[0] - int(n_params)
    if dof <= 0:
        raise ValueError(
            f"need more residuals than parameters to estimate the noise: {r.shape[0]} rows, {n_params} parameters"
        )
    w = np.ones_like(r) if weights is None else np.asarray(weights, dtype=np.float64).reshape(-1)
    return float(np.sum(w * r * r) / dof), dof


def information_pinv(jac, *, weights=None, cond: Conditioning | None = None, **cond_kwargs) -> tuple[np.ndarray, Conditioning]:
    """``(A^T W A)^+`` restricted to the determined subspace, and the conditioning.

    Computed in the column-scaled coordinates from the SVD (never by forming
    ``A^T A``, which squares the condition number).

    Returns:
        ``(P, cond)`` with ``P`` (k, k) such that ``cov = sigma^2 P``.
    """
    a = _weighted(_as_2d(jac), weights)
    if cond is None:
        cond = conditioning(a, **cond_kwargs)
    d = cond.column_scale
    s = cond.singular_values[: cond.rank]
    vr = cond.row_space
    p_scaled = (vr / s[None, :] ** 2) @ vr.T
    return d[:, None] * p_scaled * d[None, :], cond


@dataclasses.dataclass(frozen=True)
class Covariance:
    """A parameter covariance with how it was obtained.

    Attributes:
        cov: (k, k) covariance (pseudo-inverse on the determined subspace).
        sigma2: the noise variance used (estimated or given).
        dof: residual degrees of freedom (``None`` when ``sigma2`` was given).
        conditioning: :class:`Conditioning` of the Jacobian.
        estimated: whether ``sigma2`` was estimated from the residuals.
    """

    cov: np.ndarray
    sigma2: float
    dof: int | None
    conditioning: Conditioning
    estimated: bool

    @property
    def stderr(self) -> np.ndarray:
        """(p,) standard errors, the square roots of the covariance's diagonal."""
        return standard_errors(self.cov)


def covariance(jac, residuals=None, *, noise_var=None, weights=None, **cond_kwargs) -> Covariance:
    """Gauss-Newton covariance ``sigma^2 (A^T W A)^+`` of a least-squares estimate.

    Args:
        jac: (n, k) residual Jacobian (the regressor for linear least squares).
        residuals: (n,) residuals at the optimum, to estimate ``sigma^2``
            (required when ``noise_var`` is not given).
        noise_var: known noise variance ``sigma^2`` of a row of unit weight.
        weights: optional (n,) row weights (inverse variances up to ``sigma^2``).
        **cond_kwargs: passed to :func:`conditioning` (``rtol``, ``names``, ...).

    Returns:
        :class:`Covariance`.
    """
    p, cond = information_pinv(jac, weights=weights, **cond_kwargs)
    if noise_var is None:
        if residuals is None:
            raise ValueError("give the residuals or the noise variance")
        sigma2, dof = noise_variance(residuals, cond.rank, weights)
        return Covariance(sigma2 * p, sigma2, dof, cond, True)
    noise_var = float(noise_var)
    if not np.isfinite(noise_var) or noise_var < 0:
        raise ValueError(f"noise_var must be a finite non-negative variance, got {noise_var}")
    return Covariance(noise_var * p, noise_var, None, cond, False)


def cramer_rao_bound(jac, noise_sd, *, weights=None, **cond_kwargs) -> np.ndarray:
    """Cramer-Rao bound ``sigma^2 (A^T W A)^-1`` (k, k) for Gaussian noise of sd ``noise_sd``.

    The inverse Fisher information of the model ``y = f(z) + e``,
    ``e ~ N(0, sigma^2 W^-1)``, evaluated with the Jacobian ``A = df/dz``
    (at the true parameters for the bound proper). No unbiased estimator has a
    smaller covariance; for linear least squares with Gaussian noise it is
    attained. Undetermined directions get no bound (pseudo-inverse).

    Args:
        jac: (n, k) Jacobian.
        noise_sd: noise standard deviation ``sigma`` of a row of unit weight.
        weights: optional (n,) row weights.

    Returns:
        (k, k) bound on the covariance, in the units of ``z`` squared.
    """
    sd = float(noise_sd)
    if not np.isfinite(sd) or sd < 0:
        raise ValueError(f"noise_sd must be a finite non-negative standard deviation, got {noise_sd}")
    p, _ = information_pinv(jac, weights=weights, **cond_kwargs)
    return sd * sd * p


def standard_errors(cov) -> np.ndarray:
    """Square roots of the diagonal of a covariance (negative round-off clipped to 0).

    Args:
        cov: (k, k) covariance matrix, in the parameters' units squared.

    Returns:
        (k,) standard errors, in the parameters' units.
    """
    c = np.asarray(cov, dtype=np.float64)
    return np.sqrt(np.clip(np.diag(c), 0.0, np.inf))


def quantile(level: float = 0.95, dof=None) -> float:
    """Two-sided quantile: Student's t with ``dof`` degrees of freedom, normal when ``dof`` is None.

    ``quantile(0.95)`` is 1.959964; for ``dof`` of a few thousand the t and
    normal quantiles agree to 1e-3.

    Args:
        level: two-sided confidence level in ``(0, 1)``, e.g. 0.95.
        dof: residual degrees of freedom (positive), or ``None`` for the
            normal distribution.

    Returns:
        The quantile ``q`` (dimensionless) with ``P(|T| <= q) = level``.
    """
    from scipy import stats

    if not 0.0 < level < 1.0:
        raise ValueError(f"level must be in (0, 1), got {level}")
    q = 0.5 + level / 2.0
    if dof is None:
        return float(stats.norm.ppf(q))
    if dof <= 0:
        raise ValueError(f"dof must be positive, got {dof}")
    return float(stats.t.ppf(q, dof))


def confidence_interval(value, stderr, *, dof=None, level: float = 0.95):
    """``(value - q stderr, value + q stderr)`` with the two-sided quantile ``q``.

    Works elementwise on arrays; returns a pair of floats or arrays.

    Args:
        value: estimate(s), scalar or (k,), in any units.
        stderr: standard error(s) of the same shape and units.
        dof: residual degrees of freedom (Student's t), or ``None`` (normal).
        level: two-sided confidence level in ``(0, 1)``.

    Returns:
        ``(lower, upper)``: two floats for scalar input, else two (k,) arrays,
        in the units of ``value``.
    """
    q = quantile(level, dof)
    v = np.asarray(value, dtype=np.float64)
    s = np.asarray(stderr, dtype=np.float64)
    lo, hi = v - q * s, v + q * s
    if lo.ndim == 0:
        return float(lo), float(hi)
    return lo, hi


def propagate(cov, jac) -> np.ndarray:
    """Delta method: the covariance ``G C G^T`` of ``g(z)`` with ``G = dg/dz`` (m, k).

    Args:
        cov: (k, k) covariance ``C`` of ``z``.
        jac: (m, k) Jacobian ``G = dg/dz`` at the estimate (a (k,) gradient
            is taken as one row).

    Returns:
        (m, m) covariance of ``g(z)`` (first order).
    """
    g = np.atleast_2d(np.asarray(jac, dtype=np.float64))
    return g @ np.asarray(cov, dtype=np.float64) @ g.T


def is_determined(gradient, cond: Conditioning, tol: float = 1e-6) -> bool:
    """Whether the data determine a (locally linear) function ``g(z)`` of the parameters.

    ``g`` is determined exactly when its gradient is orthogonal to every
    undetermined direction ``n`` (``dg = grad . n = 0``). The test is made in
    the column-scaled coordinates, where it reads
    ``|(D grad) . n_s| <= tol ||D grad||`` for each null-space basis vector ``n_s``.

    Args:
        gradient: (k,) ``dg/dz``.
        cond: the :class:`Conditioning` of the Jacobian.
        tol: relative tolerance.

    Returns:
        ``True`` when ``g`` is determined by the data (also for a zero gradient).
    """
    g = np.asarray(gradient, dtype=np.float64).reshape(-1) * cond.column_scale
    ng = np.linalg.norm(g)
    if ng == 0.0:
        return True  # a constant (e.g. a fixed value)
    if cond.null_space.shape[1] == 0:
        return True
    return bool(np.all(np.abs(g @ cond.null_space) <= tol * ng))
