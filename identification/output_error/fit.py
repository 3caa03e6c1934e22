"""The public fit, :func:`fit_output_error`, and the :class:`~identification.Estimate` it returns."""

from __future__ import annotations

import dataclasses
import time
import warnings

import jax
import jax.numpy as jnp
import numpy as np

from mecjax.friction import resolve as resolve_sign
from mecjax.params import check_model

from .covariance import _covariance, _group_statistics
from .data import GEOMETRY, _check_motion, _geometry, _prepare, _resolve_hold
from .normal_equations import _evaluate, _layout, _pack, _unpack
from .optimiser import _levenberg_marquardt, _optax_fit
from .options import METHODS, OutputErrorOptions
from .parameterisation import (PHYSICAL, Coordinates, _complement, _coordinates, _default_init,
                               _imprecise_directions, _linear_jit, _physical_values, _robot, _structural_holds,
                               _weak_directions)
from ..result import Estimate

__all__ = ["fit_output_error"]

def fit_output_error(
    recordings,
    model: str = "rigid",
    init=None,
    fixed=None,
    method: str = "lm",
    segments: int | None = None,
    weights: dict | None = None,
    max_iter: int = 100,
    progress: bool = False,
    *,
    integrator: str = "rk4",
    sign: str = "smooth",
    slope: float = 10.0,
    ftol: float = 1e-12,
    xtol: float = 1e-10,
    learning_rate: float = 1e-2,
    torque_sd=None,
    hold: str = "auto",
    friction: str = "rolling",
) -> Estimate:
    """Fit the model's parameters to recorded motion by simulation error.

    Args:
        recordings: a :class:`mecjax.recording.Recording`, or a sequence of them
            (several runs of one robot, fitted together with shared parameters),
            each uniformly sampled, with geometry ``R, r, s_x, s_y, g``.
        model: ``"rigid"`` or ``"paper"``.
        init: start values, a dict with some of ``m_pc, I_pc, I_k, f`` (SI), a
            :class:`~mecjax.RobotParams` or an :class:`Estimate` (e.g. from
            least squares). Missing values come from least squares when it is
            available, else the paper's robot.
        fixed: known values, a dict with some of ``m_pc, I_pc, I_k, f`` (or the
            pairs ``m_p, m_k`` / ``I_pzp, I_kzp``); they are held, not fitted.
        method: ``"lm"`` (Levenberg-Marquardt, default), ``"lbfgs"`` or
            ``"adam"`` (optax).
        segments: the number of multiple-shooting segments per recording
            (``1``: single shooting), or ``None`` (default) for one segment per
            :data:`AUTO_SEGMENT_S` (1 s) of recording.
        weights: noise standard deviations per motion group, e.g.
            ``{"phi": 4e-4, "pose": (1e-3, 1e-3, 2e-3)}`` [rad, rad/s, m, rad];
            residuals are divided by them. Default: from the recording's
            ``meta["noise"]`` (encoder counts, speed and pose sd), else defaults.
        max_iter: iteration limit.
        progress: print one line per iteration to stderr.
        integrator: the rollout's method (``"rk4"`` default, as the simulator).
        sign, slope: the friction sign function (as :func:`mecjax.rollout`: a string
            or a sign law, ``mecjax.friction.SmoothSign(slope)``, ``ExactSign()``).
        ftol, xtol: stop when the relative cost decrease is below ``ftol`` and
            the largest log-parameter step below ``xtol``.
        learning_rate: Adam's step size (scaled variables).
        hold: how the recorded torque samples act between samples: ``"zoh"``
            (each held over its interval: what a motor controller applies and a
            log records), ``"linear"`` (interpolated: samples of a continuous
            torque signal), or ``"auto"`` (default): the recording's
            ``meta["hold"]`` when it says (``mecjax.simulation`` writes it;
            ``None`` there means a continuous torque function, taken as
            ``"linear"``), else ``"zoh"``.
        torque_sd: noise sd [N m] of the recorded torques (one number, or one
            per recording); default: the recording's ``meta["noise"]``
            (``torque_sd_total``), else unknown. The simulation is driven by
            the *recorded* torques, so their noise acts as process noise:
            with it known, the covariance is the sandwich
            ``A^-1 (A + sigma_tau^2 G G^T) A^-1`` (``A = J^T J``,
            ``G = J^T dr/dtau``); unknown, it is ``A^-1`` times the
            a-posteriori variance factor.
        friction: the friction law; output error simulates the mecjax models,
            whose friction is the paper's rolling law, so only ``"rolling"``
            is accepted here (the per-wheel Coulomb and viscous families are
            fitted by :func:`~identification.least_squares.fit_least_squares`).

    Returns:
        :class:`~identification.Estimate` with ``method="output-error"``; its
        ``extra`` holds the Cramer-Rao bound, the variance factor, the
        optimiser's statistics and the estimated initial states.
    """
    check_model(model)
    sign, slope = resolve_sign(sign, slope)  # a sign law (SmoothSign(slope), ExactSign()) or its alias
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    from mecjax.friction import FRICTION_FAMILIES

    if friction not in FRICTION_FAMILIES:
        raise ValueError(f"friction must be one of {FRICTION_FAMILIES}, got {friction!r}")
    if friction != "rolling":
        raise ValueError(
            f"friction={friction!r}: output error simulates the mecjax models, whose friction is the rolling law "
            "N f sgn(phi_dot); the Coulomb and viscous families are fitted by least squares (fit_least_squares)")
    if int(max_iter) != max_iter or max_iter < 1:
        raise ValueError(f"max_iter must be a positive integer, got {max_iter!r}")
    recs_in = [recordings] if not isinstance(recordings, (list, tuple)) else list(recordings)
    if not recs_in:
        raise ValueError("recordings: need at least one recording")
    warn = []
    if jax.dtypes.canonicalize_dtype(jnp.float64) != jnp.float64:
        warn.append("float64 is disabled (jax_enable_x64): the fit runs in float32 and is less accurate")

    from ..base_parameters import resolve_fixed

    fixed_all = resolve_fixed(fixed or {})
    fixed_v = {k: fixed_all[k] for k in PHYSICAL if k in fixed_all}
    init_v = {k: v for k, v in _physical_values(init, "init").items() if k not in fixed_v}
    source = "user"
    if any(k not in init_v and k not in fixed_v for k in PHYSICAL):
        default, source = _default_init(recs_in, model, fixed_all)
        init_v = {**default, **init_v}
    start = {k: fixed_v.get(k, init_v.get(k)) for k in PHYSICAL}
    geometry0 = dict(zip(GEOMETRY, _geometry(recs_in[0], 0)))
    names, M, c, z0 = _coordinates(model, fixed_all, start, geometry0)
    if not names:
        raise ValueError("fixed: every parameter is fixed, nothing is left to fit")
    ref = _robot(_geometry(recs_in[0], 0), np.array(M @ np.exp(z0) + c))
    hold = _resolve_hold(recs_in, hold)
    recs = [_prepare(r, i, model, segments, weights, ref, torque_sd, hold) for i, r in enumerate(recs_in)]
    opts = OutputErrorOptions(model=model, optimizer=method, integrator=integrator, sign=sign, slope=slope, hold=hold,
                              max_iter=int(max_iter), ftol=ftol, xtol=xtol, learning_rate=learning_rate,
                              progress=progress)
    coords = Coordinates(names, M, c)
    layout = _layout(recs, coords.p)
    S_ref = [r.S0 for r in recs]
    x0 = _pack(z0, S_ref, recs)

    n_obs = sum(r.n_obs for r in recs) + sum(int(r.free_state.sum()) * (r.S0.shape[0] - 1) for r in recs)
    dof = max(n_obs - layout.n_var, 1)
    _check_motion(recs_in)

    t_start = time.perf_counter()
    ev0 = _evaluate(*_unpack(x0, recs, S_ref, layout.p), recs, layout, opts, coords)
    # directions of the log-parameters that are held at their start: structural, then numerical / statistical
    structural, notes = _structural_holds(model, recs_in, M, c, z0, geometry0)
    s2_start = 2.0 * ev0.cost / dof if source.startswith("least squares") else 1.0
    held = _weak_directions(ev0, layout.p, s2_start, structural)
    coords = dataclasses.replace(coords, free_dirs=_complement(held, layout.p))
    if method == "lm":
        x, ev, trace, converged, n_eval = _levenberg_marquardt(x0, recs, layout, opts, coords, S_ref, ev0)
        # a direction the fit's final information does not determine (95 % interval wider than the value) is held
        # at its start too, and the fit redone once from the start
        cov_log = _covariance(ev, recs, layout, opts, coords, x, S_ref, dof)[0]
        extra_held = _imprecise_directions(cov_log, coords.free_dirs)
        if extra_held.shape[1]:
            held = np.concatenate([held, extra_held], axis=1)
            coords = dataclasses.replace(coords, free_dirs=_complement(held, layout.p))
            notes.append(f"{extra_held.shape[1]} further parameter direction(s) poorly determined at the first optimum: "
                         "held at the start values and refitted")
            x, ev, trace2, converged, n_eval2 = _levenberg_marquardt(x0, recs, layout, opts, coords, S_ref, ev0)
            trace = trace + trace2[1:]
            n_eval += n_eval2
    else:
        x, ev, trace, converged, n_eval = _optax_fit(x0, recs, layout, opts, coords, S_ref)
    elapsed = time.perf_counter() - t_start
    if not converged:
        warn.append(f"the {method} optimiser stopped after {len(trace) - 1} iterations without meeting the tolerances")
    if held.shape[1]:
        warn.append(
            f"output error: {held.shape[1]} combination(s) of the parameters are not determined by this data and were "
            f"held at the start values ({source}); only the determined combinations are reported")
    warn.extend(notes)

    z, S_fit = _unpack(x, recs, S_ref, layout.p)
    q = M @ np.exp(z) + c
    values = {"m_pc": q[0], "I_pc": q[1], "I_k": q[2], "f": q[3] / q[0]}
    # reported: the information at the optimum, without the structural and the numerically null directions
    # there (the held directions, taken at the start, are those up to the curvature of the log map)
    if ev.A is None:
        ev = _evaluate(*_unpack(x, recs, S_ref, layout.p), recs, layout, opts, coords)
    structural_end, _ = _structural_holds(model, recs_in, M, c, z, geometry0)
    report_held = _weak_directions(ev, layout.p, 0.0, structural_end)
    coords = dataclasses.replace(coords, free_dirs=_complement(report_held, layout.p))
    return _make_estimate(
        model, z, values, fixed_all, ev, layout, n_obs, recs, S_fit, trace, warn,
        dict(optimizer=method, iterations=len(trace) - 1, evaluations=n_eval, converged=converged,
             time_s=elapsed, init=start, init_source=source, segments=[r.S0.shape[0] for r in recs],
             held_directions=held, start_cost=ev0.cost, sign=sign, slope=float(slope)),
        opts, coords, x, S_ref,
    )


def _make_estimate(model, z, values, fixed_all, ev, layout, n_obs, recs, S_fit, trace, warn, info, opts, coords, x,
                   S_ref):
    """The :class:`~identification.Estimate` of a fit ending at ``x`` (log-parameters ``z``, initial states
    ``S_fit``): covariance, physical and base-parameter estimates, warnings and statistics."""
    from .. import base_parameters as bp
    from .. import uncertainty as unc

    free_names = coords.names
    dof = max(n_obs - layout.n_var, 1)
    geometry = dict(zip(GEOMETRY, (float(g) for g in recs[0].geometry)))
    cov_z, cov_kind, P, cond, sigma2, n_clusters = _covariance(ev, recs, layout, opts, coords, x, S_ref, dof)
    t_dof = n_clusters - 1 if n_clusters >= unc.MIN_CLUSTERS else None

    def linear_fn(zz):  # log-coordinates -> [m_pc, I_pc, I_k, m_pc f]
        return _linear_jit(zz, coords.lin)

    structure = bp.base_parameters(model)
    # thousands of residual degrees of freedom: normal quantile; cluster-robust: Student's t with G - 1
    q = unc.quantile(0.95, t_dof)
    parameters, base = bp.physical_estimates(structure, geometry, z, cov_z, cond, linear_fn, fixed=fixed_all,
                                             dof=t_dof)
    _, base_crb = bp.physical_estimates(structure, geometry, z, P, cond, linear_fn, fixed=fixed_all)
    if cond.warning:
        warn.append(cond.warning)
    if sigma2 > unc.VARIANCE_FACTOR_WARN:
        warn.append(unc.model_error_warning(sigma2, "output error"))
    for w in warn:
        warnings.warn(w, stacklevel=3)
    extra = dict(info)
    extra.update(
        variance_factor=sigma2,
        covariance=cov_kind,
        dof=dof,
        n_residuals=n_obs,
        n_variables=layout.n_var,
        free=free_names,
        cov_log=cov_z,
        cramer_rao_log=P,
        cramer_rao_base=base_crb["cov"],
        base_stderr_crb=base_crb["stderr"],
        base_ci95=base["ci95"],
        base_identifiable=base["identifiable"],
        base_expressions=base["expressions"],
        initial_states=S_fit,
        values=dict(values),
        quantile=q,
    )
    fit = _group_statistics(ev, recs, layout.n_var / max(n_obs, 1))
    groups = {k: {kk: v[kk] for kk in ("rms", "relative_rms", "variance_factor", "lag1_autocorrelation")}
              for k, v in fit.items()}
    fit["groups"] = groups
    fit["variance_factor"] = sigma2
    fit["covariance"] = cov_kind
    fit["cost"] = ev.cost
    fit["start_cost"] = info.get("start_cost")
    return Estimate(
        model=model,
        method="output-error",
        base_names=tuple(structure.names),
        base_values=np.asarray(base["values"], dtype=np.float64),
        base_cov=np.asarray(base["cov"], dtype=np.float64),
        parameters=parameters,
        rank=cond.rank,
        condition_number=cond.condition_number,
        fit=fit,
        trace=trace,
        warnings=warn,
        extra=extra,
    )
