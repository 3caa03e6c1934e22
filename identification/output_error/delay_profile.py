r"""Output error's input delay as a fitted parameter: the profile of the cost over the delay.

``fit_output_error(..., delay="auto")`` estimates the delay ``d`` [s] by
profiling: the cost ``C(d) = min_x C(x, d)`` (``x`` every other variable: the
log-parameters and the segments' initial states, ``C = r^T r / 2``) is
minimised over ``d`` by SciPy's bounded scalar search
(``minimize_scalar(method="bounded")``, Brent's method), each inner fit
started from the optimum of the nearest delay evaluated so far. The delay
changes only the sub-step grid (:func:`.inputs.regrid`), padded to one shape
for every delay of the range, so one compiled fit serves every delay.

Why a profile and not the delay inside the Jacobian: a delay moves the cuts
of the sub-step grid (the delayed input times), so the residuals are a
function of it only through the grid's piece lengths, piecewise, with the
pieces' order changing wherever a delayed input time crosses a sample time
(every ``dt`` on a jittered log); the profile needs no derivative in ``d``
and keeps output error's coordinates (all logarithms) as they are.

Uncertainty. Near its minimum the profile is ``C(d) ~ C(d*) + C'' (d - d*)^2 / 2``;
``C''`` is the Schur complement of the other variables in the joint
Gauss-Newton information, so ``sigma^2 / C''`` (``sigma^2 = 2 C / dof``, the
a-posteriori variance factor) is the delay's *marginal* model-based variance.
Like the other parameters' (:mod:`.covariance`), the reported variance is the
cluster-robust sandwich over the segments where there are at least
:data:`~identification.uncertainty.MIN_CLUSTERS`, taken at least as large as
the model-based one: with the joint information ``H = [[A, -A v], [-v^T A,
C'' + v^T A v]]`` (``v = dx*/dd``), the delay's row of ``H^-1`` is ``[v^T, 1] /
C''``, so its sandwich is ``sum_k (dC_k/dd)^2 / C''^2``, ``dC_k/dd`` the
derivative of segment ``k``'s cost along the profile (the other variables
following their optimum). ``C''``, the slope ``v`` and the ``dC_k/dd`` come from
three inner fits ``CURVATURE_STEP`` apart (a parabola through them). The
other parameters' covariance at fixed delay is the conditional one; their
marginal covariance adds ``(dz*/dd) var(d) (dz*/dd)^T`` (exact for a jointly
Gaussian estimate: ``Sigma_zd / Sigma_dd = dz*/dd``).

Held directions. The inner fits hold the directions the fit holds at their start
(a wheel inertia ``I_k`` a 40 Hz odometry log hardly determines), so ``C''`` is the
delay's curvature *given* them, and the delay takes up their start's error (issue
13's 40 Hz study: a 3 ms miss at a 0.7 ms standard error). :func:`held_share`
adds their variance through the delay's sensitivity to them (the law of total
variance), from the same three curvature points: no further fit.
"""

from __future__ import annotations

import math
from typing import Callable, NamedTuple

import numpy as np

# the bounded search's absolute tolerance on the delay [s]
XATOL = 5e-5
# spacing [s] of the three inner fits the profile's curvature and slope come from
CURVATURE_STEP = 5e-4
# how many times the range is moved when the minimum lies at one of its ends (inside the limits)
MAX_SHIFTS = 2


class DelayProfile(NamedTuple):
    """The delay's profile.

    Attributes:
        value: the delay minimising the profile [s].
        cost: the profile there.
        curvature: ``C''`` [1/s^2] (``nan`` if the three points give none).
        slope: ``dx*/dd`` (n_var,) of the inner optimum [1/s].
        segment_slopes: ``dC_k/dd`` (segments,) of each segment's cost along the profile [1/s] (``None``
            where ``inner`` gives no segment costs).
        best: what ``inner`` returned at ``value``.
        delays, costs: every delay evaluated [s] (sorted) and its profile value.
        bounds: the range searched last [s].
        at_limit: the minimum lies at an end of ``limits`` (not determined inside them).
        points: the three delays [s] the curvature comes from and what ``inner`` returned at each (empty where
            they give no curvature), for further slopes along the profile (:func:`profile_slope`).
    """

    value: float
    cost: float
    curvature: float
    slope: np.ndarray
    segment_slopes: np.ndarray | None
    best: tuple
    delays: list
    costs: list
    bounds: tuple
    at_limit: bool
    points: tuple = ()


def profile(inner: Callable, bounds, start: float, limits, *, xatol: float = XATOL,
            step: float = CURVATURE_STEP) -> DelayProfile:
    """Minimise ``C(d)`` over the delay and measure the profile's curvature there.

    Args:
        inner: ``inner(d, x_warm, distance) -> (cost, x, segment_costs, ...)``: the fit at delay ``d`` [s]
            started from ``x_warm``, the optimum of the nearest delay evaluated before (``None`` the first time),
            ``distance`` [s] away; ``segment_costs`` (segments,) or ``None``.
        bounds: ``(low, high)`` [s], the range searched first.
        start: the delay evaluated first [s] (the start estimate).
        limits: ``(low, high)`` [s] no delay leaves (``low >= 0``; the sub-step grid's width).
        xatol: the search's tolerance [s]; step: the curvature points' spacing [s].

    Returns:
        :class:`DelayProfile`.
    """
    from scipy.optimize import minimize_scalar

    memo: dict = {}

    def evaluate(d):
        d = float(min(max(d, limits[0]), limits[1]))
        if d not in memo:
            near = min(memo, key=lambda e: abs(e - d)) if memo else None
            memo[d] = inner(d, None if near is None else memo[near][1], math.inf if near is None else abs(near - d))
        return memo[d][0]

    evaluate(start)
    lo, hi = (float(b) for b in bounds)
    for shift in range(MAX_SHIFTS + 1):
        minimize_scalar(evaluate, bounds=(lo, hi), method="bounded", options={"xatol": xatol})
        d = min(memo, key=lambda e: memo[e][0])
        width = hi - lo
        if d - lo < 2 * xatol and lo > limits[0] and shift < MAX_SHIFTS:
            lo, hi = max(limits[0], lo - 0.5 * width), max(limits[0], lo - 0.5 * width) + width
        elif hi - d < 2 * xatol and hi < limits[1] and shift < MAX_SHIFTS:
            hi = min(limits[1], hi + 0.5 * width)
            lo = hi - width
        else:
            break
    d = min(memo, key=lambda e: memo[e][0])
    at_limit = (d - limits[0] < 2 * xatol and limits[0] > 0) or limits[1] - d < 2 * xatol
    pts = [d - step, d, d + step] if d - step >= limits[0] else [d, d + step, d + 2 * step]
    pts = [min(p, limits[1]) for p in pts]
    for p in pts:
        evaluate(p)
    pts = [float(min(max(p, limits[0]), limits[1])) for p in pts]
    seg_slopes = None
    if len(set(pts)) < 3:
        curvature, slope = math.nan, np.zeros_like(np.asarray(memo[d][1]))
    else:
        c = np.array([memo[p][0] for p in pts])
        X = np.array([np.asarray(memo[p][1]) for p in pts])
        # the parabola through the three points: its second derivative and, per variable, its slope at d
        V = np.vander(np.asarray(pts) - d, 3)  # columns (d - d*)^2, (d - d*), 1
        curvature = float(2.0 * np.linalg.solve(V, c)[0])
        slope = np.linalg.solve(V, X)[1]
        if all(memo[p][2] is not None for p in pts):
            seg_slopes = np.linalg.solve(V, np.array([np.asarray(memo[p][2], dtype=np.float64) for p in pts]))[1]
    delays = sorted(memo)
    points = tuple((p, memo[p]) for p in pts) if len(set(pts)) == 3 else ()
    return DelayProfile(float(d), float(memo[d][0]), curvature, slope, seg_slopes, memo[d], delays,
                        [float(memo[e][0]) for e in delays], (lo, hi), bool(at_limit), points)


def profile_slope(prof: DelayProfile, arrays) -> np.ndarray:
    """The slope at ``prof.value`` [per s] of a quantity along the profile, from its values at the three
    curvature points (the parabola through them, as the profile's own slope ``dx*/dd``).

    Args:
        prof: a :class:`DelayProfile` with its three ``points``.
        arrays: the quantity at each of ``prof.points``, in their order (three arrays of one shape).

    Returns:
        the slope, of that shape.
    """
    if len(prof.points) != 3:
        raise ValueError("the profile has no three curvature points (no curvature): no slope along it")
    V = np.vander(np.array([p for p, _ in prof.points]) - prof.value, 3)
    a = np.stack([np.asarray(x, dtype=np.float64) for x in arrays])
    return np.linalg.solve(V, a.reshape(3, -1))[1].reshape(a.shape[1:])


def delay_variance(curvature: float, sigma2: float, segment_slopes=None, input_score_var=None) -> tuple:
    """The delay's variance [s^2] (see the module docstring) and how it was found.

    Args:
        curvature: the profile's ``C''`` [1/s^2]; sigma2: the variance factor.
        segment_slopes: ``dC_k/dd`` (segments,) along the profile, or ``None``.
        input_score_var: the variance [1/s^2] the recorded input's known noise gives the profile's slope
            ``dC/dd = r^T dr/dd`` (``sum_s var_u ((dr/dd)^T dr/du_s)^2``,
            :func:`~identification.output_error.normal_equations._input_score_variance`), or ``None`` (unknown).

    Returns:
        ``(var, kind)``: the model-based ``sigma^2 / C''`` (plus ``input_score_var / C''^2``: the
        input's noise acts as process noise, which the residuals' variance factor hardly shows but the
        delay, read from the input's changes, feels), or with at least
        :data:`~identification.uncertainty.MIN_CLUSTERS` segments the larger of it and the
        cluster-robust ``sum_k (dC_k/dd)^2 / C''^2``; ``nan`` where the profile has no positive
        curvature (the delay is not determined).
    """
    from .. import uncertainty as unc

    if not (math.isfinite(curvature) and curvature > 0 and math.isfinite(sigma2)):
        return math.nan, "not determined"
    model = float(sigma2 / curvature)
    what = "profile curvature times the variance factor"
    if input_score_var is not None and math.isfinite(input_score_var) and input_score_var > 0:
        model += float(input_score_var / curvature**2)
        what += ", plus the recorded input's noise through the residuals' slope in the delay"
    if segment_slopes is None or len(segment_slopes) < unc.MIN_CLUSTERS:
        return model, what
    g = np.asarray(segment_slopes, dtype=np.float64)
    robust = float(np.sum(g**2) / curvature**2)
    return max(robust, model), f"cluster-robust sandwich over {g.size} segments along the profile (at least the {what})"


# The prior standard deviation of a held direction in its log coordinate (a factor e either way): the range a
# direction the data do not determine is taken to span about its start, where the data's own information on it is
# smaller still (e.g. a direction with no information at all).
HELD_PRIOR_LOG_SD = 1.0


def held_share(curvature: float, cross, info_held, sigma2: float, prior_sd: float = HELD_PRIOR_LOG_SD,
               gradient=None) -> tuple:
    r"""The delay's variance [s^2] from the directions the fit held at their start.

    The profile ``C(d)`` is taken with the held directions ``h`` (log coordinates) fixed at their start
    ``h_0``, so ``sigma^2 / C''`` is the delay's variance *given* ``h``, and the delay takes up the start's
    error ``h_0 - h`` through ``s = dd*/dh = -C_hd / C''`` (``C_hd`` the cross derivative of the profile in
    ``h`` and ``d``, by the envelope theorem the slope along the profile of the cost's gradient in the held
    directions). The delay's mean square error therefore adds ``s^T M s``, ``M = E[(h_0 - h)(h_0 - h)^T]``.

    ``M`` from the data: the held directions' variance ``Sigma_h``, their information with the free
    directions, the initial states and the delay profiled out, ``F_hh - C_hd C_hd^T / C''`` (at the variance
    factor ``sigma^2``), plus a prior of ``prior_sd`` about the start in each (the data's own information on a
    held direction is small, or none): ``Sigma_h = ((F_hh - C_hd C_hd^T / C'') / sigma^2 + I / prior_sd^2)^-1``;
    with the cost's ``gradient`` in the held directions at the optimum also the start's offset the data see,
    ``delta = -Sigma_h gradient / sigma^2`` (the Gauss-Newton step of the held directions, the rest profiled
    out, with that prior), so ``M = Sigma_h + delta delta^T``. Without ``gradient`` (``M = Sigma_h``) the total
    ``sigma^2 / C'' + s^T Sigma_h s`` is exactly the delay's marginal variance of the joint information
    ``[[F_hh + sigma^2 I / prior_sd^2, C_hd], [C_hd^T, C'']] / sigma^2`` (Gaussian, the law of total variance).

    Args:
        curvature: the profile's ``C''`` [1/s^2] (with ``h`` held).
        cross: ``C_hd`` (h,) [1/s] per held direction.
        info_held: ``F_hh`` (h, h), the held directions' Gauss-Newton information with every other variable
            (free directions and initial states) profiled out (a Schur complement).
        sigma2: the variance factor; prior_sd: the held directions' prior sd (log coordinate).
        gradient: (h,) the cost's gradient in the held directions at the optimum, the free directions' part
            profiled out (``g_h - F_hf F_ff^-1 g_f``), or ``None``.

    Returns:
        ``(var, s, Sigma_h, delta, var_offset)``: the share [s^2] (``s^T (Sigma_h + delta delta^T) s``; 0 without
        held directions), ``dd*/dh`` (h,) [s], ``Sigma_h`` (h, h), ``delta`` (h,) (zeros without ``gradient``)
        and ``(s^T delta)^2`` [s^2], the offset's part of the share.
    """
    cross = np.asarray(cross, dtype=np.float64).reshape(-1)
    h = cross.size
    if h == 0 or not (math.isfinite(curvature) and curvature > 0):
        return 0.0, np.zeros(h), np.zeros((h, h)), np.zeros(h), 0.0
    F = np.asarray(info_held, dtype=np.float64).reshape(h, h) - np.outer(cross, cross) / curvature
    e, V = np.linalg.eigh(0.5 * (F + F.T))
    e = np.clip(e, 0.0, None)  # information is never negative (rounding, a non-quadratic profile)
    Sigma = (V / (e / sigma2 + 1.0 / prior_sd**2)) @ V.T
    s = -cross / curvature
    delta = np.zeros(h) if gradient is None else -Sigma @ np.asarray(gradient, dtype=np.float64).reshape(h) / sigma2
    var_offset = float(s @ delta) ** 2
    return float(s @ Sigma @ s) + var_offset, s, Sigma, delta, var_offset
