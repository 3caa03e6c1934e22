"""The public fit, :func:`fit_output_error`, and the :class:`~identification.Estimate` it returns."""

from __future__ import annotations

import dataclasses
import math
import time
import warnings

import jax
import jax.numpy as jnp
import numpy as np

from mecjax.friction import resolve as resolve_sign
from mecjax.params import check_model

from .covariance import _covariance, _group_statistics
from .data import NOISE_AUTO, GEOMETRY, _check_motion, _geometry, _noise_from_residuals, _prepare, _resolve_hold
from .normal_equations import _evaluate, _layout, _pack, _unpack
from .optimiser import _levenberg_marquardt, _optax_fit
from . import inputs as _inputs
from .options import METHODS, OutputErrorOptions
from .parameterisation import (PHYSICAL, REL_SD_MAX, Coordinates, _complement, _coordinates, _default_init,
                               _extra_start, _imprecise_directions, _linear_jit, _physical_values, _robot,
                               _structural_holds, _weak_directions, _with_losses, loss_names, plausible_start,
                               usable_start)
from .states import _GROUPS
from .. import assumed_constants, plausible
from ..result import Estimate, ParameterEstimate

__all__ = ["fit_output_error"]

# fit["noise"][group]["source"] of the levels weights="auto" took from a first fit's residuals
NOISE_AUTO_SOURCE = "residuals of a first fit"


COM_OFFSET_REFUSED = ("output error does not fit the centre-of-mass offset (com_offset, --com-offset) yet: use least "
                      "squares (method ls) for it")


def _has_com_offset(init) -> bool:
    """Whether a start value carries a centre-of-mass offset output error would otherwise drop."""
    from mecjax.params import RobotParams

    if isinstance(init, RobotParams):
        return any(v is not None and float(v) != 0.0 for v in (init.c_x, init.c_y))
    params = getattr(init, "parameters", None)
    if isinstance(params, dict):
        return "m_pc_c_x" in params
    return isinstance(init, dict) and any(k in init for k in ("c_x", "c_y", "m_pc_c_x", "m_pc_c_y"))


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
    shared_friction: bool = False,
    damping: str = "none",
    delay=None,
    com_offset: bool = False,
) -> Estimate:
    """Fit the model's parameters to recorded motion by simulation error.

    Args:
        recordings: a :class:`mecjax.recording.Recording`, or a sequence of them
            (several runs of one robot, fitted together with shared parameters),
            with geometry ``R, r, s_x, s_y, g``; irregular sample times are
            integrated as recorded, one step per sample interval.
        model: ``"rigid"`` or ``"paper"``.
        init: start values, a dict with some of ``m_pc, I_pc, I_k, f`` (SI) and ``delay`` [s], a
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
            ``{"phi": 4e-4, "pose": (1e-3, 1e-3, 2e-3)}`` [rad, rad/s, m, rad]
            (:func:`~identification.output_error.parse_noise` reads the CLI's
            ``--noise``); residuals are divided by them. Default, per group:
            the recording's ``meta["noise"]`` (the sidecar: encoder counts,
            speed and pose sd), else the model-free estimate from the group's
            own samples (:func:`identification.noise_level.recording_noise`:
            the noise floor of its differences of order k, or an encoder's
            count / sqrt(12)), so that the variance factor compares the model's
            residuals with the sensors' noise; where that estimate fails (no
            noise floor: noise-free data, or a signal not smooth at the sample
            scale) the defaults (encoder quantisation of 4096 counts,
            0.01 rad/s, 1 mm / 1 mrad). ``"auto"``: fit twice; the groups
            left at the defaults take the RMS of their residuals at the first
            fit's optimum (per channel for the pose) as their noise sd, and
            the second fit, started from the first, uses them (the variance
            factor of those groups is then about 1 by construction). ``fit["noise"]``
            of the result says which levels were used, where from and, for a
            data estimate or a default, how or why.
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
            a-posteriori variance factor. A current or duty recording's input noise
            counts the same way, through its actuator (``G = J^T dr/du`` of the
            recorded input ``u``): the sidecar's ``meta["noise"]["current_sd"]`` [A]
            (``mecjax simulate --current-noise``), or ``voltage_sd`` [V] of the supply
            voltage reading (``--voltage-noise``; one reading for all wheels: the
            applied voltages move by ``duty * dV`` together).
        friction: the friction law, as least squares' (``"rolling"``, ``"coulomb"``,
            ``"coulomb-viscous"``): the Coulomb moments ``tau_c,i`` [N m] replace ``N f``
            in the simulated robot (``f`` is then reported as the equivalent
            ``mean(tau_c) / N``) and the viscous ``b_i`` [N m s/rad] are added, as the
            :class:`mecjax.losses.Losses` of the simulated robot. Each coefficient is
            fitted as its logarithm, so it stays positive; one the data do not determine
            is held at its start (least squares of the same family, else 1 % of a typical
            size) and reported as not identifiable.
        shared_friction: one Coulomb (and viscous) coefficient for all wheels.
        damping: ``"none"`` (default) or ``"body"``: the body-frame damping
            ``d_x, d_y`` [N s/m], ``d_beta`` [N m s/rad] of :mod:`mecjax.losses`, fitted
            like the friction family.
        delay: the input delay [s], held fixed (the input logged at ``t_k`` acts from
            ``t_k + delay``); ``None`` (default): ``init``'s when it is an estimate with one
            (least squares' with ``delay="auto"``), held fixed, else 0. ``"auto"``: estimated
            by output error (:mod:`identification.output_error.delay_profile`: the profile of
            the cost over the delay, minimised by SciPy's bounded scalar search, each inner fit
            warm-started), started from ``init``'s delay when it has one (``mecjax identify
            --method both --delay auto``: least squares' estimate, the range searched centred on
            it and as wide as its 95 % interval on each side), else from least squares' own
            ``delay="auto"`` (when least squares gives the start values), else over
            ``[0, max(4 sample intervals, 0.05 s)]``; never below 0. Its interval is
            ``sigma^2 / C''`` of the profile's curvature (the variance factor ``sigma^2``), and
            its variance is added to the other parameters' covariance through the slope of their
            optimum in the delay (``extra["delay"]["method"]`` says so).
        com_offset: not supported yet: ``True``, or an ``init`` with a centre-of-mass offset (a
            least-squares estimate fitted with ``com_offset=True``, a ``RobotParams`` with a non-zero
            ``c_x``/``c_y``), raises ``ValueError`` rather than fit without it (least squares fits it).

    Current and duty recordings are simulated through their actuator
    (:mod:`identification.output_error.inputs`): ``tau = k_i i`` or the DC
    motor ``tau = k_v (u V) - b_emf phi_dot`` with the back-EMF of the
    *simulated* wheel speeds (zero duty: the sidecar's ``motor.zero_power``,
    else least squares' per-recording choice from ``init``, else brake), on
    sub-steps cut at the sample times and the delayed input times (the input
    exactly held or interpolated over each, no longer than
    :data:`~identification.output_error.inputs.MAX_SUBSTEP`). The input parameters the
    sidecar's motor constants leave unknown (``k_i``; ``k_v``, ``b_emf``) are fitted as
    logarithms (positive), started from least squares; one the data do not determine
    (with every motor constant unknown and no mass fixed, the torque scale and the mass
    scale are one direction) is held and reported as not identifiable.
    ``fit["recordings"]`` says per recording the input, the zero-power mode and its source,
    the sub-steps; ``fit["input_parameters"]`` where each input parameter's value comes from;
    ``extra["delay"]`` (``result.json``'s ``delay``) the delay and its source.

    Where the recordings have wheel and platform motion and the rollers' lateral gain they show
    disagrees with the one the recordings' geometry gives the model
    (:func:`identification.kinematic_gain.fit_warning`), ``warnings`` says so.

    An assumed lateral gain: when no recording's geometry gives the rollers' lateral gain
    (``lateral_gain`` or ``n_rollers``; rigid model) the fit keeps ``g_y = 1`` and its
    covariance includes the gain's uncertainty (:mod:`identification.assumed_constants`):
    ``s = dz/dg_y = -A^+ dg/dg_y`` at the optimum (the implicit function theorem, ``A`` the
    Gauss-Newton normal matrix with the initial states, ``dg/dg_y`` the change of the cost's
    gradient by central differences through the simulation); reported in
    ``extra["assumed_constants"]`` and a note in ``warnings``; the identifiability of the
    reported parameters uses the widened covariance.

    Returns:
        :class:`~identification.Estimate` with ``method="output-error"``; its
        ``extra`` holds the Cramer-Rao bound, the variance factor, the
        optimiser's statistics and the estimated initial states; ``extra["init"]``
        the start (``m_pc, I_pc, I_k, f`` and every fitted loss coefficient and input
        parameter at its start value) and ``extra["values"]`` the same names at the end,
        which :func:`identification.fitted.fitted_system` turns into the simulated system.
    """
    if com_offset or _has_com_offset(init):
        raise ValueError(COM_OFFSET_REFUSED)
    if isinstance(weights, str):
        if weights != NOISE_AUTO:
            raise ValueError(f"weights must be a dict of noise sds per motion group, None or {NOISE_AUTO!r}, "
                             f"got {weights!r}")
        kw = dict(model=model, fixed=fixed, method=method, segments=segments, max_iter=max_iter,
                  integrator=integrator, sign=sign, slope=slope, ftol=ftol, xtol=xtol, learning_rate=learning_rate,
                  torque_sd=torque_sd, hold=hold, friction=friction, shared_friction=shared_friction, damping=damping,
                  delay=delay)
        with warnings.catch_warnings():  # the first fit's warnings concern weights it does not keep
            warnings.simplefilter("ignore")
            first = _fit(recordings, init=init, weights=None, progress=progress, with_assumed=False, **kw)
        est = _fit(recordings, init=first, weights=first.extra["residual_noise"], progress=progress,
                   noise_label=NOISE_AUTO_SOURCE, **kw)
        # the fit's start is the first fit's (least squares' or the user's), not the first fit's end
        est.extra.update(init=first.extra["init"], init_source=first.extra["init_source"])
        return est
    if isinstance(weights, list):
        raise ValueError("weights must be a dict of noise sds per motion group (shared by the recordings), None or "
                         f"{NOISE_AUTO!r}, got a list")
    return _fit(recordings, model, init, fixed, method, segments, weights, max_iter, progress, integrator=integrator,
                sign=sign, slope=slope, ftol=ftol, xtol=xtol, learning_rate=learning_rate, torque_sd=torque_sd,
                hold=hold, friction=friction, shared_friction=shared_friction, damping=damping, delay=delay)


def _fit(
    recordings,
    model: str = "rigid",
    init=None,
    fixed=None,
    method: str = "lm",
    segments: int | None = None,
    weights=None,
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
    shared_friction: bool = False,
    damping: str = "none",
    delay=None,
    noise_label: str | None = None,
    with_assumed: bool = True,
) -> Estimate:
    """The fit of :func:`fit_output_error`; ``weights``: one dict for all recordings or a list, one per
    recording; ``noise_label``: the source reported for the groups those lists set; ``with_assumed``: widen the
    covariance for an assumed lateral gain (off for a first fit that only gives the noise levels)."""
    check_model(model)
    sign, slope = resolve_sign(sign, slope)  # a sign law (SmoothSign(slope), ExactSign()) or its alias
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    from mecjax.friction import FRICTION_FAMILIES

    if friction not in FRICTION_FAMILIES:
        raise ValueError(f"friction must be one of {FRICTION_FAMILIES}, got {friction!r}")
    extra_names = loss_names(friction, bool(shared_friction), damping)
    coulomb = friction != "rolling"
    if int(max_iter) != max_iter or max_iter < 1:
        raise ValueError(f"max_iter must be a positive integer, got {max_iter!r}")
    recs_in = [recordings] if not isinstance(recordings, (list, tuple)) else list(recordings)
    if not recs_in:
        raise ValueError("recordings: need at least one recording")
    warn = []
    if jax.dtypes.canonicalize_dtype(jnp.float64) != jnp.float64:
        warn.append("float64 is disabled (jax_enable_x64): the fit runs in float32 and is less accurate")
    from .. import kinematic_gain

    gain = kinematic_gain.fit_warning(recs_in)  # a measured lateral gain the fit's geometry contradicts
    if gain:
        warn.append(gain)

    from ..base_parameters import resolve_fixed

    delay_info = _inputs.resolve_delay(delay, init)
    input_names = _inputs.free_input_parameters(recs_in)
    fixed_all = resolve_fixed(fixed or {})
    if coulomb and "f" in fixed_all:
        raise ValueError(f"fixed f and friction={friction!r} contradict: the Coulomb moments replace N f")
    fixed_v = {k: fixed_all[k] for k in PHYSICAL if k in fixed_all}
    init_v = {k: v for k, v in _physical_values(init, "init").items() if k not in fixed_v}
    given_i_pc = "I_pc" in init_v and not isinstance(init, Estimate)  # the user's own start value
    given_from = ("least squares" if isinstance(init, Estimate) and init.method == "ls" else
                  f"the start estimate ({init.method})" if isinstance(init, Estimate) else "the given start")
    start_from = {k: given_from for k in init_v}  # where each start value comes from, for the report
    source = given_from  # (replaced by the default start's own when there is none)
    losses_init = init
    need_extras = extra_names and not (isinstance(init, (Estimate, dict)) and all(
        n in (init.parameters if isinstance(init, Estimate) else init) for n in extra_names))
    need_inputs = input_names and not (isinstance(init, (Estimate, dict)) and all(
        n in (init.parameters if isinstance(init, Estimate) else init) for n in input_names))
    ls_est = None
    if any(k not in init_v and k not in fixed_v for k in PHYSICAL) or need_extras or need_inputs:
        family = dict(friction=friction, shared_friction=bool(shared_friction), damping=damping)
        if delay_info.get("auto") and delay_info["value"] is None:
            family["delay"] = "auto"  # least squares' estimate starts output error's
        elif delay_info["value"]:
            family["delay"] = delay_info["value"]
        default, source, ls_est = _default_init(recs_in, model, fixed_all, family)
        for k in default:
            if k not in init_v:
                start_from[k] = ("least squares" if ls_est is not None and usable_start(ls_est.parameters[k])
                                 else "the paper's robot (generic)")
        init_v = {**default, **init_v}
        if need_extras and ls_est is not None:
            losses_init = ls_est
    start = {k: fixed_v.get(k, init_v.get(k)) for k in PHYSICAL}
    geometry0 = dict(zip(GEOMETRY, _geometry(recs_in[0], 0)))
    # a least-squares I_pc the data do not determine is the value a held direction keeps: it must be plausible
    ls_source = (init if isinstance(init, Estimate) and init.method == "ls" else
                 ls_est if not given_i_pc else None)
    start, prior_note = plausible_start(start, ls_source, fixed_v, geometry0)
    if prior_note:
        warn.append("output error: " + prior_note)
        source = f"{source}; {prior_note}"
        start_from["I_pc"] = plausible.PRIOR_SOURCE
    from ..base_parameters import check_model_geometry

    check_model_geometry(model, geometry0)
    names, M, c, z0 = _coordinates(model, fixed_all, start, geometry0)
    report, extras = None, ()
    if extra_names:
        names, M, c, z0, report, extras = _with_losses(
            names, M, c, z0, _extra_start(losses_init, extra_names, start, geometry0), coulomb, geometry0["g"])
    if not names:
        raise ValueError("fixed: every parameter is fixed, nothing is left to fit")
    ref = _robot(_geometry(recs_in[0], 0), np.array(M @ np.exp(z0) + c))
    hold = _resolve_hold(recs_in, hold)
    delay_range = None
    if delay_info.get("auto"):
        if delay_info["value"] is None and ls_est is not None and (ls_est.extra or {}).get("delay"):
            found = ls_est.extra["delay"]
            delay_info["start"] = {"value": float(found["value"]), "ci95": found.get("ci95"),
                                   "source": "least squares' estimate (the start values' fit)"}
        bracket, d_start = _inputs.delay_bracket(delay_info.get("start"), recs_in)
        width = bracket[1] - bracket[0]
        delay_range = (max(0.0, bracket[0] - width), bracket[1] + width)  # room to move the range once
        delay_info.update(value=d_start, bounds=list(bracket))
    per_rec = weights if isinstance(weights, list) else [weights] * len(recs_in)
    recs = [_prepare(r, i, model, segments, per_rec[i], ref, torque_sd, hold) for i, r in enumerate(recs_in)]
    # the actuators (current, duty) and the delay: sub-steps, and the free input parameters' coordinates
    act = _inputs.setup(recs_in, recs, names, M, c, z0, report, extras, sources=[init, ls_est],
                        delay=delay_info["value"], ref=ref, model=model, slope=float(slope), delay_range=delay_range)
    names, M, c, z0, report, extras, recs = act.names, act.M, act.c, act.z0, act.report, act.extras, act.recs
    if noise_label:  # the levels a first fit's residuals gave
        recs = [r._replace(noise_source={k: noise_label if k in (w or {}) else v for k, v in r.noise_source.items()})
                for r, w in zip(recs, per_rec)]
    opts = OutputErrorOptions(model=model, optimizer=method, integrator=integrator, sign=sign, slope=slope, hold=hold,
                              max_iter=int(max_iter), ftol=ftol, xtol=xtol, learning_rate=learning_rate,
                              progress=progress)
    coords = Coordinates(names, M, c, report=report, extras=extras)
    M_r, c_r = (M, c) if report is None else report
    layout = _layout(recs, coords.p)
    S_ref = [r.S0 for r in recs]
    x0 = _pack(z0, S_ref, recs)

    n_obs = sum(r.n_obs for r in recs) + sum(int(r.free_state.sum()) * (r.S0.shape[0] - 1) for r in recs)
    dof = max(n_obs - layout.n_var, 1)
    _check_motion(recs_in)

    t_start = time.perf_counter()
    ev0 = _evaluate(*_unpack(x0, recs, S_ref, layout.p), recs, layout, opts, coords)
    # directions of the log-parameters that are held at their start: structural, then numerical / statistical
    structural, notes = _structural_holds(model, recs_in, M_r, c_r, z0, geometry0)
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
            # a loss coefficient held now is held at the first optimum's value, not at its start: one the data
            # drive towards 0 (a log coordinate towards -inf) would otherwise keep its start and bias the rest
            x_re, ev_re = x0, ev0
            for _, j in coords.extras:
                e_j = np.eye(layout.p)[j]
                if np.linalg.norm(extra_held.T @ e_j) > 0.5:
                    x_re = x_re.copy()
                    x_re[j] = x[j]
            if x_re is not x0:
                ev_re = _evaluate(*_unpack(x_re, recs, S_ref, layout.p), recs, layout, opts, coords)
            x, ev, trace2, converged, n_eval2 = _levenberg_marquardt(x_re, recs, layout, opts, coords, S_ref, ev_re)
            trace = trace + trace2[1:]
            n_eval += n_eval2
        # a direction held at the start that the optimum determines (a start far off, e.g. least squares' I_k on
        # its bound, inflates the start's variance factor) is released and the fit continued once from the optimum
        if held.shape[1]:
            ev_h = ev if ev.A is not None else _evaluate(*_unpack(x, recs, S_ref, layout.p), recs, layout, opts,
                                                         coords)
            z_h = _unpack(x, recs, S_ref, layout.p)[0]
            structural_h, _ = _structural_holds(model, recs_in, M_r, c_r, z_h, geometry0)
            still = _weak_directions(ev_h, layout.p, 2.0 * ev_h.cost / dof, structural_h)
            if extra_held.shape[1]:  # poorly determined at the first optimum: stays held (released, it wanders)
                u, sv, _ = np.linalg.svd(np.concatenate([still, extra_held], axis=1), full_matrices=False)
                still = u[:, : int(np.sum(sv > 1e-10))]
            if still.shape[1] < held.shape[1]:
                before = (x, ev_h, held, coords, converged)
                n_released = held.shape[1] - still.shape[1]
                held = still
                coords = dataclasses.replace(coords, free_dirs=_complement(held, layout.p))
                x, ev, trace2, converged, n_eval2 = _levenberg_marquardt(x, recs, layout, opts, coords, S_ref, ev_h)
                trace = trace + trace2[1:]
                n_eval += n_eval2
                # released, they must be determined by the (robust) covariance the report gives; else they
                # wander along what the data do not fix (I_pc +3500 % on a MuJoCo straight line): undone
                cov_rel = _covariance(ev, recs, layout, opts, coords, x, S_ref, dof)[0]
                if _imprecise_directions(cov_rel, coords.free_dirs).shape[1]:
                    x, ev, held, coords, converged = before
                    notes.append(f"{n_released} parameter direction(s) held at the start looked determined at the "
                                 "optimum but were not once released: kept held at the start values")
                else:
                    notes.append(f"{n_released} parameter direction(s) held at the start are determined at the "
                                 "optimum: released and refitted from there")
    else:
        x, ev, trace, converged, n_eval = _optax_fit(x0, recs, layout, opts, coords, S_ref)
    prof = None
    if delay_range is not None:  # the delay: the profile of the cost, the other variables refitted at each
        prof, recs, x, ev, n_more, input_var = _profile_delay(x, ev, x0, recs_in, recs, act.grids, delay_info,
                                                              delay_range, layout, opts, coords, S_ref, method)
        n_eval += n_more
        held_terms = _delay_held_terms(prof, held, ev, layout.p)
    elapsed = time.perf_counter() - t_start
    if not converged:
        warn.append(f"the {method} optimiser stopped after {len(trace) - 1} iterations without meeting the tolerances")
    if held.shape[1]:
        warn.append(
            f"output error: {held.shape[1]} combination(s) of the parameters are not determined by this data and were "
            f"held at the start values ({source}); only the determined combinations are reported")
    warn.extend(notes)

    z, S_fit = _unpack(x, recs, S_ref, layout.p)
    q = M_r @ np.exp(z) + c_r
    values = {"m_pc": q[0], "I_pc": q[1], "I_k": q[2], "f": q[3] / q[0]}
    values.update({name: float(np.exp(z[j])) for name, j in extras})
    # reported: the information at the optimum, without the structural and the numerically null directions
    # there (the held directions, taken at the start, are those up to the curvature of the log map)
    if ev.A is None:
        ev = _evaluate(*_unpack(x, recs, S_ref, layout.p), recs, layout, opts, coords)
    structural_end, _ = _structural_holds(model, recs_in, M_r, c_r, z, geometry0)
    report_held = _snap_losses(_weak_directions(ev, layout.p, 0.0, structural_end), coords)
    coords = dataclasses.replace(coords, free_dirs=_free_without(report_held, coords))
    est = _make_estimate(
        model, z, values, fixed_all, ev, layout, n_obs, recs, S_fit, trace, warn,
        dict(optimizer=method, iterations=len(trace) - 1, evaluations=n_eval, converged=converged,
             time_s=elapsed, init={**start, **{name: float(np.exp(z0[j])) for name, j in extras}}, init_source=source, segments=[r.S0.shape[0] for r in recs],
             held_directions=held, start_cost=ev0.cost, sign=sign, slope=float(slope),
             residual_noise=_noise_from_residuals(ev.residuals, recs)),
        opts, coords, x, S_ref, constant=(assumed_constants.assumed_lateral_gain([r.geometry for r in recs_in], model)
                                     if with_assumed else None),
        delay_slope=None if prof is None else (prof.slope[: layout.p], prof.curvature, prof.segment_slopes,
                                               input_var, held_terms),
    )
    if prof is not None:
        delay_info = _delay_report(delay_info, prof, est)
    est = _determined_only_given_held(_at_zero(est, start), ev, layout.p, 2.0 * ev.cost / dof, held, coords.names)
    est = _held_at_start(est, start, start_from, held, coords.names)
    return _with_inputs_report(est, act, delay_info)


def _determined_only_given_held(est, ev, p, s2, held, names):
    """``est`` with each of ``m_pc, I_pc, I_k, f`` whose log coordinate lies more than :data:`HELD_SHARE` in the
    held directions ``held`` reported as not identifiable (the fit kept it at its start: issue 13's 40 Hz logs
    held a direction 0.94-0.97 ``log I_k`` and reported ``I_k`` identifiable at +80 % with a 13 % standard
    error, the all-free covariance about the start's value), and each reported identifiable only because the
    fit held other directions (e.g. ``m_pc`` from ``m_e = m_pc + 4 I_k / rho^2`` with ``I_k`` held on a straight line)
    reported as not identifiable: with every direction free, the information ``ev.A`` (at the variance factor
    ``s2``) must determine its logarithm to :data:`REL_SD_MAX` (a 95 % interval narrower than the value)."""
    import math

    from .parameterisation import INFO_RTOL, _marginal_information

    if not np.shape(held)[1] or ev.A is None:
        return est
    H = np.linalg.qr(np.asarray(held, dtype=np.float64))[0]
    for name in PHYSICAL:  # its log coordinate mostly in the held directions: its value is (near) the start's
        pe = est.parameters.get(name)
        coord = "log m_pc_f" if name == "f" else f"log {name}"
        if pe is None or pe.fixed or not pe.identifiable or coord not in names:
            continue
        share = float(np.linalg.norm(H[names.index(coord)]))
        if share > HELD_SHARE:
            note = (f"not determined by this data: its log coordinate lies {share:.2f} in the directions held at the "
                    "start, so its value is the start's, whatever the interval with them free")
            est.parameters[name] = dataclasses.replace(pe, identifiable=False, note=note + (f"; {pe.note}" if pe.note
                                                                                          else ""))
    F = _marginal_information(np.asarray(ev.A, dtype=np.float64), p)
    e, V = np.linalg.eigh(0.5 * (F + F.T))
    ok = e > INFO_RTOL * max(float(e.max()), 1e-300)
    Vo = V[:, ok]
    for name in PHYSICAL:
        pe = est.parameters.get(name)
        if pe is None or pe.fixed or not pe.identifiable:
            continue
        g = np.zeros(p)
        parts = (("log m_pc_f", 1.0), ("log m_pc", -1.0)) if name == "f" else ((f"log {name}", 1.0),)
        for coord, w in parts:
            if coord in names:
                g[names.index(coord)] = w
        if not g.any():
            continue
        coef = Vo.T @ g
        outside = np.linalg.norm(g - Vo @ coef) > 1e-6 * np.linalg.norm(g)
        sd = math.inf if outside else math.sqrt(max(s2, 0.0) * float(np.sum(coef**2 / e[ok])))
        if sd <= REL_SD_MAX:
            continue
        note = ("not determined by this data on its own: determined only given the directions held at the start "
                f"(relative standard deviation {sd:.3g} with them free)")
        est.parameters[name] = dataclasses.replace(pe, identifiable=False, note=note + (f"; {pe.note}" if pe.note
                                                                                      else ""))
    return est


# A parameter whose log coordinate lies more than this much (norm of its projection) in the held directions
# is held at its start value.
HELD_SHARE = 0.5


def _held_at_start(est, start, start_from, held, names):
    """``est`` with each of ``m_pc, I_pc, I_k, f`` that is not identifiable and that the fit held at its start
    (its log coordinate ``log name`` lies mostly, more than :data:`HELD_SHARE`, in the held directions
    ``held`` (p, h) of the coordinates ``names``) marked so in its note and listed in ``extra["held_at_start"]``:
    name -> ``{"start": value, "source": where the start came from}`` (least squares, the geometry prior of
    ``I_pc``, the paper's robot or the given start).

    A held parameter has a value even where the report's information leaves it undetermined (its direction
    numerically null at the optimum: :func:`identification.base_parameters.physical_estimates` gives it no
    value then): the fit's own, ``extra["values"][name]`` (positive by the log-parameterisation, near its start
    through the determined combinations), reported without an interval and not identifiable. Without it a
    log whose every parameter is held printed no value at all (the last 10 s of the MuJoCo multisine, rank
    2 of 4)."""
    out = {}
    fitted = (est.extra or {}).get("values", {})
    H = np.linalg.qr(np.asarray(held, dtype=np.float64))[0] if np.shape(held)[1] else None
    for name in PHYSICAL:
        pe = est.parameters.get(name)
        coord = "log m_pc_f" if name == "f" else f"log {name}"
        if H is None or pe is None or pe.fixed or pe.identifiable or coord not in names:
            continue
        if np.linalg.norm(H[names.index(coord)]) <= HELD_SHARE:
            continue
        src = start_from.get(name, "the start")
        out[name] = {"start": float(start[name]), "source": src}
        note = (f"not determined by this data: held at (through a determined combination, near) its start value "
                f"{start[name]:.4g} from {src}")
        value = {}
        if not math.isfinite(pe.value) and math.isfinite(float(fitted.get(name, math.nan))):
            value = dict(value=float(fitted[name]), stderr=math.nan, ci95=(math.nan, math.nan))
            note += "; shown without an interval"
        est.parameters[name] = dataclasses.replace(pe, note=note + (f"; {pe.note}" if pe.note else ""), **value)
    est.extra["held_at_start"] = out
    return est


# An inner fit of the delay's profile this far [s] from every delay evaluated before is also started from the fit's
# own start, and the lower optimum kept: a warm start from a delay far off can sit in another basin (on a 40 Hz
# log, started from least squares' delay 5 ms off, the fit at the true delay stopped 18 cost units above the
# optimum the start values reach).
FAR_DELAY = 2e-3


def _profile_delay(x, ev, x0, recs_in, recs, grids, delay_info, delay_range, layout, opts, coords, S_ref, method):
    """The delay's profile (:func:`.delay_profile.profile`) from the fit ``(x, ev)`` at the start delay (``x0`` the
    fit's start).

    Returns:
        ``(profile, recs, x, ev, evaluations)`` at the delay found (the recordings' sub-steps at it).
    """
    from . import delay_profile

    d0 = float(delay_info["value"])
    count = [0]

    def run(xw, recs_d):
        ev_w = _evaluate(*_unpack(xw, recs_d, S_ref, layout.p), recs_d, layout, opts, coords)
        if method == "lm":
            x_d, ev_d, _, _, n = _levenberg_marquardt(xw, recs_d, layout, opts, coords, S_ref, ev_w)
        else:
            x_d, ev_d, _, _, n = _optax_fit(xw, recs_d, layout, opts, coords, S_ref)
        count[0] += n + 1
        return x_d, ev_d

    def inner(d, x_warm, distance):
        if d == d0 and x_warm is None:  # the fit done at the start delay
            return ev.cost, x, ev.segment_costs, ev, recs
        recs_d = _inputs.regrid(recs_in, recs, grids, d)
        x_d, ev_d = run(x if x_warm is None else x_warm, recs_d)
        if distance > FAR_DELAY:
            x_s, ev_s = run(x0, recs_d)
            if ev_s.cost < ev_d.cost:
                x_d, ev_d = x_s, ev_s
        return ev_d.cost, x_d, ev_d.segment_costs, ev_d, recs_d

    prof = delay_profile.profile(inner, delay_info["bounds"], d0, delay_range)
    _, x_b, _, ev_b, recs_b = prof.best
    return prof, recs_b, x_b, ev_b, count[0], _delay_input_variance(prof, x_b, recs_b, layout, opts, coords, S_ref)


def _delay_held_terms(prof, held, ev, p):
    """What the delay's share of the held directions needs (:func:`.delay_profile.held_share`): ``(C_hd (h,),
    F_hh (h, h), H (p, h), g_h (h,))`` with ``H`` an orthonormal basis of the directions ``held`` (p, h) the fit held at
    their start, ``C_hd`` the slope along the profile of the cost's gradient in them (the three curvature points;
    the envelope theorem: the profile's cross derivative in ``h`` and the delay) and ``F_hh`` their Gauss-Newton
    information at the optimum ``ev`` with the free directions and the initial states profiled out (Schur
    complements), ``g_h`` the cost's gradient in them with the same profiled out; ``None`` without held directions or curvature points."""
    from . import delay_profile
    from .parameterisation import _marginal_information

    held = np.asarray(held, dtype=np.float64)
    if held.ndim != 2 or held.shape[1] == 0 or len(prof.points) != 3 or ev.A is None:
        return None
    H = np.linalg.qr(held)[0]
    E = _complement(H, p)
    cross = delay_profile.profile_slope(prof, [H.T @ np.asarray(pt[3].g, dtype=np.float64)[:p]
                                               for _, pt in prof.points])
    A = np.asarray(ev.A, dtype=np.float64)
    F = _marginal_information(A, p)
    Fhe = H.T @ F @ E
    Fee_inv = np.linalg.pinv(E.T @ F @ E, rcond=1e-13, hermitian=True)
    F_hh = H.T @ F @ H - Fhe @ Fee_inv @ Fhe.T
    # the gradient in the held directions with the free ones and the initial states profiled out (the
    # states' part of the gradient, ~0 at the optimum, taken out as _marginal_information takes out their block)
    g = np.asarray(ev.g, dtype=np.float64)
    g_t = g[:p] - A[:p, p:] @ np.linalg.lstsq(A[p:, p:], g[p:], rcond=1e-13)[0] if A.shape[0] > p else g[:p]
    grad = H.T @ g_t - Fhe @ Fee_inv @ (E.T @ g_t)
    return np.asarray(cross), 0.5 * (F_hh + F_hh.T), H, grad


def _delay_input_variance(prof, x, recs, layout, opts, coords, S_ref):
    """The variance [1/s^2] the recorded input's known noise gives the profile's slope ``dC/dd = r^T dr/dd`` at
    the delay found (``x`` the optimum there, ``recs`` its sub-steps): ``dr/dd`` is the residuals' slope along
    the profile (the other variables following their optimum; the parabola through the three curvature points),
    pulled back through the input (:func:`.normal_equations._input_score_variance`). ``None`` where an input
    noise is unknown or the profile has no curvature points."""
    from . import delay_profile
    from .normal_equations import _input_score_variance

    if len(prof.points) != 3 or not all(r.torque_var > 0 for r in recs):
        return None
    cot = [delay_profile.profile_slope(prof, [res[i] for res in (pt[3].residuals for _, pt in prof.points)])
           for i in range(len(recs))]
    z, S_list = _unpack(x, recs, S_ref, layout.p)
    return _input_score_variance(z, S_list, recs, opts, coords, cot)


def _delay_report(delay_info, prof, est):
    """``result.json``'s ``delay`` of an estimated delay (the keys of least squares' ``delay="auto"``), and the
    warnings of a delay at the end of the range searched or not determined."""
    from .. import uncertainty as unc

    var = est.extra.get("delay_variance", math.nan)
    q = est.extra.get("quantile")  # the fit's (Student's t of the clusters, else normal)
    q = float(q) if q is not None else unc.quantile(0.95)
    d = prof.value
    ok = math.isfinite(var)
    se = math.sqrt(var) if ok else math.nan
    out = {k: v for k, v in delay_info.items() if k not in ("auto",)}
    out.update(
        value=d, stderr=se, ci95=[max(0.0, d - q * se), d + q * se] if ok else [math.nan, math.nan], fixed=False,
        identifiable=ok,
        method=("output error: profile of the cost over the delay (the other parameters and the initial states "
                "refitted at each delay), minimised by a bounded scalar search (scipy.optimize.minimize_scalar, "
                f"Brent); variance: {est.extra.get('delay_variance_kind', 'not determined')}; the delay's variance is "
                "propagated into the other parameters' covariance through the slope of their optimum in the delay"),
        bounds=list(prof.bounds),
        profile={"delays": list(prof.delays), "cost": list(prof.costs), "curvature": prof.curvature},
    )
    held = est.extra.get("delay_held")
    if held is not None:  # the delay's standard error given the held directions, and their share
        out["held_directions"] = {
            "count": len(held["sensitivity_s"]),
            "stderr_given_held": math.sqrt(held["variance_given_held"]) if ok else math.nan,
            "variance_share": held["variance_share"], "variance_share_offset": held["variance_share_offset"],
            "start_offset_log": held["start_offset_log"], "sensitivity_s": held["sensitivity_s"],
            "held_sd_log": [math.sqrt(max(v, 0.0)) for v in np.diag(held["held_variance_log"])],
            "prior_log_sd": held["prior_log_sd"], "method": held["method"]}
    n_warn = len(est.warnings)
    if not ok:
        est.warnings.append("output error: the delay is not determined by this data (the cost's profile over the "
                            "delay has no positive curvature at its minimum): its interval is not given")
    if prof.at_limit:
        est.warnings.append(f"output error: the delay estimate {d:.4g} s is at the end of the range searched "
                            f"{[round(b, 6) for b in prof.bounds]}: it may lie outside (give another start, e.g. "
                            "least squares' --delay auto)")
    for w in est.warnings[n_warn:]:
        warnings.warn(w, stacklevel=4)
    return out


# A fitted parameter below this fraction of its start has been driven to its bound 0 (its log coordinate towards
# -inf, where the data's information on it vanishes).
AT_ZERO_REL = 1e-6


def _at_zero(est, start):
    """``est`` with each of ``m_pc, I_pc, I_k, f`` that the fit drove to 0 (below :data:`AT_ZERO_REL` of its start)
    reported as not identifiable, on its bound, with the one-sided interval ``[0, nan]``: the information on a log
    coordinate vanishes with the value, so its covariance says nothing there."""
    for name in PHYSICAL:
        pe = est.parameters.get(name)
        s0 = (start or {}).get(name)
        if pe is None or pe.fixed or not s0 or not np.isfinite(pe.value) or pe.value > AT_ZERO_REL * abs(s0):
            continue
        note = ("driven to its bound 0 by the fit (the data alone would put it at or below 0: a sign of model error, "
                "a wrong delay or poor excitation)")
        est.parameters[name] = dataclasses.replace(pe, value=max(float(pe.value), 0.0), stderr=float("nan"),
                                                   ci95=(0.0, float("nan")), identifiable=False, bound_active=True,
                                                   note=note + (f"; {pe.note}" if pe.note else ""))
        est.warnings.append(f"output error: {name} {note}")
    return est


def _with_inputs_report(est, act, delay_info):
    """``est`` with the delay (``extra["delay"]``, ``parameters["delay"]`` when not 0), the per-recording
    inputs (``fit["recordings"]``) and the input parameters' sources (``fit["input_parameters"]``)."""
    est.extra["delay"] = delay_info
    est.fit["recordings"] = act.info
    if act.sources:
        est.fit["input_parameters"] = act.sources
    for name, how in act.sources.items():
        pe = est.parameters.get(name)
        if pe is not None and not pe.fixed:
            note = "input parameter " + how + (f"; {pe.note}" if pe.note else "")
            est.parameters[name] = dataclasses.replace(pe, note=note)
    if not delay_info.get("fixed", True):  # estimated (delay="auto")
        ci = delay_info["ci95"]
        est.parameters["delay"] = ParameterEstimate(
            float(delay_info["value"]), float(delay_info["stderr"]), (float(ci[0]), float(ci[1])),
            bool(delay_info.get("identifiable", True)), fixed=False,
            note="input delay [s] (the input logged at t - delay acts at t), estimated by output error: profile of "
                 "the cost over the delay, interval from its curvature")
    elif delay_info["value"]:
        ci = delay_info.get("ci95") or [delay_info["value"]] * 2
        est.parameters["delay"] = ParameterEstimate(
            float(delay_info["value"]), float(delay_info.get("stderr") or 0.0), (float(ci[0]), float(ci[1])), True,
            fixed=True, note=f"input delay [s], {delay_info['source']}")
    return est


def _make_estimate(model, z, values, fixed_all, ev, layout, n_obs, recs, S_fit, trace, warn, info, opts, coords, x,
                   S_ref, constant=None, delay_slope=None):
    """The :class:`~identification.Estimate` of a fit ending at ``x`` (log-parameters ``z``, initial states
    ``S_fit``): covariance, physical and base-parameter estimates, warnings and statistics; with an assumed
    model ``constant`` (:class:`identification.assumed_constants.AssumedConstant`) the covariance includes its
    uncertainty (:func:`_assumed_sensitivity`).

    ``delay_slope``: for an estimated delay, ``(dz*/dd (p,) [1/s], C'' [1/s^2], dC_k/dd (segments,), the input
    noise's variance of dC/dd [1/s^2] or None)`` of its profile (:mod:`.delay_profile`): the delay's variance
    (:func:`.delay_profile.delay_variance`,
    ``extra["delay_variance"]``) is added to the log-parameters' covariance as ``(dz*/dd) var(d) (dz*/dd)^T``
    (before an assumed constant's share: the delay's is statistical)."""
    from .. import base_parameters as bp
    from .. import uncertainty as unc

    free_names = coords.names
    dof = max(n_obs - layout.n_var, 1)
    geometry = dict(zip(GEOMETRY, (float(g) for g in recs[0].geometry)))
    cov_z, cov_kind, P, cond, sigma2, n_clusters = _covariance(ev, recs, layout, opts, coords, x, S_ref, dof)
    t_dof = n_clusters - 1 if n_clusters >= unc.MIN_CLUSTERS else None
    delay_var = None
    if delay_slope is not None:
        from .delay_profile import delay_variance

        dz, curvature, seg, input_var, held_terms = (tuple(delay_slope) + (None,))[:5]
        delay_var, delay_kind = delay_variance(curvature, sigma2, seg, input_var)
        info = dict(info, delay_input_score_variance=input_var)
        if np.isfinite(delay_var):
            dz = np.asarray(dz, dtype=np.float64)
            E = coords.free_dirs
            if E is not None:  # the held directions stay held
                dz = E @ (E.T @ dz)
            # the other parameters' covariance takes the delay's variance given the held directions (their own
            # dependence on the held directions is another sensitivity, not the delay's)
            cov_z = cov_z + delay_var * np.outer(dz, dz)
            cov_kind += "; plus the estimated delay's variance through the slope of the optimum in the delay"
            if held_terms is not None:  # the delay takes up the held directions' error: its marginal variance
                from .delay_profile import HELD_PRIOR_LOG_SD, held_share

                cross, F_hh, H, grad = held_terms
                share, sens, Sigma_h, offset, share_offset = held_share(curvature, cross, F_hh, sigma2,
                                                                        gradient=grad)
                info = dict(info, delay_held={
                    "variance_given_held": delay_var, "variance_share": share,
                    "variance_share_offset": share_offset, "sensitivity_s": sens.tolist(),
                    "held_variance_log": Sigma_h.tolist(), "start_offset_log": offset.tolist(),
                    "held_directions_log": H.tolist(), "prior_log_sd": HELD_PRIOR_LOG_SD,
                    "method": "the held starts' mean square error through the delay's sensitivity to them: "
                              "(dd/dh) (Sigma_h + delta delta^T) (dd/dh)^T, dd/dh = -C_hd / C'' from the slope "
                              "along the profile of the cost's gradient in the held directions, Sigma_h their "
                              "information with the rest and the delay profiled out plus a prior of log-sd "
                              f"{HELD_PRIOR_LOG_SD:g}, delta the start's offset the data see (a Gauss-Newton step "
                              "of the held directions)"})
                if share > 0:
                    delay_var = delay_var + share
                    delay_kind += (f"; plus the {H.shape[1]} held direction(s)' uncertainty through the delay's "
                                   "sensitivity to them (the profile holds them at their start)")
    cov_stat, dz_dc = cov_z, None
    if constant is not None:
        dz_dc = _assumed_sensitivity(constant, ev, recs, layout, opts, coords, x, S_ref)
        cov_z = assumed_constants.widen(cov_z, dz_dc, constant)

    def linear_fn(zz):  # log-coordinates -> [m_pc, I_pc, I_k, m_pc f]
        return _linear_jit(zz, coords.report_lin)

    structure = bp.base_parameters(model)
    # thousands of residual degrees of freedom: normal quantile; cluster-robust: Student's t with G - 1
    q = unc.quantile(0.95, t_dof)
    parameters, base = bp.physical_estimates(structure, geometry, z, cov_z, cond, linear_fn, fixed=fixed_all,
                                             dof=t_dof)
    _, base_crb = bp.physical_estimates(structure, geometry, z, P, cond, linear_fn, fixed=fixed_all)
    parameters.update(_loss_estimates(coords, z, cov_z, q, info.get("held_directions")))
    if any(name.startswith("tau_c") for name, _ in coords.extras):
        pe = parameters["f"]
        parameters["f"] = dataclasses.replace(pe, note=(pe.note + "; " if pe.note else "")
                                              + "equivalent rolling coefficient mean(tau_c) / N")
    if cond.warning:
        warn.append(cond.warning)
    if sigma2 > unc.VARIANCE_FACTOR_WARN:
        warn.append(unc.model_error_warning(sigma2, "output error"))
    for w in warn:
        warnings.warn(w, stacklevel=3)
    record = None
    if dz_dc is not None:  # (a note, not a Python warning: it changes nothing in the fit)
        stat, _ = bp.physical_estimates(structure, geometry, z, cov_stat, cond, linear_fn, fixed=fixed_all, dof=t_dof)
        record = assumed_constants.physical_report(constant, z, dz_dc, linear_fn, parameters, stat, fixed_all)
        warn.append(record["note"])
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
    if record is not None:
        extra.update(assumed_constants={constant.name: record}, cov_log_statistical=cov_stat)
    if delay_var is not None:
        extra["delay_variance"] = delay_var
        extra["delay_variance_kind"] = delay_kind
    fit = _group_statistics(ev, recs, layout.n_var / max(n_obs, 1))
    groups = {k: {kk: v[kk] for kk in ("rms", "relative_rms", "variance_factor", "lag1_autocorrelation")}
              for k, v in fit.items()}
    fit["groups"] = groups
    fit["variance_factor"] = sigma2
    fit["covariance"] = cov_kind
    fit["cost"] = ev.cost
    fit["start_cost"] = info.get("start_cost")
    fit["noise"] = _noise_report(recs)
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


def _assumed_sensitivity(constant, ev, recs, layout, opts, coords, x, S_ref) -> np.ndarray:
    """``dz/dc`` (p,) of the log-parameters at the optimum ``x`` to an assumed model constant ``c``.

    The implicit function theorem (:func:`.covariance._constant_sensitivity`) with the
    change of the cost's gradient ``J^T r`` (segments and continuity) in ``c`` by central
    differences through the simulation at ``c_0 +- delta`` (the recordings' geometry moved,
    everything else held: the same compiled blocks, so no new compilation; a documented
    alternative to a JVP in ``c``, which would compile the rollout once more).
    """
    from .covariance import _constant_sensitivity

    j = GEOMETRY.index(constant.name)
    delta = constant.delta if jax.dtypes.canonicalize_dtype(jnp.float64) == jnp.float64 else 30.0 * constant.delta
    theta, S_list = _unpack(x, recs, S_ref, layout.p)

    def gradient_at(c):
        moved = []
        for r in recs:
            geo = np.array(r.geometry, dtype=np.float64)
            geo[j] = c
            moved.append(r._replace(geometry=geo))
        return _evaluate(theta, S_list, moved, layout, opts, coords).g

    dg = (gradient_at(constant.value + delta) - gradient_at(constant.value - delta)) / (2.0 * delta)
    return _constant_sensitivity(ev, dg, layout, coords)


def _loss_estimates(coords, z, cov_z, q, held=None) -> dict:
    """:class:`~identification.result.ParameterEstimate` of the loss coefficients ``exp(z_j)``.

    Standard error by the delta method (``v sd(z_j)``), interval ``v exp(+-q sd(z_j))``
    (positive, like the coefficient). A coefficient whose coordinate lies (partly) in a
    direction the fit held (``held`` (p, h), or not in ``coords.free_dirs``) is reported at
    its value with no interval and as not identifiable.
    """
    import math

    out = {}
    E = coords.free_dirs
    H = None
    if held is not None and np.shape(held)[1]:
        H, _ = np.linalg.qr(np.asarray(held, dtype=np.float64))
    for name, j in coords.extras:
        v = float(np.exp(z[j]))
        e = np.zeros(z.shape[0])
        e[j] = 1.0
        if (E is not None and np.linalg.norm(E @ (E.T @ e) - e) > 1e-6) or (
                H is not None and np.linalg.norm(H.T @ e) > 1e-6):
            out[name] = ParameterEstimate(v, math.nan, (math.nan, math.nan), False,
                                          note="not determined by this data: held (at its start, or at the first optimum)")
            continue
        sd = math.sqrt(max(float(cov_z[j, j]), 0.0))
        ok = sd <= REL_SD_MAX
        note = "" if ok else f"poorly determined by this data: relative standard error {sd:.3g}"
        out[name] = ParameterEstimate(v, v * sd, (v * math.exp(-q * sd), v * math.exp(q * sd)), ok, note=note)
    return out


def _snap_losses(held, coords):
    """``held`` (p, h) with each direction that is (nearly, 0.999) one loss coefficient's coordinate ``e_j``
    replaced by exactly ``e_j``: a coefficient the data drive to 0 leaves a column of rounding noise in the
    information, which the column scaling of the report would otherwise blow up."""
    held = np.array(held, dtype=np.float64)
    for col in range(held.shape[1]):
        h = held[:, col] / max(np.linalg.norm(held[:, col]), 1e-300)
        for _, j in coords.extras:
            if abs(h[j]) > 0.999:
                held[:, col] = np.eye(held.shape[0])[j]
    return held


def _free_without(held, coords):
    """:func:`_complement` of ``held`` with exact zeros at the loss coordinates held exactly (see :func:`_snap_losses`)."""
    E = _complement(held, held.shape[0])
    exact = [j for _, j in coords.extras if any(np.array_equal(held[:, c], np.eye(held.shape[0])[j])
                                                for c in range(held.shape[1]))]
    if exact and E.shape[1]:
        E = E.copy()
        E[exact] = 0.0
        E, _ = np.linalg.qr(E)
    return E


def _noise_report(recs) -> dict:
    """Per motion group the recordings have: the noise sd the residuals were divided by (of the first
    recording that has the group; SI units), where it came from (``source``: ``"given"``, ``"sidecar"``,
    ``"data"``, ``"data and default"``, ``"default"`` or :data:`NOISE_AUTO_SOURCE`) and, for a data
    estimate or a default, ``method`` (how the data gave it) and ``note`` (why a default was used)."""
    out = {}
    for name, sl in _GROUPS.items():
        for r in recs:
            if np.any(r.w[..., sl] > 0):
                out[name] = {"sd": [float(v) for v in r.noise_sd[name]], "source": r.noise_source[name]}
                if r.noise_source[name] in ("data", "data and default", "default"):
                    out[name].update((r.noise_info or {}).get(name, {}))
                break
    return out
