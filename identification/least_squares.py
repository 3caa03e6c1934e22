r"""Inverse-dynamics least squares (IDIM-LS) on the base-parameter regressor.

For recordings ``i = 1..R`` of one robot the fit solves

    min_z  sum_i w_i || F y_i - F W_i (T S z + T c) ||^2

where ``y_i`` are the measured torques (rigid model: their range part
``P tau``, :func:`identification.regressor.target`), ``W_i`` the regressor
evaluated on the filtered wheel motion (:mod:`identification.differentiation`),
``F`` the zero-phase low-pass applied *in parallel* to torques and regressor
columns, ``theta = T q`` the base parameters and ``q = S z + c`` the
substitution of the user's fixed values in the linear coordinates
``q = [m_pc, I_pc, I_k, m_pc f]`` (with nothing fixed, ``z = q``). The
stacked problem is solved by SVD in column-scaled coordinates, truncated at
the numerical rank, so undetermined combinations are reported as such
instead of being guessed. The physical bounds ``m_pc, I_pc > 0`` (a floor
of 1e-9 of a unit-mass robot's values, :data:`LOWER_BOUND_REL`),
``I_k, m_pc f >= 0`` (and the friction family's coefficients ``>= 0``) are
bounds on ``z`` itself: when the truncated solution violates one, the
problem is solved by bounded-variable least squares
(:func:`scipy.optimize.lsq_linear`, :func:`bounded_solve`), never clipped.
A parameter on its bound is marked ``bound_active``; its interval is the
one of the covariance below cut at the bound (one-sided), and every
physical parameter's interval is cut at 0.

Paper model. Its ``I_k`` enters on its own only through counter-spinning
wheels (``n^T phi_ddot``, ``n = [1, 1, -1, -1]``), which no-slip motion does
not have: when the counter-spin is below :data:`COUNTER_SPIN_MIN` (5 %) of
the wheel accelerations, that column is left out (it is structure, not
data) and ``m_pc, I_pc, I_k`` (and ``f``) are reported as determined only
through ``m_e, I_e`` (and ``m_pc f``).

Errors in the variables. ``W_i`` is built from the measured motion, whose
noise attenuates ordinary least squares; by default (``motion_noise="auto"``)
the fit is bias-compensated, ``(A^T A - S_AA) z = A^T b - S_Ab``, with the
noise moments ``S`` measured by perturbing the recording
(:mod:`identification.motion_noise`, :func:`compensated_rows`).

Weights: ``weighting="ols"`` (all rows equal), ``"per_recording"`` (two
stages: an ordinary fit, then each recording weighted by the inverse of its
residual variance: for logs of different noise levels), or explicit
per-recording weights.

Covariance. The torque noise is assumed white (variance ``sigma_i^2`` in
recording ``i``) before filtering; after filtering it is coloured, so the
naive ``sigma^2 (A^T A)^-1`` would be wrong. With ``A_i = F W_i M`` (``M``
the substitution) the estimate ``z = H^+ sum_i w_i A_i^T F e_i`` has the
sandwich covariance

    cov z = H^+ ( sum_i w_i^2 sigma_i^2 (F^T A_i)^T (F^T A_i) ) H^+,   H = sum_i w_i A_i^T A_i,

(``F^T`` = the same zero-phase filter, it is symmetric up to its end
padding) and ``sigma_i^2`` is estimated from the filtered residuals through
``E ||F e||^2 = sigma^2 tr(F^T F)`` (:func:`identification.differentiation.noise_gain`).
Without filtering this is the textbook ``sigma^2 (A^T A)^-1``. The
Cramer-Rao bound for a known torque noise sd uses the unfiltered regressor
of all samples: ``sd^2 (sum_i M^T W_i^T W_i M)^-1``.

Model error makes the residuals correlated in time, and the white-noise
sandwich then far too narrow. The default covariance (``covariance="auto"``
with at least :data:`~identification.uncertainty.MIN_CLUSTERS` = 10 blocks)
is therefore the cluster-robust sandwich over time blocks of ``block_s`` =
1 s (the output-error segments' length), ``H^+ (G/(G-1) sum_b s_b s_b^T) H^+``
with the block scores ``s_b = sum_{rows in b} w A^T r``, taken at least as
large as the white-noise one in every direction
(:func:`~identification.uncertainty.at_least`: with a few dozen blocks the
robust estimate alone is noisy, measured 0.5-1.8 times the Cramer-Rao bound
on white-noise data), with Student's t of ``G - 1`` degrees of freedom.
``fit["variance_factor"]`` (:mod:`identification.ls_adequacy`) is the residual
variance over the variance the sensors' noise alone gives the residual: the
input's (torque, current, voltage) and the measured motion's, each carried
through the regression by perturbation (the machinery of the
errors-in-variables correction), at the levels of the sidecar's
``meta["noise"]``, else ``noise_sd`` / ``motion_noise`` where given, else the
model-free levels of :mod:`identification.noise_level`; where no level is
established (noise-free data, commanded torques) it is the design effect (the
robust over the white-noise variances, 1 for white residuals), or with
prepared ``data`` the residual variance over the given ``noise_sd``'s (the
meaning is in ``fit["variance_factor_meaning"]``, the design effect always in
``fit["design_effect"]``). Above
:data:`~identification.uncertainty.VARIANCE_FACTOR_WARN` (4, output error's
threshold) a warning says the model does not explain the data to the noise
level and the intervals describe the best fit of this model, not the truth.

An assumed lateral gain. When no recording's geometry gives the rollers'
lateral gain (``lateral_gain`` or ``n_rollers``; the rigid model, recordings
rather than prepared data) the fit keeps ``g_y = 1`` and adds the gain's
uncertainty, ``cov z += s s^T E[(g_y - 1)^2]``
(:mod:`identification.assumed_constants`), with ``s = dz/dg_y`` by implicit
differentiation of the normal equations: ``G(z, g) = A(g)^T (A(g) z - b(g)) = 0``
gives ``s = -H^+ dG/dg`` (:func:`_constant_sensitivity`), ``dG/dg`` by central
differences of the regressor rebuilt at ``1 +- 1e-4``; the identifiability
decisions use the widened covariance, ``extra["assumed_constants"]`` reports it.

``fit["groups"]["torque"]`` has the residuals' RMS, relative RMS, that factor and
their lag-1 autocorrelation, taken every ``1/(2 f_c)`` (the filter's
independent spacing; ~0 for white noise); ``fit["noise"]`` the levels used and
``fit["noise_budget"]`` the input's and the motion's shares of the expected noise.

Plausible values. A parameter the data do not determine can come out at any
value its wide interval allows (``I_pc`` -75 % on a short MuJoCo straight
line). The rule of :mod:`identification.plausible`, shared with output
error's start, reports a not-identifiable ``I_pc`` outside ``[1/6, 1.5]
m_pc (s_x^2 + s_y^2)`` at the geometry prior ``0.5 m_pc (s_x^2 + s_y^2)``:
still not identifiable, with the data's standard error and the data's
interval widened to the plausible band, a note, a warning and
``extra["held_at_start"]["I_pc"]`` (``start``: the prior, ``source``,
``estimate``: least squares' own value, ``band``). The base parameters, the
covariance and the fitted system stay the regression's own.

Lateral gain. Where the recordings have wheel and platform motion, the
rollers' lateral gain they show (:func:`identification.kinematic_gain.fit_warning`)
is compared with the one the fit assumes; a disagreement is a warning.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from typing import Mapping, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from mecjax.friction import DEFAULT_SLOPE
from mecjax.friction import resolve as resolve_sign

from . import assumed_constants, differentiation, kinematic_gain, low_speed as _low_speed, plausible, regressor, uncertainty
from .base_parameters import (
    LINEAR,
    BaseParameters,
    base_parameters,
    check_geometry,
    physical_estimates,
    resolve_fixed,
    substitution,
)
from .differentiation import FilterSpec
from .result import Estimate, ParameterEstimate
from . import motion_noise as noise_correction, regression_data
from .motion_noise import compensated_rows  # noqa: F401 (least squares' public API)
from .regression_data import RegressionData, centre_held_torques, prepare, prepare_arrays  # noqa: F401 (public API)

WEIGHTINGS = ("ols", "per_recording")


def _typical_scale(structure: BaseParameters, names, geometry) -> np.ndarray:
    """Typical magnitudes of a unit-mass robot, to recognise empty columns (see uncertainty)."""
    rho, L = geometry["R"] + geometry["r"], geometry["s_x"] + geometry["s_y"]
    typ = {"m_e": 1.0, "m_pc": 1.0, "I_e": L**2, "I_pc": L**2, "I_k": rho**2 / 10.0, "m_pc_f": rho / 20.0}
    g = geometry.get("g", 9.81)
    # friction family (unit-mass robot): Coulomb moments like N f, viscous ones that at 10 rad/s
    typ_x = {"tau_c": g / 4 * rho / 20.0, "b": g / 4 * rho / 20.0 / 10.0,
             # body damping: a time constant of 1 s for the unit mass (d_x, d_y [N s/m]) and inertia L^2 (d_beta)
             "d_x": 1.0, "d_y": 1.0, "d_beta": L**2,
             # first moments of a unit mass a tenth of the lever off S [kg m]
             "m_pc_c_x": L / 10.0, "m_pc_c_y": L / 10.0}
    # input parameters (identification.actuation): a unit-mass robot's torques per amp, per volt, per rad/s
    typ.update({"k_i": 0.05, "k_v": 0.01, "b_emf": 0.005, "delay": 0.01})

    def typical(n):
        if n in typ:
            return typ[n]
        return typ_x[n if n in typ_x else "b" if n.startswith("b") else "tau_c"]

    return np.array([typical(n) for n in names])


# Below this fraction of counter-spin (the part of phi_ddot along n = [1, 1, -1, -1]) the paper
# model's I_k is taken as not determined (see fit_least_squares).
COUNTER_SPIN_MIN = 0.05
# Lower bounds of the free coordinates, relative to a unit-mass robot's typical values
# (_typical_scale): m_pc, I_pc positive (a floor of 1e-9 of 1 kg, resp. of L^2 kg m^2), the rest >= 0.
LOWER_BOUND_REL = {"m_pc": 1e-9, "I_pc": 1e-9, "I_k": 0.0, "m_pc_f": 0.0}
# Length of the time blocks of the cluster-robust covariance [s] (that of the output-error segments).
DEFAULT_BLOCK_S = 1.0
COVARIANCES = ("auto", "cluster", "white")


def _direct_estimates(names, z, cov_z, cond, active, first, dof, level, max_rel_stderr) -> dict:
    """:class:`ParameterEstimate` of free coordinates that are parameters themselves (the friction family)."""
    out = {}
    q = uncertainty.quantile(level, dof)
    rel_max = 1.0 / (2.0 * q) if max_rel_stderr is None else float(max_rel_stderr)
    for j, name in enumerate(names, start=first):
        grad = np.zeros(z.shape[0])
        grad[j] = 1.0
        if not uncertainty.is_determined(grad, cond):
            out[name] = ParameterEstimate(math.nan, math.nan, (math.nan, math.nan), False,
                                          note="not determined by this data")
            continue
        v, se = float(z[j]), math.sqrt(max(float(cov_z[j, j]), 0.0))
        lo, hi = v - q * se, v + q * se
        at_bound = bool(active[j])
        note = ""
        ok = not se > rel_max * abs(v)
        if not ok:
            note = f"poorly determined by this data: standard error {se:.3g} against the estimate {v:.3g}"
        if at_bound:
            note = (note + "; " if note else "") + "at its physical bound 0: the interval is one-sided"
            lo = v
        out[name] = ParameterEstimate(v, se, (max(lo, 0.0), max(hi, 0.0)), ok, note=note, bound_active=at_bound)
    return out


# A first moment m_pc c is "identifiable" when its 95 % half-width is at most this share of m_pc (s_x + s_y):
# the offset c known to within 5 % of the lever (1.3 cm on the paper's robot). Not a relative rule: c may be 0.
COM_PRECISION_REL = 0.05


def _com_estimates(z, cov_z, cond, first, linear_fn, fixed, g, dof, level) -> dict:
    """:class:`ParameterEstimate` of the first moments ``m_pc_c_x, m_pc_c_y`` [kg m] (free coordinates
    ``first``, ``first + 1``) and of the offset ``c_x, c_y = m_pc_c / m_pc`` [m] (delta method through
    ``m_pc = linear_fn(z)[0]``; not determined where ``m_pc`` is not)."""
    out = {}
    q = uncertainty.quantile(level, dof)
    L = g["s_x"] + g["s_y"]
    zj = jnp.asarray(z)
    m_fn = lambda zz: linear_fn(zz)[0]  # noqa: E731
    m_pc = float(m_fn(zj))
    gm = np.asarray(jax.grad(m_fn)(zj))
    m_determined = "m_pc" in fixed or (m_pc > 0 and uncertainty.is_determined(gm, cond))
    for j, (h_name, c_name) in enumerate(zip(regressor.COM_NAMES, ("c_x", "c_y")), start=first):
        grad = np.zeros(z.shape[0])
        grad[j] = 1.0
        if not uncertainty.is_determined(grad, cond):
            nd = ParameterEstimate(math.nan, math.nan, (math.nan, math.nan), False, note="not determined by this data")
            out[h_name], out[c_name] = nd, nd
            continue
        v, se = float(z[j]), math.sqrt(max(float(cov_z[j, j]), 0.0))
        ok = q * se <= COM_PRECISION_REL * max(m_pc, 0.0) * L
        note = "" if ok else (f"poorly determined by this data: 95 % half-width {q * se:.3g} kg m above "
                              f"{COM_PRECISION_REL:g} m_pc (s_x + s_y)")
        out[h_name] = ParameterEstimate(v, se, (v - q * se, v + q * se), ok, note=note)
        if not m_determined:
            out[c_name] = ParameterEstimate(math.nan, math.nan, (math.nan, math.nan), False,
                                            note=f"{h_name} / m_pc: m_pc is not determined by this data")
            continue
        gc = (grad - v / m_pc * gm) / m_pc  # d(h / m_pc)/dz
        se_c = math.sqrt(max(float(gc @ cov_z @ gc), 0.0))
        vc = v / m_pc
        ok_c = ok and q * se_c <= COM_PRECISION_REL * L
        note_c = note.replace("kg m above", "kg m (of m_pc c) above") if note else f"{h_name} / m_pc"
        out[c_name] = ParameterEstimate(vc, se_c, (vc - q * se_c, vc + q * se_c), ok_c, note=note_c)
    return out


def _check_excitation(d: RegressionData) -> None:
    """A recording whose regressor is zero throughout (wheels at rest, no acceleration) determines nothing."""
    if not np.any(np.abs(d.W_raw) > 0) or not np.any(np.abs(d.W) > 0):
        raise ValueError(
            f"the recording {d.name or 'given'!r} has no excitation: its wheel speeds and accelerations are zero "
            "throughout (torques, angles, speeds and pose all zero?), so it determines no parameter"
        )


def bounded_solve(As, bs, cond: uncertainty.Conditioning, lower) -> tuple[np.ndarray, np.ndarray]:
    """``min ||As z - bs||`` subject to ``z >= lower``, on the determined subspace.

    Solved in the column-scaled coordinates of ``cond``: the truncated-SVD
    solution (minimum norm in the undetermined directions) when it is
    feasible; otherwise :func:`scipy.optimize.lsq_linear` (bounded-variable
    least squares) on the SVD-compressed problem plus a small penalty on the
    undetermined directions only (``1e-6 s_max`` times their scaled size),
    which picks the feasible point nearest the minimum-norm one there and
    leaves the determined directions to the data.

    Args:
        As: (n, k) weighted rows; bs: (n,) weighted targets.
        cond: the :class:`~identification.uncertainty.Conditioning` of ``As``.
        lower: (k,) lower bounds of ``z`` (SI).

    Returns:
        ``(z (k,), active (k,) bool)``: the estimate and which bounds are active.
    """
    from scipy.optimize import lsq_linear

    d_ = cond.column_scale
    k = As.shape[1]
    a_s = As * d_[None, :]
    a_s[:, list(cond.zero_columns)] = 0.0
    u, s, vt = np.linalg.svd(a_s, full_matrices=False)
    r = cond.rank
    rhs = u[:, :r].T @ bs
    z_s = vt[:r].T @ (rhs / s[:r])
    lower = np.asarray(lower, dtype=np.float64)
    if np.all(d_ * z_s >= lower):
        return d_ * z_s, np.zeros(k, bool)
    null = vt[r:]
    smax = s[0] if s.size and s[0] > 0 else 1.0
    C = np.vstack([s[:r, None] * vt[:r], 1e-6 * smax * null])
    c = np.concatenate([rhs, np.zeros(null.shape[0])])
    res = lsq_linear(C, c, bounds=(lower / d_, np.full(k, np.inf)), method="bvls", tol=1e-14, max_iter=1000)
    z = d_ * res.x
    active = (res.active_mask < 0) | (z <= lower + 1e-12 * np.maximum(np.abs(lower), d_ * 1e-6))
    z = np.maximum(z, lower)
    return z, active


def _block_scores(a, r, t, block_s, keep=None, shift=None) -> list:
    """Per-block scores ``sum_rows a^T r`` (k,) of one recording, blocks of ``block_s`` seconds
    (plus ``shift`` (k,) times the block's share of the rows, when given).

    ``keep``: the rows' grid indices (rows may have been left out); the blocks are
    ``block_s`` of grid time, blocks left without rows are skipped.
    """
    n = r.shape[0]
    if n == 0:
        return []
    idx = np.arange(n) if keep is None else np.asarray(keep) - int(keep[0])
    dt = float((t[-1] - t[0]) / idx[-1]) if n > 1 and idx[-1] > 0 else 1.0
    per = max(1, int(round(block_s / dt)))
    k = a.shape[-1]
    out = []
    span = int(idx[-1]) + 1
    for lo in range(0, span, per):
        hi = min(span, lo + per)
        rows = slice(*np.searchsorted(idx, [lo, hi]))
        m = rows.stop - rows.start
        if m == 0:  # a block of time inside a gap: no rows, no score
            continue
        score = np.einsum("nck,nc->k", a[rows].reshape(m, -1, k), r[rows].reshape(m, -1))
        if shift is not None:
            score = score + shift * (m / n)
        if hi - lo < per // 2 and out:  # a short tail joins the last block
            out[-1] = out[-1] + score
            continue
        out.append(score)
    return out


def _covariance_kind(covariance, n_blocks) -> str:
    if covariance not in COVARIANCES:
        raise ValueError(f"covariance must be one of {COVARIANCES}, got {covariance!r}")
    if covariance == "auto":
        return "cluster" if n_blocks >= uncertainty.MIN_CLUSTERS else "white"
    if covariance == "cluster" and n_blocks < 2:
        raise ValueError("covariance='cluster' needs at least two time blocks; use a shorter block_s")
    return covariance


def _decorrelation_step(d: RegressionData) -> int:
    """Samples between (nearly) independent filtered residuals: ``1 / (2 f_c)``, 1 without a filter."""
    if d.spec.method == "none" or d.t.shape[0] < 2:
        return 1
    fs = 1.0 / regression_data.grid_dt(d)
    return max(1, int(round(fs / (2.0 * d.spec.cutoff_hz))))


def _lag1(r, step=1) -> float:
    """Lag-1 autocorrelation of residual channels (n, c) subsampled every ``step`` samples (mean over channels)."""
    x = np.asarray(r, dtype=np.float64)[::step]
    x = x.reshape(x.shape[0], -1)
    if x.shape[0] < 3:
        return math.nan
    x = x - x.mean(axis=0)
    num = np.sum(x[1:] * x[:-1], axis=0)
    den = np.sum(x * x, axis=0)
    ok = den > 0
    return float(np.mean(num[ok] / den[ok])) if np.any(ok) else math.nan


def _row_coefficients(d: RegressionData, z, M, offset, used_cols, in_names, n_base_x) -> np.ndarray:
    """``c`` (q,) with the residual ``b - A z = [W | U | y] @ c`` of one recording's rows.

    ``A = [(W diag(used_cols)) M | -U]`` and ``b = y - W diag(used_cols) offset``, so
    ``c = [-used_cols (M z_x + offset) ; p ; 1]`` with ``p`` the input parameters in ``d.input_names``' order.
    """
    theta = used_cols * (M @ z[:n_base_x] + offset)
    p = [float(z[n_base_x + in_names.index(n)]) for n in d.input_names]
    return np.concatenate([-theta, np.asarray(p, dtype=np.float64), [1.0]])


def _fit_core(
    recordings,
    *,
    model: str = "rigid",
    fixed: Mapping | None = None,
    spec: FilterSpec | None = None,
    source: str = "auto",
    sign: str = "smooth",
    slope=DEFAULT_SLOPE,
    weighting="ols",
    geometry: Mapping | None = None,
    noise_sd=None,
    level: float = 0.95,
    rtol: float = uncertainty.DEFAULT_RTOL,
    cond_warn: float = uncertainty.DEFAULT_COND_WARN,
    max_rel_stderr: float | None = None,
    data: Sequence[RegressionData] | None = None,
    hold: str = "auto",
    covariance: str = "auto",
    block_s: float = DEFAULT_BLOCK_S,
    friction: str = "rolling",
    shared_friction: bool = False,
    damping: str = "none",
    com_offset: bool = False,
    ss_only: bool = False,
    low_speed: float = _low_speed.DEFAULT_LOW_SPEED,
    low_speed_margin: float = _low_speed.DEFAULT_MARGIN_S,
    adequacy: bool = True,
    assumed=None,
) -> Estimate:
    """Identify the base parameters of one robot from one or more recordings by least squares.

    (The work of :func:`fit_least_squares` once the data are prepared; with
    ``ss_only`` it returns only the weighted residual sum of squares, a float:
    for the delay profile and the zero-power choice.)

    Args:
        recordings: a :class:`mecjax.recording.Recording` or a sequence of them
            (one robot: the same geometry), uniformly sampled.
        model: ``"rigid"`` or ``"paper"``.
        fixed: known physical values, e.g. ``{"m_pc": 3.6}`` (see
            :func:`~identification.base_parameters.resolve_fixed`).
        spec: the zero-phase filter (default Butterworth, 5 Hz, order 4).
        source: the motion group to differentiate (``"auto"``: phi, else phi_dot, else pose).
        sign, slope: the friction sign of the model: ``"smooth"`` or ``"exact"``, or a
            sign law (``mecjax.friction.SmoothSign(slope)``, ``ExactSign()``, your own).
        weighting: ``"ols"``, ``"per_recording"``, or a sequence of one weight per recording.
        geometry: overrides of the recordings' geometry.
        noise_sd: known torque noise sd [N m] (one number, or one per recording)
            for the Cramer-Rao bound in ``extra``; the covariance itself always
            uses the estimated noise.
        level: confidence level of the intervals.
        rtol, cond_warn: rank tolerance and ill-conditioning threshold (column-scaled).
        max_rel_stderr: see :func:`~identification.base_parameters.physical_estimates`.
        data: prepared :class:`RegressionData` instead of recordings (e.g.
            from :func:`prepare_arrays` with exact derivatives); then
            ``geometry`` is required.
        hold: how the torques were held between samples, see :func:`prepare`
            (``"auto"``: each recording's own ``torque_hold``).
        covariance: ``"cluster"`` (the cluster-robust sandwich over time
            blocks of ``block_s`` seconds, robust to residuals correlated in
            time: model error), ``"white"`` (the sandwich for white torque
            noise through the filter), or ``"auto"`` (default): cluster-robust
            when there are at least :data:`~identification.uncertainty.MIN_CLUSTERS`
            blocks, else white.
        block_s: the blocks' length [s] (default 1 s, the output-error segments').
        friction: the friction law, one of :data:`mecjax.friction.FRICTION_FAMILIES`:
            ``"rolling"`` (the paper's ``N f sgn(phi_dot_i)``), ``"coulomb"``
            (per-wheel ``tau_c,i sgn(phi_dot_i)`` instead; ``f`` is then reported as
            the equivalent rolling coefficient ``mean(tau_c) / N``) or
            ``"coulomb-viscous"`` (also per-wheel viscous ``b_i phi_dot_i``). The
            coefficients are linear, bounded at 0 and reported in ``parameters``
            (``tau_c_1..4`` [N m], ``b_1..4`` [N m s/rad]).
        shared_friction: one Coulomb (and viscous) coefficient for all wheels
            (``tau_c``, ``b``) instead of one per wheel.
        damping: ``"none"`` (default) or ``"body"``: the platform's body-frame
            viscous damping ``D = diag(d_x, d_y, d_beta)`` (:mod:`mecjax.losses`),
            linear, bounded at 0 and reported in ``parameters`` (``d_x``, ``d_y``
            [N s/m], ``d_beta`` [N m s/rad]). Off by default: on a log without
            sideways sliding or turning it competes with the rolling friction.
        com_offset: see :func:`fit_least_squares`.
        low_speed, low_speed_margin: see :func:`fit_least_squares` (recordings only).
        adequacy: warn on the variance factor computed here (the given ``noise_sd``'s, else the
            design effect); ``False`` where the caller measures it against the sensors' noise
            (:func:`fit_least_squares`, :mod:`identification.ls_adequacy`).
        assumed: ``None``, or an assumed constant and the data prepared at its two
            perturbed values, ``(constant, data_plus, data_minus, geometry_plus,
            geometry_minus)`` (:func:`_assumed_gain_data`): the intervals then include its
            uncertainty (:mod:`identification.assumed_constants`, :func:`_constant_sensitivity`).

    Returns:
        :class:`~identification.result.Estimate` with ``method="ls"``.
    """
    if not jax.config.jax_enable_x64:
        warnings.warn("identification computes in float64: call jax.config.update('jax_enable_x64', True) first",
                      stacklevel=2)
    structure = base_parameters(model)
    sign, slope = resolve_sign(sign, slope)
    fixed = resolve_fixed(fixed or {})
    spec = FilterSpec() if spec is None else spec
    if data is None:
        if recordings is None:
            raise ValueError("give recordings or prepared data")
        recs = [recordings] if not isinstance(recordings, (list, tuple)) else list(recordings)
        if not recs:
            raise ValueError("give at least one recording")
        geoms = [regression_data.geometry_of(r, geometry) for r in recs]
        g = geoms[0]
        for i, gi in enumerate(geoms[1:], start=1):
            for k in g:
                if not math.isclose(g[k], gi[k], rel_tol=1e-9):
                    raise ValueError(
                        f"recording {i} has geometry {k} = {gi[k]}, recording 0 has {g[k]}: "
                        "recordings fitted together must be of one robot"
                    )
        data = [
            prepare(r, model, spec=spec, source=source, sign=sign, slope=slope, geometry=geometry,
                    name=f"recording {i}", hold=hold, friction=friction, shared_friction=shared_friction,
                    damping=damping, com_offset=com_offset, low_speed=low_speed, low_speed_margin=low_speed_margin)
            for i, r in enumerate(recs)
        ]
    else:
        if geometry is None:
            raise ValueError("prepared data need the geometry")
        g = check_geometry(geometry)
        data = list(data)
    n_rec = len(data)

    # free coordinates z of the substitution q = S z + c (nothing fixed: z = q = [m_pc, I_pc, I_k, m_pc f]),
    # theta = T q: the physical bounds are bounds on z itself
    T = structure.transform(g)
    sub = substitution(fixed)
    if com_offset and model != "rigid":
        raise ValueError(regressor.COM_NEEDS_RIGID)
    com = regressor.com_names(com_offset)
    extra_names = regressor.friction_names(friction, shared_friction) + regressor.damping_names(damping) + com
    n_x = len(extra_names)
    coulomb = friction != "rolling"
    base_free = sub.free
    if coulomb:
        if "f" in fixed:
            raise ValueError(f"fixed f and friction={friction!r} contradict: the Coulomb moments replace N f")
        base_free = tuple(n for n in sub.free if n != "m_pc_f")
    keep_cols = [sub.free.index(n) for n in base_free]
    n_c = (1 if shared_friction else 4) if coulomb else 0
    j_mf = LINEAR.index("m_pc_f")

    def linear_fn(zz):  # free coordinates -> q = [m_pc, I_pc, I_k, m_pc f]
        zb = zz[: len(base_free)]
        if not coulomb:
            return sub.linear(zb)
        S_b = jnp.asarray(sub.S[:, keep_cols], dtype=jnp.result_type(zz))
        # m_pc f of the equivalent rolling law: N f = mean(tau_c), m_pc f = 4 N f / g
        mf = jnp.sum(zz[len(base_free): len(base_free) + n_c]) * (4.0 / n_c) / g["g"]
        return S_b @ zb + jnp.asarray(sub.c, dtype=jnp.result_type(zz)) + mf * jnp.eye(4, dtype=jnp.result_type(zz))[j_mf]

    Mb = T @ sub.S[:, keep_cols]
    M = np.zeros((structure.size + n_x, len(base_free) + n_x))  # [theta; extra] = M z + offset
    M[: structure.size, : len(base_free)] = Mb
    M[structure.size:, len(base_free):] = np.eye(n_x)
    offset = np.concatenate([T @ sub.c, np.zeros(n_x)])
    z_names = tuple(base_free) + extra_names
    k = M.shape[1]
    if k == 0:
        raise ValueError("every parameter is fixed: nothing to identify")
    for d in data:
        _check_excitation(d)
        if d.W.shape[2] != structure.size + n_x:
            raise ValueError(f"prepared data {d.name!r} have {d.W.shape[2]} columns, friction={friction!r}, "
                             f"damping={damping!r} and com_offset={com_offset!r} need {structure.size + n_x}: prepare "
                             "them with the same friction, damping and com_offset")
    W_used = [d.W for d in data]
    used_cols = np.ones(structure.size + n_x)  # 0 for the columns left out below
    if coulomb:  # the per-wheel Coulomb columns replace the rolling one
        jm = structure.names.index("m_pc_f")
        used_cols[jm] = 0.0
        W_used = [w_.copy() for w_ in W_used]
        for w_ in W_used:
            w_[..., jm] = 0.0
    structural = []
    if damping != "none" and friction == "coulomb-viscous" and model == "rigid":
        # for no-slip motion a viscous moment b common to the wheels is the isotropic body damping
        # d = 4 b / rho^2 (1, 1, L^2) (J^T b J = 4 b / rho^2 diag(1, 1, L^2)): one direction of (b, d) is structure
        structural.append(
            "rigid model: a viscous wheel friction b common to all wheels acts as the body damping "
            "d_x = d_y = d_beta / L^2 = 4 b / rho^2, so b and d are determined only in combination; "
            "fit one of --friction coulomb-viscous and --damping body, or fix one")
    if model == "paper" and "I_k" in z_names:
        spin = float(np.sqrt(np.sum([d.counter_spin_ss for d in data]) / max(np.sum([d.motion_ss for d in data]), 1e-300)))
        if spin < COUNTER_SPIN_MIN:
            # I_k enters the paper model on its own only through counter-spinning wheels, which no-slip
            # motion lacks: its column is structure, not data, and is left out (m_pc, I_pc, I_k then
            # enter only through m_e and I_e)
            j = structure.names.index("I_k")
            used_cols[j] = 0.0
            W_used = [w.copy() for w in W_used]
            for w_ in W_used:
                w_[..., j] = 0.0
            structural.append(
                f"paper model: the wheels do not counter-spin in this data (n^T phi_ddot is {spin:.2%} of phi_ddot, "
                f"below {COUNTER_SPIN_MIN:.0%}), so m_pc, I_pc and I_k are determined only through "
                "m_e = m_pc + 4 I_k/rho^2 and I_e = I_pc + 4 I_k L^2/rho^2 (and f only through m_pc f); fix one of them "
                "to separate the others")
    A = [w_ @ M for w_ in W_used]  # (n, 4, k)
    b = [d.y - w_ @ offset for d, w_ in zip(data, W_used)]  # (n, 4)
    # free input parameters (identification.actuation): the torque y + U p moved to the regressor side
    in_names = []
    for d in data:
        in_names += [n for n in d.input_names if n not in in_names]
    n_base_x = k
    if in_names:
        for i, d in enumerate(data):
            u = np.zeros(d.y.shape + (len(in_names),))
            for j, n in enumerate(d.input_names):
                u[..., in_names.index(n)] = d.U[..., j]
            A[i] = np.concatenate([A[i], -u], axis=2)
        z_names = z_names + tuple(in_names)
        k = len(z_names)
        if not any(np.any(bi != 0) for bi in b):
            raise ValueError(_confounded_message(in_names))
    rows_info = regressor.ROWS_OF_INFORMATION[model]
    n_eff = np.array([d.y.shape[0] * rows_info * d.noise_gain for d in data])
    scale = _typical_scale(structure, z_names, g)
    lower = np.array([LOWER_BOUND_REL.get(n, 0.0) * s for n, s in zip(z_names, scale)])
    lower[[j for j, n in enumerate(z_names) if n == "delay" or n in regressor.COM_NAMES]] = -np.inf  # signed
    # errors in the variables (identification.motion_noise): the moments the motion noise adds to [A | b]
    eiv = [None if d.noise_xx is None
           else noise_correction.noise_moments_z(d, used_cols, M, offset, in_names, n_base_x, k) for d in data]
    has_eiv = any(e is not None for e in eiv)

    def eiv_sums(w):
        S_AA, S_Ab, S_bb = np.zeros((k, k)), np.zeros(k), 0.0
        for wi, e in zip(w, eiv):
            if e is not None:
                S_AA, S_Ab, S_bb = S_AA + wi * e[0], S_Ab + wi * e[1], S_bb + wi * e[2]
        return S_AA, S_Ab, S_bb

    def solve(w):
        As = np.concatenate([math.sqrt(wi) * a.reshape(-1, k) for wi, a in zip(w, A)])
        bs = np.concatenate([math.sqrt(wi) * bi.reshape(-1) for wi, bi in zip(w, b)])
        if has_eiv:  # bias-compensated: the square root of A^T A - S_AA and its right-hand side
            S_AA, S_Ab, _ = eiv_sums(w)
            As, bs = compensated_rows(As, bs, S_AA, S_Ab)
        cond = uncertainty.conditioning(As, names=z_names, rtol=rtol, scale=scale, zero_tol=1e-10,
                                        cond_warn=cond_warn)
        z, active = bounded_solve(As, bs, cond, lower)
        return z, cond, active, As

    if isinstance(weighting, str):
        if weighting not in WEIGHTINGS:
            raise ValueError(f"weighting must be one of {WEIGHTINGS} or one weight per recording, got {weighting!r}")
        w = np.ones(n_rec)
    else:
        w = np.asarray(weighting, dtype=np.float64).reshape(-1)
        if w.shape[0] != n_rec or np.any(~np.isfinite(w)) or np.any(w <= 0):
            raise ValueError(f"weighting must be {n_rec} positive finite weights, one per recording, got {weighting!r}")
    z, cond, active, rows_used = solve(w)
    residuals = [bi - a @ z for a, bi in zip(A, b)]
    ss = np.array([float(np.sum(r * r)) for r in residuals])
    dof_share = n_eff / n_eff.sum() * cond.rank
    if np.any(n_eff - dof_share <= 0):
        raise ValueError("too few samples to estimate the noise level of the torques")
    sigma2_i = ss / (n_eff - dof_share)  # each recording's raw torque noise variance
    if isinstance(weighting, str) and weighting == "per_recording" and n_rec > 1:
        w = 1.0 / np.maximum(sigma2_i, 1e-300)
        w = w / w.max()
        z, cond, active, rows_used = solve(w)
        residuals = [bi - a @ z for a, bi in zip(A, b)]
        ss = np.array([float(np.sum(r * r)) for r in residuals])
        sigma2_i = ss / (n_eff - dof_share)
    if ss_only:
        if has_eiv:  # the residual the noise-free rows would have: E||b - A z||^2 less the noise's share
            S_AA, S_Ab, S_bb = eiv_sums(w)
            return float(np.sum(w * ss) - (z @ S_AA @ z - 2.0 * z @ S_Ab + S_bb))
        return float(np.sum(w * ss))
    # pooled variance of a row of unit weight, and the white-noise sandwich covariance
    dof_total = float(n_eff.sum() - cond.rank)
    sigma2 = float(np.sum(w * ss) / dof_total)
    P, _ = uncertainty.information_pinv(rows_used, cond=cond)  # (A^T A - S_AA)^+ with the correction
    meat = np.zeros((k, k))
    for wi, a, di in zip(w, A, data):
        fa = regression_data.filter_transpose(a, di).reshape(-1, k)
        meat += wi * (fa.T @ fa)
    cov_white = sigma2 * (P @ meat @ P)
    # cluster-robust sandwich over time blocks (the residuals' correlation within a block is kept)
    scores = []
    for wi, a, r, d, e in zip(w, A, residuals, data, eiv):
        # bias-compensated scores: a^T r + (S_AA z - S_Ab), the correction shared by the blocks as their rows
        shift = None if e is None else wi * (e[0] @ z - e[1])
        scores.extend(_block_scores(wi * a, r, d.t, block_s, d.keep, shift))
    n_blocks = len(scores)
    cov_cluster = uncertainty.cluster_robust(P, np.array(scores)) if n_blocks > 1 else None
    kind = _covariance_kind(covariance, n_blocks)
    if kind == "cluster":
        cov_z = uncertainty.at_least(cov_cluster, cov_white, cond)
        dof = n_blocks - 1
    else:
        cov_z = cov_white
        dof = int(dof_total) if dof_total >= 1 else None
    design_effect = uncertainty.design_effect(cov_cluster, cov_white, cond) if cov_cluster is not None else math.nan
    cov_stat, dz_dc = cov_z, None
    if assumed is not None:  # an assumed model constant: its systematic uncertainty joins the covariance
        constant, data_p, data_m, g_p, g_m = assumed
        u_in = [a[..., n_base_x:] for a in A]  # the input columns do not depend on the geometry

        def gradient_at(data_c, geom):  # sum_i w_i A_i^T (A_i z - b_i) at the data and geometry of a constant
            T_c = structure.transform(geom)
            M_c = M.copy()
            M_c[: structure.size, : len(base_free)] = T_c @ sub.S[:, keep_cols]
            off_c = np.concatenate([T_c @ sub.c, np.zeros(n_x)])
            out = np.zeros(k)
            for wi, d, u_ in zip(w, data_c, u_in):
                w_ = d.W * used_cols
                a = np.concatenate([w_ @ M_c, u_], axis=2).reshape(-1, k)
                out += wi * a.T @ (a @ z - (d.y - w_ @ off_c).reshape(-1))
            return out

        dG = (gradient_at(data_p, g_p) - gradient_at(data_m, g_m)) / (g_p[constant.name] - g_m[constant.name])
        dz_dc = _constant_sensitivity(rows_used, cond, active, dG, rtol)
        cov_z = assumed_constants.widen(cov_z, dz_dc, constant)

    active_named = {n: bool(a) for n, a in zip(z_names, active)}
    bound_active = {"m_pc": active_named.get("m_pc", False), "I_pc": active_named.get("I_pc", False),
                    "I_k": active_named.get("I_k", False), "f": active_named.get("m_pc_f", False)}
    if coulomb:
        bound_active["f"] = bool(np.all(active[len(base_free): len(base_free) + n_c]))
    parameters, base = physical_estimates(
        structure, g, z, cov_z, cond, linear_fn, fixed=fixed, dof=dof, level=level, max_rel_stderr=max_rel_stderr,
        bound_active=bound_active,
    )
    parameters.update(_direct_estimates(extra_names[: n_x - len(com)], z, cov_z, cond, active, len(base_free), dof,
                                        level, max_rel_stderr))
    if com:
        parameters.update(_com_estimates(z, cov_z, cond, len(base_free) + n_x - len(com), linear_fn, fixed, g, dof,
                                         level))
    motor_names = [n for n in in_names if n != "delay"]
    parameters.update(_direct_estimates(motor_names, z, cov_z, cond, active, n_base_x, dof, level, max_rel_stderr))
    if coulomb:
        pe = parameters["f"]
        parameters["f"] = dataclasses.replace(pe, note=(pe.note + "; " if pe.note else "")
                                              + f"equivalent rolling coefficient mean(tau_c) / N of friction={friction!r}")
    warn = list(structural)
    if cond.warning:
        warn.append(cond.warning)
    if dz_dc is not None:
        stat, _ = physical_estimates(structure, g, z, cov_stat, cond, linear_fn, fixed=fixed, dof=dof, level=level,
                                     max_rel_stderr=max_rel_stderr, bound_active=bound_active)
        record = assumed_constants.physical_report(constant, z, dz_dc, linear_fn, parameters, stat, fixed)
        warn.append(record["note"])
    for name in bound_active:
        if parameters[name].bound_active and name not in fixed:  # (only determined parameters are marked)
            warn.append(f"{name} is at its physical bound ({parameters[name].value:.3g}): the data alone would put it "
                        "lower, a sign of model error or poor excitation")
    for name, pe in parameters.items():
        if not pe.identifiable and pe.note.startswith("poorly"):
            warn.append(f"{name}: {pe.note}")

    # fit statistics
    fit = {"recordings": []}
    fitted = []
    for i, (d, r, bi) in enumerate(zip(data, residuals, b)):
        rms_r = float(np.sqrt(np.mean(r * r)))
        rms_y = float(np.sqrt(np.mean(bi * bi)))
        fit["recordings"].append(
            {
                "name": d.name or f"recording {i}",
                "samples": int(d.n_total),
                "samples_used": int(d.y.shape[0]),
                "trimmed_each_end": int(d.keep[0]) if d.keep.size else 0,
                "motion_source": d.source,
                "torque_rms": rms_y,
                "residual_rms": rms_r,
                "residual_relative": rms_r / rms_y if rms_y > 0 else math.nan,
                "noise_sd_estimate": math.sqrt(max(sigma2_i[i], 0.0)),
                "weight": float(w[i]),
            }
        )
        pred = d.y - r  # filtered model torques (with fixed contributions)
        fitted.append({"t": d.t, "measured": d.y, "predicted": pred})
    all_r = np.concatenate([r.reshape(-1) for r in residuals])
    all_y = np.concatenate([bi.reshape(-1) for bi in b])
    fit["residual_rms"] = float(np.sqrt(np.mean(all_r**2)))
    y_rms = float(np.sqrt(np.mean(all_y**2)))
    fit["residual_relative"] = fit["residual_rms"] / y_rms if y_rms > 0 else math.nan
    fit["noise_sd_estimate"] = math.sqrt(sigma2)
    if noise_sd is not None:
        sds_ = np.broadcast_to(np.asarray(noise_sd, dtype=np.float64), (n_rec,))
        vf = float(np.sum(n_eff * sigma2_i) / np.sum(n_eff * sds_**2))
        vf_kind = "residual variance / the given torque noise variance"
    else:
        vf = design_effect
        vf_kind = ("design effect: cluster-robust / white-noise variance of the estimates (1 when the residuals "
                   "are white noise through the filter)")
    lag = [_lag1(r, _decorrelation_step(d)) for r, d in zip(residuals, data)]
    for rep, lag_i in zip(fit["recordings"], lag):
        rep["lag1_autocorrelation"] = lag_i
    fit["design_effect"] = design_effect
    fit["variance_factor"] = vf
    fit["variance_factor_meaning"] = vf_kind
    fit["groups"] = {
        "torque": {
            "rms": fit["residual_rms"],
            "relative_rms": fit["residual_relative"],
            "variance_factor": vf,
            "lag1_autocorrelation": float(np.nanmean(lag)) if lag else math.nan,
        }
    }
    fit["covariance"] = (f"cluster-robust sandwich over {n_blocks} blocks of {block_s:g} s" if kind == "cluster"
                         else "sandwich for white torque noise through the filter")
    fit["blocks"] = n_blocks
    # (fit_least_squares replaces this factor by the one against the sensors' noise, identification.ls_adequacy)
    if adequacy and np.isfinite(vf) and vf > uncertainty.VARIANCE_FACTOR_WARN:
        warn.append(uncertainty.model_error_warning(vf, "least squares"))
    fit["filter"] = spec.describe() if data and data[0].spec is spec else data[0].spec.describe()
    fit["target"] = "P tau (range part of the torques)" if model == "rigid" else "tau"

    extra = {
        "free": tuple(z_names),
        "z": z,
        "cov_z": cov_z,
        "singular_values": cond.singular_values,
        "condition_number_determined": cond.condition_number_determined,
        "base_identifiable": base["identifiable"],
        "base_stderr": base["stderr"],
        "base_ci95": base["ci95"],
        "base_expressions": structure.expressions,
        "fixed": fixed,
        "geometry": g,
        "fitted": fitted,
        "sign": sign,
        "slope": float(slope),
        "residual_ss": float(np.sum(w * ss)),
        "dof": dof,
        "variance_factor": vf,
        # per recording, c (q,) with residual = [W | U | y] @ c (the rows of its RegressionData: W, U in its
        # input_names, y): for the noise the sensors put in the residual (identification.ls_adequacy)
        "row_coefficients": [_row_coefficients(d, z, M, offset, used_cols, in_names, n_base_x) for d in data],
        "effective_rows": [float(x) for x in n_eff],
        "dof_share": [float(x) for x in dof_share],
    }
    if dz_dc is not None:
        extra["assumed_constants"] = {constant.name: record}
        extra["cov_z_statistical"] = cov_stat
    if noise_sd is not None:
        sds = np.broadcast_to(np.asarray(noise_sd, dtype=np.float64), (n_rec,))
        if np.any(~np.isfinite(sds)) or np.any(sds <= 0):
            raise ValueError(f"noise_sd must be positive torque standard deviations [N m], got {noise_sd!r}")
        raw = [d.W_raw.copy() for d in data]
        for w_, used in zip(raw, W_used):
            w_[..., np.all(used == 0, axis=(0, 1))] = 0.0  # the columns left out of the fit
        a_raw = [w_ @ M for w_ in raw]
        if in_names:
            for i, d in enumerate(data):
                u = np.zeros(d.y.shape + (len(in_names),))
                for j, n in enumerate(d.input_names):
                    u[..., in_names.index(n)] = d.U_raw[..., j]
                a_raw[i] = np.concatenate([a_raw[i], -u], axis=2)
        a_raw = np.concatenate([a_.reshape(-1, k) / sd for sd, a_ in zip(sds, a_raw)])
        crb_z = uncertainty.cramer_rao_bound(a_raw, 1.0, rtol=rtol)
        G = np.asarray(jax.jacfwd(lambda zz: structure.base_from_linear(linear_fn(zz), g))(jnp.asarray(z)))
        crb_theta = uncertainty.propagate(crb_z, G)
        extra["crb_cov_z"] = crb_z
        extra["crb_base_cov"] = crb_theta
        extra["crb_base_stderr"] = uncertainty.standard_errors(crb_theta)

    return Estimate(
        model=model,
        method="ls",
        base_names=structure.names,
        base_values=base["values"],
        base_cov=base["cov"],
        parameters=parameters,
        rank=cond.rank,
        condition_number=cond.condition_number,
        fit=fit,
        trace=[],
        warnings=warn,
        extra=extra,
    )


def _constant_sensitivity(rows, cond, active, dG, rtol) -> np.ndarray:
    """``dz/dc`` (k,) of the solution of the normal equations ``H z = A^T b`` to a constant ``c``.

    Implicit differentiation: the gradient ``G(z, c) = A(c)^T (A(c) z - b(c))`` is 0
    at the solution, so ``dz/dc = -H^+ dG/dc``, with ``H`` the (bias-compensated)
    normal matrix ``rows^T rows`` on the determined subspace of ``cond`` (undetermined
    directions do not move), and coordinates on an active bound held there.

    Args:
        rows: (n, k) the weighted (compensated) rows the solution was found from.
        cond: their :class:`~identification.uncertainty.Conditioning`.
        active: (k,) bools, the bounds active at the solution.
        dG: (k,) ``dG/dc`` at the solution.
        rtol: the rank tolerance (column-scaled singular values).

    Returns:
        (k,) ``dz/dc`` (SI per unit of ``c``).
    """
    active = np.asarray(active, bool)
    if not active.any():
        P, _ = uncertainty.information_pinv(rows, cond=cond)
        return -P @ dG
    free = ~active
    d_ = cond.column_scale
    a_s = rows * d_[None, :]
    a_s[:, list(cond.zero_columns)] = 0.0
    a_s = a_s[:, free]
    u, s, vt = np.linalg.svd(a_s, full_matrices=False)
    r = int(np.sum(s > rtol * (s[0] if s.size else 0.0))) if s.size else 0
    h_pinv = (vt[:r].T / s[:r] ** 2) @ vt[:r]
    out = np.zeros(rows.shape[1])
    out[free] = -d_[free] * (h_pinv @ (d_[free] * dG[free]))
    return out


def _assumed_gain_data(recs, data, motions, model, geometry, prepare_kw, d_hat, chosen):
    """The lateral gain's prior when it is assumed, and the data at ``g_y = 1 +- delta``.

    The prepared ``data`` with their regressor ``W`` (and ``W_raw``) rebuilt at the perturbed
    gains (the torques, input and delay columns and the motion noise's moments kept: the
    torque target ``P tau`` does not depend on the gain, the noise moments only at second order).

    Returns:
        ``None`` (the gain is given, or the paper's model), or ``(constant, data_plus, data_minus,
        geometry_plus, geometry_minus)`` for :func:`_fit_core`'s ``assumed``.
    """
    constant = assumed_constants.assumed_lateral_gain(
        [{**(r.geometry or {}), **(geometry or {})} for r in recs], model)
    if constant is None:
        return None
    out, geoms = [], []
    for c in (constant.value + constant.delta, constant.value - constant.delta):
        geom_c = {**(geometry or {}), constant.name: c}
        moved = []
        for i, (r, d, m) in enumerate(zip(recs, data, motions)):
            p = prepare(r, model, geometry=geom_c, name=d.name, motion=m, delay=d_hat,
                        zero_power=chosen[i] or "brake", **prepare_kw)
            moved.append(dataclasses.replace(d, W=p.W, W_raw=p.W_raw))
        out.append(moved)
        geoms.append(regression_data.geometry_of(recs[0], geom_c))
    return constant, out[0], out[1], geoms[0], geoms[1]


def _confounded_message(names) -> str:
    """Why a regression whose every torque is scaled by an unknown motor constant has no scale."""
    ratio = {"k_i": "k_i = G k_t eta", "k_v": "k_v = G k_t / R_a", "b_emf": "b_emf = G^2 k_t k_e / R_a"}
    return (
        "the torque scale and the mass scale are confounded: every torque is an unknown motor constant "
        f"({', '.join(ratio[n] for n in names if n in ratio)}) times the input, so any multiple of a solution fits "
        "as well and the data determine only ratios (m_pc / "
        f"{names[0]}, I_pc / {names[0]}, ...); weigh a mass (--fix m_pc=..., fixed={{'m_pc': ...}}) or give the "
        "motor constants (sidecar 'motor': gear_ratio, k_t, resistance)"
    )


# Default search range of the input delay [s] (``delay="auto"``).
DELAY_BOUNDS = (0.0, 0.2)


def fit_least_squares(
    recordings,
    *,
    model: str = "rigid",
    fixed: Mapping | None = None,
    spec: FilterSpec | None = None,
    source: str = "auto",
    sign: str = "smooth",
    slope=DEFAULT_SLOPE,
    weighting="ols",
    geometry: Mapping | None = None,
    noise_sd=None,
    level: float = 0.95,
    rtol: float = uncertainty.DEFAULT_RTOL,
    cond_warn: float = uncertainty.DEFAULT_COND_WARN,
    max_rel_stderr: float | None = None,
    data: Sequence[RegressionData] | None = None,
    hold: str = "auto",
    covariance: str = "auto",
    block_s: float = DEFAULT_BLOCK_S,
    friction: str = "rolling",
    shared_friction: bool = False,
    damping: str = "none",
    com_offset: bool = False,
    delay=0.0,
    delay_bounds=DELAY_BOUNDS,
    zero_power=None,
    efficiency: float | None = None,
    low_speed: float = _low_speed.DEFAULT_LOW_SPEED,
    low_speed_margin: float = _low_speed.DEFAULT_MARGIN_S,
    motion_noise="auto",
    noise_draws: int | None = None,
) -> Estimate:
    """Identify the base parameters of one robot from one or more recordings by least squares.

    Args:
        recordings: a :class:`mecjax.recording.Recording` or a sequence of them
            (one robot: the same geometry and motors). Sample times may be
            irregular and rows stale (:mod:`identification.differentiation`:
            the motion is interpolated onto a uniform grid through the fresh
            rows; rows inside stale gaps are left out and counted in
            ``fit["recordings"][i]["rows_dropped"]``). The input may be
            ``tau``, ``current`` or ``duty`` with ``voltage``
            (:mod:`identification.actuation`): unknown motor constants (``null``
            in the sidecar's ``motor``) are identified as the input parameters
            ``k_i = G k_t eta`` [N m/A] (current), ``k_v = G k_t / R_a``
            [N m/V] and ``b_emf = G^2 k_t k_e / R_a`` [N m s/rad] (duty),
            bounded at 0, with the motor constants they determine given the
            known ones (``k_t``, ``k_e``, ...). The torque scale is then
            confounded with the mass scale: fix a mass (``{"m_pc": ...}``) or
            give a motor constant, else ``ValueError``.
        model: ``"rigid"`` or ``"paper"``.
        fixed: known physical values, e.g. ``{"m_pc": 3.6}`` (see
            :func:`~identification.base_parameters.resolve_fixed`).
        spec: the zero-phase filter (default Butterworth, 5 Hz, order 4).
        source: the motion group to differentiate (``"auto"``: phi, else phi_dot, else twist, else pose).
        sign, slope: the friction sign of the model.
        weighting: ``"ols"``, ``"per_recording"``, or a sequence of one weight per recording.
        geometry: overrides of the recordings' geometry.
        noise_sd: known torque noise sd [N m] (one number, or one per recording)
            for the Cramer-Rao bound in ``extra``; the covariance itself always
            uses the estimated noise.
        level: confidence level of the intervals.
        rtol, cond_warn: rank tolerance and ill-conditioning threshold (column-scaled).
        max_rel_stderr: see :func:`~identification.base_parameters.physical_estimates`.
        data: prepared :class:`RegressionData` instead of recordings (e.g.
            from :func:`prepare_arrays` with exact derivatives); then
            ``geometry`` is required (and ``delay``, ``zero_power`` do not apply).
        hold: how the inputs were held between samples, see :func:`prepare`
            (``"auto"``: each recording's own ``meta["hold"]``, else zero-order hold).
        covariance: ``"cluster"`` (the cluster-robust sandwich over time
            blocks of ``block_s`` seconds, robust to residuals correlated in
            time: model error), ``"white"`` (the sandwich for white torque
            noise through the filter), or ``"auto"`` (default): cluster-robust
            when there are at least :data:`~identification.uncertainty.MIN_CLUSTERS`
            blocks, else white.
        block_s: the blocks' length [s] (default 1 s, the output-error segments').
        friction: the friction law, one of :data:`mecjax.friction.FRICTION_FAMILIES`:
            ``"rolling"`` (the paper's ``N f sgn(phi_dot_i)``), ``"coulomb"``
            (per-wheel ``tau_c,i sgn(phi_dot_i)`` instead; ``f`` is then reported as
            the equivalent rolling coefficient ``mean(tau_c) / N``) or
            ``"coulomb-viscous"`` (also per-wheel viscous ``b_i phi_dot_i``). The
            coefficients are linear, bounded at 0 and reported in ``parameters``
            (``tau_c_1..4`` [N m], ``b_1..4`` [N m s/rad]). With a duty input
            and unknown motor constants, viscous friction and the back-EMF
            damping ``b_emf`` act through the same wheel speeds: only their
            sum is determined on braking motors (reported as such).
        shared_friction: one Coulomb (and viscous) coefficient for all wheels
            (``tau_c``, ``b``) instead of one per wheel.
        damping: ``"none"`` (default) or ``"body"``: the platform's body-frame
            viscous damping ``D = diag(d_x, d_y, d_beta)`` (:mod:`mecjax.losses`),
            linear, bounded at 0 and reported in ``parameters`` (``d_x``, ``d_y``
            [N s/m], ``d_beta`` [N m s/rad]). Off by default: on a log without
            sideways sliding or turning it competes with the rolling friction.
        com_offset: also fit the centre of mass's offset from S (rigid model, off by default): the
            first moments ``m_pc_c_x``, ``m_pc_c_y`` [kg m] enter the inverse dynamics linearly
            (:func:`identification.regressor.com_columns`), unbounded (any sign), reported in
            ``parameters`` with their intervals, and with them ``c_x``, ``c_y`` [m] (the first moment
            over ``m_pc``, delta method) where ``m_pc`` is determined (or fixed). A first moment is
            "identifiable" when determined with a 95 % half-width of at most
            :data:`COM_PRECISION_REL` of ``m_pc (s_x + s_y)`` (``c`` to within 5 % of the lever; a
            relative rule is meaningless for a value that may be 0). The normal loads stay equal
            (per-wheel friction differences are ``friction="coulomb"``'s).
        delay: the input delay [s] (the input acting at ``t`` is the one logged
            at ``t - delay``; default 0), or ``"auto"``: estimated by profiling
            the residual over ``delay_bounds`` (a grid of half the sample
            interval, at most 41 points, then ``scipy.optimize.minimize_scalar``,
            bounded, around the best point), with its standard error and
            interval from the linearised regression at the optimum (the
            delay's sensitivity column added to the regressor, same
            covariance as the other parameters). Reported in
            ``extra["delay"]`` (and ``parameters["delay"]`` unless it is 0 and fixed).
        delay_bounds: ``(low, high)`` [s], the range ``delay="auto"`` searches.
        zero_power: what the motor drivers do at zero duty, ``"brake"`` or
            ``"coast"`` (one for all, or a sequence with one per recording;
            ``None`` (default): each recording's ``motor["zero_power"]``, and
            where that is not given both are fitted and the smaller residual
            chosen, both residuals reported in ``fit["recordings"][i]["zero_power"]``).
        efficiency: gearbox efficiency of current inputs (``tau = G k_t eta i``; default: each sidecar's
            ``motor["efficiency"]``, else 1).
        low_speed: the low-speed rows [rad/s] (:mod:`identification.low_speed`): every
            sample at which some wheel's filtered speed is below it, or reverses, is left
            out after the filter (default 0: none; 0.5 rad/s,
            :data:`~identification.low_speed.STICTION_LOW_SPEED`, on logs whose wheels
            stick: see :data:`~identification.low_speed.DEFAULT_LOW_SPEED` why it is
            not the default). The friction law (4.2), ``N f tanh(5 phi_dot)``,
            applies where the wheels turn (``tanh`` saturated); a slow or sticking
            wheel's friction is anything within ``+-N f``, not what (4.2) says, and
            biases ``f`` and ``I_k`` on data with stiction (MuJoCo's joint friction,
            real wheels). Reported in ``fit["low_speed"]`` and per recording in
            ``fit["recordings"][i]["low_speed"]`` (rows left out, rows kept).
            Recordings only (prepared ``data`` are used as given).
        low_speed_margin: also leave out every sample within this many seconds of
            a low-speed one [s] (default 0).
        motion_noise: errors in the variables (:mod:`identification.motion_noise`): the regressor
            is built from the measured, noisy motion, which biases ordinary least squares (attenuation).
            ``"auto"`` (default): the white-noise sd of the motion group used is estimated from each
            recording's third divided differences and the fit is bias-compensated, ``(A^T A - S_AA) z =
            A^T b - S_Ab`` with the noise moments ``S`` measured by ``noise_draws`` perturbations of the
            recorded motion through the whole pipeline (the delay profile and the zero-power choice
            use the same corrected residual; nothing is done where the noise is below
            :data:`identification.motion_noise.EIV_NEGLIGIBLE` of every column's energy); ``"none"``:
            ordinary least squares; or
            the sds themselves (one number, one per column of the motion group in its units, or a
            sequence of those, one per recording). Reported in ``fit["recordings"][i]["motion_noise"]``.
        noise_draws: perturbations for ``motion_noise`` (default
            :data:`identification.motion_noise.DEFAULT_DRAWS`).

    Returns:
        :class:`~identification.result.Estimate` with ``method="ls"``; a not-identifiable, implausible ``I_pc``
        reported at its geometry prior (:func:`identification.plausible.report_plausible`,
        ``extra["held_at_start"]``).
    """
    noise_draws = noise_correction.DEFAULT_DRAWS if noise_draws is None else int(noise_draws)
    if noise_draws < 1:
        raise ValueError(f"noise_draws must be a positive number of perturbations, got {noise_draws!r}")
    common = dict(model=model, fixed=fixed, spec=spec, sign=sign, slope=slope, weighting=weighting,
                  noise_sd=noise_sd, level=level, rtol=rtol, cond_warn=cond_warn, max_rel_stderr=max_rel_stderr,
                  covariance=covariance, block_s=block_s, friction=friction, shared_friction=shared_friction,
                  damping=damping, com_offset=com_offset)
    if data is not None:
        if (isinstance(delay, str) or delay != 0.0) or zero_power is not None:
            raise ValueError("delay and zero_power apply to recordings, not to prepared data")
        est = _fit_core(None, data=data, geometry=geometry, source=source, hold=hold, **common)
        return plausible.report_plausible(est, est.extra["geometry"])
    if recordings is None:
        raise ValueError("give recordings or prepared data")
    recs = [recordings] if not isinstance(recordings, (list, tuple)) else list(recordings)
    if not recs:
        raise ValueError("give at least one recording")
    geoms = [regression_data.geometry_of(r, geometry) for r in recs]
    g = geoms[0]
    for i, gi in enumerate(geoms[1:], start=1):
        for key in g:
            if not math.isclose(g[key], gi[key], rel_tol=1e-9):
                raise ValueError(
                    f"recording {i} has geometry {key} = {gi[key]}, recording 0 has {g[key]}: "
                    "recordings fitted together must be of one robot"
                )
    _check_same_motors(recs)
    spec = FilterSpec() if spec is None else spec
    common["spec"] = spec
    auto = isinstance(delay, str)
    if auto and delay != "auto":
        raise ValueError(f"delay must be a number of seconds or 'auto', got {delay!r}")
    if not auto and not math.isfinite(float(delay)):
        raise ValueError(f"delay must be a finite number of seconds or 'auto', got {delay!r}")
    lo_d, hi_d = (float(x) for x in delay_bounds)
    if auto and not (math.isfinite(lo_d) and math.isfinite(hi_d) and lo_d < hi_d):
        raise ValueError(f"delay_bounds must be (low, high) seconds with low < high, got {delay_bounds!r}")
    motions = [differentiation.wheel_motion(r, spec, source) for r in recs]
    zp = _zero_power_choices(recs, zero_power)
    sds = [noise_correction.motion_noise_sd(r, m, motion_noise, i) for i, (r, m) in enumerate(zip(recs, motions))]
    moments = {}

    base = [prepare(r, model, spec=spec, source=source, sign=sign, slope=slope, geometry=geometry,
                    name=f"recording {i}", hold=hold, friction=friction, shared_friction=shared_friction,
                    damping=damping, com_offset=com_offset, delay=0.0, efficiency=efficiency, motion=m,
                    low_speed=low_speed, low_speed_margin=low_speed_margin)
            for i, (r, m) in enumerate(zip(recs, motions))]

    def with_noise(i, data_i, d, zp_i, final):
        """``data_i`` with the motion noise's moments (computed once per zero power; coasting
        motors' depend on the delay through the zero-duty mask: redone at the final delay)."""
        if sds[i] is None:
            return data_i
        key = (i, zp_i, d if (final and zp_i == "coast") else None)
        if key not in moments:
            moments[key] = noise_correction.noise_xx(
                recs[i], motions[i], sds[i], noise_draws, model=model, spec=spec, sign=sign, slope=slope,
                geometry=geometry, hold=hold, friction=friction, shared_friction=shared_friction, damping=damping,
                com_offset=com_offset, delay=d, zero_power=zp_i, efficiency=efficiency, keep=data_i.keep)
        return dataclasses.replace(data_i, noise_xx=moments[key])

    def prepared(d, zps, final=False):  # the motion's rows are the same at every delay and zero power: redo the inputs
        return [with_noise(i, regression_data.with_inputs(b_, r, m, model, spec, d, zps[i] or "brake", efficiency), d,
                           zps[i] or "brake", final)
                for i, (b_, r, m) in enumerate(zip(base, recs, motions))]

    def ss_of(d, zps):
        return _fit_core(None, data=prepared(d, zps), geometry=g, ss_only=True, **common)

    d0 = lo_d if auto and not (lo_d <= 0.0 <= hi_d) else (0.0 if auto else float(delay))
    tie = "coast" if friction == "coulomb-viscous" else "brake"
    chosen, zp_report = _choose_zero_power(recs, zp, lambda zps: ss_of(d0, zps), tie)
    profile = None
    if auto:
        d_hat, profile = _profile_delay(lambda d: ss_of(d, chosen), recs, lo_d, hi_d)
        chosen, zp_report = _choose_zero_power(recs, zp, lambda zps: ss_of(d_hat, zps), tie)
    else:
        d_hat = float(delay)
    data_f = prepared(d_hat, chosen, final=True)
    if auto:
        est0 = _fit_core(None, data=data_f, geometry=g, **common)
        data_f = _with_delay_column(data_f, prepared, d_hat, chosen, est0, recs)
    assumed = _assumed_gain_data(recs, data_f, motions, model, geometry,
                                 dict(spec=spec, source=source, sign=sign, slope=slope, hold=hold, friction=friction,
                                      shared_friction=shared_friction, damping=damping, com_offset=com_offset,
                                      efficiency=efficiency, low_speed=low_speed, low_speed_margin=low_speed_margin), d_hat, chosen)
    est = _fit_core(None, data=data_f, geometry=g, adequacy=False, assumed=assumed, **common)
    est = _finish(est, data_f, recs, d_hat, auto, profile, zp_report, (lo_d, hi_d), level, friction)
    noise_correction.report_noise(est, data_f, sds, motions, noise_draws)

    def moments_at(i, sd):  # the motion noise's row moments at level sd (the correction's own where the same)
        d = data_f[i]
        if d.noise_xx is not None and sds[i] is not None and np.allclose(sd, sds[i], rtol=1e-9, atol=0.0):
            return d.noise_xx
        from .ls_adequacy import DRAWS

        return noise_correction.noise_xx(
            recs[i], motions[i], sd, DRAWS, model=model, spec=spec, sign=sign, slope=slope, geometry=geometry,
            hold=hold, friction=friction, shared_friction=shared_friction, damping=damping, com_offset=com_offset,
            delay=d_hat, zero_power=chosen[i] or "brake", efficiency=efficiency, keep=d.keep, min_share=-1.0)

    _adequacy(est, data_f, recs, motions, sds, moments_at, noise_sd=noise_sd, motion_given=not isinstance(
        motion_noise, str), model=model, spec=spec, delay=d_hat, zero_power=chosen, efficiency=efficiency)
    gain = kinematic_gain.fit_warning(recs, spec, geometry)
    if gain:
        est.warnings.append(gain)
    # an undetermined, implausible value is reported at its prior (identification.plausible)
    return plausible.report_plausible(est, g)


def _adequacy(est, data, recs, motions, sds, moments_at, *, noise_sd, motion_given, model, spec, delay, zero_power,
              efficiency) -> None:
    """The variance factor against the sensors' noise (:mod:`identification.ls_adequacy`), in ``est``."""
    from . import ls_adequacy

    given = [None] * len(recs) if noise_sd is None else list(np.broadcast_to(np.asarray(noise_sd, float), (len(recs),)))
    ins, mos, e_in, e_mo, ss = [], [], [], [], []
    for i, (d, r, m, c) in enumerate(zip(data, recs, motions, est.extra["row_coefficients"])):
        ins.append(ls_adequacy.input_noise_sd(r, given[i]))
        mos.append(ls_adequacy.motion_noise_level(r, m, sds[i], motion_given))
        ss.append(float(np.sum(ls_adequacy._residual(d, *ls_adequacy._split(c, d)) ** 2)))
        sd_in, sd_mo = ins[i]["sd"], mos[i]["sd"]
        e_in.append(math.nan if sd_in is None else 0.0 if not np.any(sd_in > 0) else ls_adequacy.input_noise_variance(
            r, d, m, c, sd_in, ins[i]["group"], model=model, spec=spec, delay=delay,
            zero_power=zero_power[i] or "brake", efficiency=efficiency))
        e_mo.append(math.nan if sd_mo is None else 0.0 if not np.any(sd_mo > 0)
                    else ls_adequacy.motion_noise_variance(moments_at(i, sd_mo), c, d))
    ls_adequacy.report(est, ss, ins, mos, e_in, e_mo)


def _check_same_motors(recs) -> None:
    """Recordings of one robot have one set of motor constants."""
    from . import actuation

    first = None
    for i, r in enumerate(recs):
        if r.input_kind == "tau":
            continue
        m = {k: (r.motor or {}).get(k) for k in actuation.MOTOR_CONSTANTS}
        if first is None:
            first = (i, m)
        elif m != first[1]:
            raise ValueError(f"recording {i} has the motor constants {m}, recording {first[0]} has {first[1]}: "
                             "recordings fitted together must be of one robot")


def _zero_power_choices(recs, zero_power) -> list:
    """Per recording: ``"brake"``, ``"coast"``, or ``None`` (to be chosen from the data)."""
    from . import actuation

    if zero_power is None:
        return [(r.motor or {}).get("zero_power") for r in recs]
    zps = [zero_power] * len(recs) if isinstance(zero_power, str) else list(zero_power)
    if len(zps) != len(recs):
        raise ValueError(f"zero_power must be one value or one per recording ({len(recs)}), got {zero_power!r}")
    for z in zps:
        if z is not None and z not in actuation.ZERO_POWER:
            raise ValueError(f"zero_power must be 'brake', 'coast' or None, got {z!r}")
    return zps


def _choose_zero_power(recs, zps, ss_of, tie="brake") -> tuple[list, list]:
    """Choose brake or coast for each duty recording that does not say, by the smaller residual.

    Where the two residuals are within 1 % (not determined), the choice is ``tie``, not the smaller of
    two residuals that may differ only by rounding (the choice would then depend on how the program
    was compiled): ``"coast"`` where viscous friction is fitted (braking is coasting with the viscous
    friction ``b_emf`` added: coasting keeps the columns apart and carries the sum in ``b``), else
    ``"brake"``.
    """
    from . import actuation

    chosen = [z or "brake" for z in zps]
    report = []
    for i, r in enumerate(recs):
        if r.input_kind != "duty":
            report.append(None)
            continue
        if zps[i] is not None:
            report.append({"value": zps[i], "given": True})
            continue
        if not actuation.has_zero_duty(r):
            report.append({"value": "brake", "given": False,
                           "note": "the duty is never exactly 0, where brake and coast differ: not determined"})
            continue
        ss = {}
        for mode in actuation.ZERO_POWER:
            trial = list(chosen)
            trial[i] = mode
            ss[mode] = ss_of(trial)
        close = abs(ss["brake"] - ss["coast"]) <= 0.01 * max(ss.values())
        best = tie if close else min(ss, key=ss.get)
        chosen[i] = best
        report.append({"value": best, "given": False, "residual_ss": ss,
                       "note": ("brake and coast fit the data equally well (residuals within 1 %): not determined"
                                if close else "chosen by the smaller least-squares residual")})
    return chosen, report


def _profile_delay(ss_of, recs, lo, hi) -> tuple[float, dict]:
    """The delay minimising the residual: a grid over ``[lo, hi]``, then a bounded scalar search."""
    from scipy.optimize import minimize_scalar

    h = min(float(np.mean(np.diff(r.t))) for r in recs)
    step = max(0.5 * h, (hi - lo) / 40.0)
    grid = np.arange(lo, hi + 0.5 * step, step)
    grid = grid[grid <= hi + 1e-12]
    ss = np.array([ss_of(float(d)) for d in grid])
    j = int(np.argmin(ss))
    a, b = grid[max(j - 1, 0)], grid[min(j + 1, grid.size - 1)]
    res = minimize_scalar(ss_of, bounds=(a, b), method="bounded", options={"xatol": min(1e-4, 0.02 * step)})
    d_hat = float(res.x) if res.fun <= ss[j] else float(grid[j])
    return d_hat, {"delays": grid.tolist(), "residual_ss": ss.tolist(), "step": step}


def _with_delay_column(data, prepared, d_hat, chosen, est0, recs) -> list:
    """Prepared data with the delay's sensitivity column (the torque's derivative in the delay) added to ``U``.

    Central differences at ``d_hat +- h/2`` (``h`` the grid spacing): the
    held inputs' cell averages are piecewise linear in the delay.
    """
    p = {n: float(v) for n, v in zip(est0.extra["free"], est0.extra["z"])}
    h = min(regression_data.grid_dt(d) for d in data) if data else 1e-3
    eps = 0.5 * h
    plus, minus = prepared(d_hat + eps, chosen), prepared(d_hat - eps, chosen)
    out = []
    for d, dp, dm in zip(data, plus, minus):
        col = dp.y - dm.y
        col_raw = dp.y_raw - dm.y_raw
        for j, n in enumerate(d.input_names):
            col = col + p.get(n, 0.0) * (dp.U[..., j] - dm.U[..., j])
            col_raw = col_raw + p.get(n, 0.0) * (dp.U_raw[..., j] - dm.U_raw[..., j])
        col, col_raw = col / (2 * eps), col_raw / (2 * eps)
        U = col[..., None] if d.U is None else np.concatenate([d.U, col[..., None]], axis=2)
        U_raw = col_raw[..., None] if d.U_raw is None else np.concatenate([d.U_raw, col_raw[..., None]], axis=2)
        noise_xx = d.noise_xx
        if noise_xx is not None:  # the delay column (the held inputs' change) carries no motion noise
            j = noise_xx.shape[0] - 1  # before y
            noise_xx = np.insert(np.insert(noise_xx, j, 0.0, axis=0), j, 0.0, axis=1)
        out.append(dataclasses.replace(d, U=U, U_raw=U_raw, input_names=tuple(d.input_names) + ("delay",),
                                       noise_xx=noise_xx))
    return out


def _finish(est, data, recs, d_hat, auto, profile, zp_report, bounds, level, friction) -> Estimate:
    """Attach the delay, zero power, input and stale-row reports and the derived motor constants."""
    from . import actuation

    free = list(est.extra["free"])
    z, cov = np.asarray(est.extra["z"]), np.asarray(est.extra["cov_z"])
    dof = est.extra.get("dof")
    q = uncertainty.quantile(level, dof)
    if auto and "delay" in free:
        j = free.index("delay")
        value = d_hat + float(z[j])
        se = math.sqrt(max(float(cov[j, j]), 0.0))
        delay = {"value": value, "stderr": se, "ci95": [value - q * se, value + q * se], "fixed": False,
                 "method": "profile of the residual over the delay, refined by a bounded scalar search; interval "
                           "from the linearised regression (delay sensitivity column)",
                 "bounds": list(bounds), "profile": profile}
        if not (bounds[0] < d_hat < bounds[1]) or abs(d_hat - bounds[0]) < 1e-9 or abs(d_hat - bounds[1]) < 1e-9:
            est.warnings.append(f"the delay estimate {d_hat:.4g} s is at the end of the range searched {bounds}: "
                                "widen delay_bounds")
    else:
        delay = {"value": d_hat, "stderr": 0.0, "ci95": [d_hat, d_hat], "fixed": True}
    est.extra["delay"] = delay
    if auto or d_hat != 0.0:
        est.parameters["delay"] = ParameterEstimate(
            delay["value"], delay["stderr"], tuple(delay["ci95"]), True, fixed=not auto,
            note="input delay: the input acting at t is the one logged at t - delay")
    # derived motor constants, by the delta method
    acts = [actuation.actuation(r.input_kind, r.motor, d.info.get("input", {}).get("efficiency"))
            for r, d in zip(recs, data)]
    done = set()
    for act in acts:
        if not act.names or act.kind in done:
            continue
        done.add(act.kind)
        idx = [free.index(n) for n in act.names]

        def derived(zz, act=act, idx=idx):
            return actuation.derived_constants(act, {n: zz[j] for n, j in zip(act.names, idx)})

        zj = jnp.asarray(z)
        vals = derived(zj)
        for name, v in vals.items():
            grad = np.asarray(jax.grad(lambda zz, name=name: derived(zz)[name])(zj))
            v = float(v)
            ok = all(est.parameters[n].identifiable for n in act.names if n in est.parameters)
            se = math.sqrt(max(float(grad @ cov @ grad), 0.0))
            est.parameters[name] = ParameterEstimate(
                v if ok else math.nan, se if ok else math.nan,
                (max(v - q * se, 0.0), v + q * se) if ok else (math.nan, math.nan), ok,
                note=f"motor constant from {', '.join(act.names)} and the known constants")
    if "b_emf" in free and friction == "coulomb-viscous":
        est.warnings.append(
            "viscous friction b and the back-EMF damping b_emf both act through the wheel speeds: on braking motors "
            "only their sum is determined, and braking is the same as coasting with the viscous friction b_emf added, "
            "so zero_power is not determined either (give the motor constants or zero_power, or fit "
            "friction='coulomb')")
        tied = [r for r in zp_report if r is not None and not r.get("given") and "not determined" in r.get("note", "")]
        if tied:  # coasting chosen on the tie: b carries the sum b + b_emf, neither is determined alone
            viscous = [n for n in (*regressor.friction_names(friction, True), *regressor.friction_names(friction))
                       if not n.startswith("tau_c")]
            for name in [n for n in (*viscous, "b_emf") if n in est.parameters]:
                pe = est.parameters[name]
                est.parameters[name] = dataclasses.replace(
                    pe, identifiable=False,
                    note="only b + b_emf is determined (zero_power is not: coasting assumed, so b carries the sum)"
                         + (f"; {pe.note}" if pe.note else ""))
    # per-recording reports
    for i, (d, rep) in enumerate(zip(data, est.fit["recordings"])):
        rep.update({k: v for k, v in d.info.items() if k != "zero_power"})
        rep["rows_dropped"] = int(d.rows_dropped)
        if zp_report[i] is not None:
            zr = dict(zp_report[i])
            if "residual_ss" in zr:
                n = max(sum(dd.y.size for dd in data), 1)  # the joint fit's rows
                # (less the motion noise's expected share where corrected: can be about 0 for a fit to the noise level)
                zr["residual_rms"] = {m: math.sqrt(max(v, 0.0) / n) for m, v in zr.pop("residual_ss").items()}
            rep["zero_power"] = zr
        if d.info.get("stale_rows") and d.rows_dropped:  # (stale rows in the trimmed ends change nothing)
            est.warnings.append(f"recording {i}: {d.info['stale_rows']} stale rows (motion repeated while the inputs "
                                f"changed) treated as missing: {d.rows_dropped} regression rows left out")
    est.fit["delay"] = {k: v for k, v in delay.items() if k != "profile"}
    ls_info = [d.info["low_speed"] for d in data if "low_speed" in d.info]
    if ls_info:
        est.fit["low_speed"] = {"threshold": ls_info[0]["threshold"], "margin_s": ls_info[0]["margin_s"],
                                "rows_dropped": sum(x["rows_dropped"] for x in ls_info),
                                "rows_kept": sum(x["rows_kept"] for x in ls_info)}
    return est
