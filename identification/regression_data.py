"""The least-squares regression's data: one recording filtered, differentiated and turned into rows.

:func:`prepare` takes a :class:`mecjax.recording.Recording` to the rows of
:class:`RegressionData`: the wheel motion differentiated on a uniform grid
(:mod:`identification.differentiation`), the base-parameter regressor
evaluated there (:mod:`identification.regressor`), the measured torques (or
the input terms of a current or duty recording, :mod:`identification.actuation`)
and the extra columns of the friction family and the body damping, each
filtered by the same zero-phase low-pass. :func:`prepare_arrays` does the same
from arrays with exact derivatives. The fit itself is
:func:`identification.least_squares.fit_least_squares`.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Mapping

import numpy as np

from mecjax.friction import DEFAULT_SLOPE
from mecjax.friction import resolve as resolve_sign

from . import differentiation, low_speed as _low_speed, regressor
from .base_parameters import check_geometry, check_model_geometry
from .differentiation import FilterSpec


@dataclasses.dataclass(frozen=True)
class RegressionData:
    """One recording's filtered regression problem.

    Attributes:
        t: (n,) sample times kept [s].
        y: (n, 4) filtered target torques [N m].
        W: (n, 4, p) filtered base regressor.
        W_raw: (n, 4, p) unfiltered regressor (for the Cramer-Rao bound).
        y_raw: (n, 4) unfiltered target torques.
        keep: (n,) indices of the kept samples in the recording.
        n_total: samples in the recording.
        spec: the filter.
        noise_gain: ``sum g^2`` of the filter's impulse response.
        source: where the motion came from.
        name: a label for reports.
        counter_spin_ss: ``sum (n . phi_ddot / 2)^2`` over the kept samples
            (``n = [1, 1, -1, -1]``): the wheels' counter-spin [rad^2/s^4].
        motion_ss: ``sum |phi_ddot|^2`` over the kept samples [rad^2/s^4].
        U: (n, 4, m) filtered input columns: the measured torque is ``y + U p``
            with ``p`` the free input parameters ``input_names``
            (:mod:`identification.actuation`; ``None``: none).
        U_raw: (n, 4, m) the same unfiltered.
        input_names: the free input parameters (e.g. ``("k_v", "b_emf")``).
        rows_dropped: regression rows left out as missing (inside gaps left by stale rows).
        rows_low_speed: regression rows left out as low-speed (:mod:`identification.low_speed`).
        info: what :func:`prepare` did (input kind, zero power, delay, stale rows), for reports.
        noise_xx: (q, q) second moments that the measured motion's noise adds to the rows
            ``x = [W | U | y]`` (``q = p + m + 1``; :mod:`identification.motion_noise`), summed over
            the kept rows and wheels, for the errors-in-variables correction; ``None``: no correction.
    """

    t: np.ndarray
    y: np.ndarray
    W: np.ndarray
    W_raw: np.ndarray
    y_raw: np.ndarray
    keep: np.ndarray
    n_total: int
    spec: FilterSpec
    noise_gain: float
    source: str
    name: str = ""
    counter_spin_ss: float = 0.0
    motion_ss: float = 0.0
    U: np.ndarray | None = None
    U_raw: np.ndarray | None = None
    input_names: tuple = ()
    rows_dropped: int = 0
    rows_low_speed: int = 0
    info: dict = dataclasses.field(default_factory=dict)
    noise_xx: np.ndarray | None = None


def geometry_of(recording, geometry=None) -> dict:
    """The recording's known geometry (its sidecar's ``R, r, s_x, s_y`` [m], ``g`` [m/s^2], ``lateral_gain``
    [-]) updated by ``geometry``, checked (:func:`identification.base_parameters.check_geometry`)."""
    g = dict(getattr(recording, "geometry", {}) or {})
    g.update(geometry or {})
    return check_geometry(g)


def prepare(
    recording,
    model: str,
    *,
    spec: FilterSpec = FilterSpec(),
    source: str = "auto",
    sign: str = "smooth",
    slope=DEFAULT_SLOPE,
    geometry: Mapping | None = None,
    trim: int | None = None,
    name: str = "",
    hold: str = "auto",
    friction: str = "rolling",
    shared_friction: bool = False,
    damping: str = "none",
    com_offset: bool = False,
    delay: float = 0.0,
    zero_power: str | None = None,
    efficiency: float | None = None,
    motion: differentiation.WheelMotion | None = None,
    low_speed: float = _low_speed.DEFAULT_LOW_SPEED,
    low_speed_margin: float = _low_speed.DEFAULT_MARGIN_S,
) -> RegressionData:
    """Filter, differentiate and build the regression rows of one recording.

    The motion is differentiated on a uniform grid
    (:func:`~identification.differentiation.wheel_motion`: the sample times
    of a uniform recording; irregular ones and stale rows are interpolated
    onto one, and rows inside stale gaps are left out). Input samples held
    constant between samples (zero-order hold, what logs record) act on
    average half a sample later than their time stamp, while the
    differentiated motion at ``t_k`` sees the inputs on both sides of
    ``t_k``: with ``hold="zoh"`` the input is therefore seen through the
    difference stencil that gave the accelerations (a difference of speeds
    is exactly the acceleration's average over the stencil's window:
    :func:`identification.actuation.stencil_average`, whose module
    docstring gives the reason and the numbers); without a centred average
    the estimates are biased by one to three standard errors at
    1 kHz. A current or duty input becomes torques through the motor model
    (:mod:`identification.actuation`): known constants give the torques,
    unknown ones give the input columns ``U``.

    Args:
        recording: a :class:`mecjax.recording.Recording` (uniform or irregular sample times).
        model: ``"rigid"`` or ``"paper"``.
        spec: the zero-phase filter (:class:`~identification.differentiation.FilterSpec`).
        source: motion source for :func:`~identification.differentiation.wheel_motion`.
        sign, slope: the model's friction sign (a string or a sign law, as in
            :func:`fit_least_squares`).
        geometry: overrides of the recording's geometry.
        trim: samples left out at each end (default: the filter's start-up,
            :func:`~identification.differentiation.edge_samples`).
        name: label.
        hold: ``"auto"`` (the recording's ``meta["hold"]``, zero-order hold when it gives none),
            ``"zoh"`` or ``"linear"`` (inputs used as sampled, interpolated).
        delay: input delay [s]: the input acting at ``t`` is the one logged at ``t - delay``.
        zero_power: ``"brake"`` or ``"coast"`` for a duty input (default: the
            recording's ``motor["zero_power"]``, else ``"brake"``).
        efficiency: gearbox efficiency of a current input (default: the sidecar's ``motor["efficiency"]``, else 1).
        motion: the recording's :class:`~identification.differentiation.WheelMotion`
            if already computed (with ``spec`` and ``source``).
        low_speed: rows at which any wheel's (filtered) speed is below this [rad/s],
            or changes sign, are left out after the filter
            (:func:`identification.low_speed.low_speed_rows`; 0: none, the option off).
        low_speed_margin: and every row within this many seconds of one [s].
        com_offset: add the columns of the first moments ``m_pc c_x, m_pc c_y`` (rigid model;
            :func:`identification.regressor.com_columns`) after the damping's.
    """
    from . import actuation

    g = geometry_of(recording, geometry)
    check_model_geometry(model, g)
    sign, slope = resolve_sign(sign, slope)
    if hold == "auto":
        if recording.input_kind == "tau":
            hold = recording.torque_hold
        else:
            h = (recording.meta or {}).get("hold", "zoh")
            hold = "linear" if h is None else str(h)
    if hold not in ("zoh", "linear"):
        raise ValueError(f"hold must be 'auto', 'zoh' or 'linear', got {hold!r}")
    delay = float(delay)
    if not math.isfinite(delay):
        raise ValueError(f"delay must be a finite number of seconds, got {delay!r}")
    if zero_power is None:
        zero_power = (recording.motor or {}).get("zero_power") or "brake"
    if motion is None:
        motion = differentiation.wheel_motion(recording, spec, source)
    act = actuation.actuation(recording.input_kind, recording.motor, efficiency)
    terms = actuation.input_terms(recording, motion.t, motion.phi_dot, delay=delay, zero_power=zero_power, hold=hold,
                                  stencil=(motion.stencil, motion.n_differences))
    if act.kind != "tau" and spec.method != "none":
        # the motion (hence the back-EMF and the regressor) is filtered before the regression filters every
        # column once more: filter the drive the same, or the two large, nearly cancelling terms of a DC motor
        # (k_v u V and b_emf phi_dot) see different filters
        fs = 1.0 / float(np.mean(np.diff(motion.t)))
        terms = {k: (differentiation.lowpass(v, fs, spec) if k in ("uV", "i") else v) for k, v in terms.items()}
    known, cols = actuation.torque_columns(act, terms)
    low_speed, low_speed_margin = _low_speed.check(low_speed, low_speed_margin)
    fs = 1.0 / float(np.mean(np.diff(motion.t)))
    margin = int(round(low_speed_margin * fs))
    slow = _low_speed.low_speed_rows(motion.phi_dot, low_speed, margin)
    data = prepare_arrays(
        motion.t, known, motion.phi_dot, motion.phi_ddot, model, g,
        spec=spec, sign=sign, slope=slope, trim=motion.edge if trim is None else trim,
        source=motion.source, name=name, friction=friction, shared_friction=shared_friction, damping=damping,
        com_offset=com_offset, input_columns=cols if act.names else None, input_names=act.names,
        missing=motion.missing,
        exclude=slow,
    )
    info = {"input": act.describe(), "hold": hold, "delay": delay,
            "stale_rows": int(motion.stale.size), "resampled": bool(motion.resampled),
            "rows_dropped": data.rows_dropped,
            "low_speed": {"threshold": low_speed, "margin_s": low_speed_margin,
                          "rows_dropped": data.rows_low_speed, "rows_kept": int(data.keep.size)}}
    if act.kind == "duty":
        info["zero_power"] = zero_power
    return dataclasses.replace(data, info=info)


def with_inputs(data: RegressionData, recording, motion, model, spec, delay, zero_power, efficiency) -> RegressionData:
    """``data`` (from :func:`prepare` with ``motion``) with its input rows redone for another delay and zero power."""
    from . import actuation

    delay = float(delay)
    hold = data.info["hold"]
    act = actuation.actuation(recording.input_kind, recording.motor, efficiency)
    terms = actuation.input_terms(recording, motion.t, motion.phi_dot, delay=delay, zero_power=zero_power, hold=hold,
                                  stencil=(motion.stencil, motion.n_differences))
    fs = 1.0 / float(np.mean(np.diff(motion.t)))
    if act.kind != "tau" and spec.method != "none":  # as in prepare
        terms = {k: (differentiation.lowpass(v, fs, spec) if k in ("uV", "i") else v) for k, v in terms.items()}
    known, cols = actuation.torque_columns(act, terms)
    y_raw = regressor.target(model, known)
    U_raw = (np.stack([regressor.target(model, cols[..., j]) for j in range(cols.shape[2])], axis=-1)
             if act.names else None)
    if spec.method != "none":
        y = differentiation.lowpass(y_raw, fs, spec)
        U = None if U_raw is None else differentiation.lowpass(U_raw, fs, spec)
    else:
        y, U = y_raw, U_raw
    k = data.keep
    info = {**data.info, "delay": delay}
    if act.kind == "duty":
        info["zero_power"] = zero_power
    return dataclasses.replace(data, y=y[k], y_raw=y_raw[k], U=None if U is None else U[k],
                               U_raw=None if U_raw is None else U_raw[k], input_names=act.names if U is not None else (),
                               info=info)


def centre_held_torques(tau) -> np.ndarray:
    """Zero-order-hold torque samples (N, 4) re-centred on the sample times [N m].

    Sample ``k`` was applied over ``[t_k, t_k+1)``; the motion's derivative at
    ``t_k`` sees ``tau_k-1`` before and ``tau_k`` after, so the torque that
    matches it is their mean. The first row is kept as it is (it falls in the
    trimmed filter start-up).

    Args:
        tau: (N, 4) wheel torque samples [N m], held constant over each sample interval.

    Returns:
        (N, 4) float64 torques [N m]: row 0 unchanged, row ``k >= 1`` is
        ``(tau_{k-1} + tau_k) / 2``.
    """
    tau = np.asarray(tau, dtype=np.float64)
    out = tau.copy()
    out[1:] = 0.5 * (tau[1:] + tau[:-1])
    return out


def prepare_arrays(
    t, tau, phi_dot, phi_ddot, model, geometry, *, spec: FilterSpec = FilterSpec("none"), sign="smooth",
    slope=DEFAULT_SLOPE, trim: int = 0, source: str = "given", name: str = "", friction: str = "rolling",
    shared_friction: bool = False, damping: str = "none", com_offset: bool = False, input_columns=None,
    input_names=(), missing=None,
    exclude=None,
) -> RegressionData:
    """Regression rows from given wheel speeds and accelerations (e.g. exact ones).

    Args:
        t: (N,) [s]; tau: (N, 4) [N m]; phi_dot: (N, 4) [rad/s]; phi_ddot: (N, 4) [rad/s^2].
        model, geometry, sign, slope: as in :func:`prepare`.
        spec: filter applied in parallel to torques and regressor (default: none).
        trim: samples left out at each end.
        friction, shared_friction: the friction family
            (:func:`identification.regressor.friction_names`): its columns follow
            the base parameters' in ``W``.
        damping: ``"none"`` or ``"body"`` (:data:`identification.regressor.DAMPINGS`):
            the body-frame damping's columns (:func:`identification.regressor.damping_columns`)
            follow the friction family's.
        com_offset: the first moments' columns (:func:`identification.regressor.com_columns`,
            rigid model) follow the damping's.
        input_columns: (N, 4, m) input columns (the torque is ``tau + input_columns @ p``
            for the free input parameters ``p`` named ``input_names``), or ``None``.
        input_names: their names.
        missing: (N,) bool rows to leave out of the regression (inside stale gaps), or ``None``.
        exclude: (N,) bool further rows to leave out, counted apart (``rows_low_speed``): the
            low-speed rows of :func:`identification.low_speed.low_speed_rows`, or ``None``.
    """
    t = np.asarray(t, dtype=np.float64)
    tau = np.asarray(tau, dtype=np.float64)
    n = t.shape[0]
    if tau.shape != (n, 4):
        raise ValueError(f"tau must have shape ({n}, 4) [N m], got {tau.shape}")
    for label, a in (("phi_dot", phi_dot), ("phi_ddot", phi_ddot)):
        if np.shape(a) != (n, 4):
            raise ValueError(f"{label} must have shape ({n}, 4), got {np.shape(a)}")
    g = check_geometry(geometry)
    trim = int(trim)
    if trim < 0:
        raise ValueError(f"trim must be a non-negative number of samples, got {trim}")
    if 2 * trim >= n - 1:
        raise ValueError(
            f"the recording {name!r} is too short ({n} samples) for the filter's start-up ({trim} samples at each end); "
            "use a higher cut-off or a longer recording"
        )
    W_raw = regressor.base_regressor(model, g, phi_dot, phi_ddot, sign=sign, slope=slope)
    if friction != "rolling":
        W_raw = np.concatenate([W_raw, regressor.friction_columns(model, phi_dot, friction, shared=shared_friction,
                                                                  sign=sign, slope=slope)], axis=2)
    if damping != "none":
        W_raw = np.concatenate([W_raw, regressor.damping_columns(g, phi_dot, damping)], axis=2)
    if com_offset:
        W_raw = np.concatenate([W_raw, regressor.com_columns(model, g, phi_dot, phi_ddot)], axis=2)
    y_raw = regressor.target(model, tau)
    U_raw = None
    if input_columns is not None:
        cols = np.asarray(input_columns, dtype=np.float64)
        if cols.shape != (n, 4, len(input_names)):
            raise ValueError(f"input_columns must have shape ({n}, 4, {len(input_names)}), got {cols.shape}")
        U_raw = np.stack([regressor.target(model, cols[..., j]) for j in range(cols.shape[2])], axis=-1)
    if spec.method != "none":
        fs = 1.0 / float(np.mean(np.diff(t)))
        W = differentiation.lowpass(W_raw, fs, spec)
        y = differentiation.lowpass(y_raw, fs, spec)
        U = None if U_raw is None else differentiation.lowpass(U_raw, fs, spec)
        gain = differentiation.noise_gain(spec, fs)
    else:
        W, y, U, gain = W_raw, y_raw, U_raw, 1.0
    keep = np.arange(trim, n - trim)
    dropped = 0
    if missing is not None:
        missing = np.asarray(missing, dtype=bool)
        dropped = int(np.sum(missing[keep]))
        keep = keep[~missing[keep]]
    slow = 0
    if exclude is not None:
        exclude = np.asarray(exclude, dtype=bool)
        if exclude.shape != (n,):
            raise ValueError(f"exclude must have shape ({n},), got {exclude.shape}")
        slow = int(np.sum(exclude[keep]))
        if slow and slow == keep.size and np.any(np.abs(W_raw) > 0):  # (no motion at all: _check_excitation says so)
            raise ValueError(
                f"the recording {name or 'given'!r}: every one of its {keep.size} rows is a low-speed row (some wheel "
                "slower than low_speed or reversing), so none is left to fit: lower low_speed (--low-speed), "
                "e.g. to 0")
        if slow == keep.size:  # no motion at all: keep the rows, _check_excitation says what is wrong
            slow = 0
        else:
            keep = keep[~exclude[keep]]
    acc = np.asarray(phi_ddot, dtype=np.float64)[keep]
    spin = float(np.sum((acc @ np.array([1.0, 1.0, -1.0, -1.0]) / 2.0) ** 2))
    return RegressionData(t[keep], y[keep], W[keep], W_raw[keep], y_raw[keep], keep, n, spec, gain, source, name,
                          spin, float(np.sum(acc**2)), None if U is None else U[keep],
                          None if U_raw is None else U_raw[keep], tuple(input_names) if U is not None else (),
                          dropped, slow)


def grid_dt(data: RegressionData) -> float:
    """The sample interval of the (uniform) grid the rows were taken from [s], also when rows were left out."""
    if data.t.shape[0] < 2 or data.keep[-1] == data.keep[0]:
        return 1.0
    return float((data.t[-1] - data.t[0]) / (data.keep[-1] - data.keep[0]))


def filter_transpose(A_trim, data: RegressionData) -> np.ndarray:
    """``F^T A`` for the trimmed rows ``A`` (n, 4, k): zero-pad to the full record and filter."""
    if data.spec.method == "none":
        return A_trim
    full = np.zeros((data.n_total,) + A_trim.shape[1:])
    full[data.keep] = A_trim
    fs = 1.0 / grid_dt(data) if data.t.shape[0] > 1 else 1.0
    return differentiation.lowpass(full, fs, data.spec)
