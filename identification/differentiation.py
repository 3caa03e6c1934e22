r"""Wheel speeds and accelerations from sampled motion, by zero-phase filtering.

The inverse-dynamics regression needs ``phi_dot`` and ``phi_ddot`` at every
sample, while a robot logs encoder angles ``phi`` (quantised to
``2 pi / counts``), perhaps speeds, perhaps a motion-capture pose. The
scheme (:func:`wheel_motion`) is:

1. Low-pass the measured signal with a Butterworth filter of order ``order``
   (default 4) and cut-off ``cutoff_hz`` applied forward and backward
   (``scipy.signal.sosfiltfilt``). The forward-backward pass has the
   magnitude response ``|H(f)|^2 = 1 / (1 + (f/f_c)^(2 order))`` and **zero
   phase**: no time lag between the filtered motion and the torques.
2. Differentiate the filtered samples with second-order central differences
   (``numpy.gradient``): ``phi_dot_k = (phi_{k+1} - phi_{k-1}) / (2 dt)`` and
   the same again for ``phi_ddot``. Their error is
   ``dt^2 phi''' / 6`` per derivative, i.e. a relative
   ``(2 pi f dt)^2 / 6`` at frequency ``f`` (7e-6 at 1 Hz and 1 kHz).
   Differencing is also zero-phase.

Why this cut-off. A mecanum wheel with ``n_rollers`` rollers shows a torque
and speed ripple at the roller-passing frequency
``f_roll = n_rollers |phi_dot| / (2 pi)`` (8 rollers at 10 rad/s: 12.7 Hz),
while the rigid-body excitation lives below about 1 Hz. The default
``cutoff_hz = 5`` Hz passes the excitation unchanged (the gain at 1 Hz is
``1 - 2.6e-6``, at 0.6 Hz ``1 - 4e-8``), attenuates the ripple by 48 dB
(a factor 257) at 10 Hz and by 96 dB at 20 Hz, and keeps the amplified quantisation noise of
the second derivative small. :func:`ripple_frequency` and
:func:`attenuation` quantify this for a given recording.

Unbiased regression ("parallel filtering"). The least-squares fit applies
the *same* zero-phase filter to the measured torques and to every column of
the regressor (computed from the filtered motion), so the regression
equation ``F tau = F W theta`` holds exactly for the linear filter ``F``,
whatever the nonlinearity in the friction sign or the Coriolis term: the
filter removes noise and ripple from both sides equally and moves nothing
in time. Filtering only the motion (not the torques) would instead leave the
ripple in the torques and lag nothing; filtering the torques alone, or with
a filter with phase, would bias the fit.

Ends. Before the forward-backward pass the signal is extended at each end
by its odd reflection (value and slope continue, the curvature flips: a
recording that starts and ends at rest has none). The start-up transient
this excites decays with the filter's slowest pole, time constant
``1 / (2 pi f_c 0.38)`` (0.08 s at 5 Hz); :func:`edge_samples` leaves out
``4 / cutoff_hz`` at each end, where it is below 1e-4 of the signal's
second derivative even for a signal that ends mid-swing. (A cubic
extrapolation instead would continue the curvature but amplify noise and
ripple at the ends.) :func:`edge_samples` gives the
number of samples the fit leaves out at each end (reported, never silent).

Irregular time bases and stale rows. Real logs jitter (20-50 Hz, +-20 %) and
repeat rows (:func:`mecjax.recording.stale_rows`: motion repeated while the
inputs change). The stale rows are treated as missing: their motion is not
used. The motion of the remaining (fresh) samples is interpolated by a cubic
spline (``scipy.interpolate.CubicSpline``, not-a-knot ends; the heading
unwrapped first) onto the uniform grid of as many points from ``t[0]`` to
``t[-1]`` (the mean rate; the sample times themselves when they are uniform),
and from there the scheme above runs unchanged (:func:`resample_motion`).
The spline passes through every fresh sample, so it adds no lag and no
smoothing of its own; its error is of fourth order in the sample interval
(below 1e-4 of the signal at 20 Hz for motion below 1 Hz). Grid rows that fall
inside a gap left by stale rows (between the fresh samples on either side)
are marked ``missing`` (:attr:`WheelMotion.missing`): least squares leaves
them out of the regression and reports how many.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np

DEFAULT_CUTOFF_HZ = 5.0
DEFAULT_ORDER = 4
DEFAULT_N_ROLLERS = 8
METHODS = ("butterworth", "savgol", "none")


@dataclasses.dataclass(frozen=True)
class FilterSpec:
    """The zero-phase low-pass used on motion and torques.

    Attributes:
        method: ``"butterworth"`` (forward-backward Butterworth, default),
            ``"savgol"`` (Savitzky-Golay smoothing/differentiating window,
            also zero-phase) or ``"none"`` (no filtering; exact derivatives
            must then be supplied, or central differences of raw samples are used).
        cutoff_hz: cut-off frequency [Hz] (Butterworth -3 dB point of one
            pass; for Savitzky-Golay the window is chosen so its -3 dB
            point is about ``cutoff_hz``).
        order: Butterworth order (per pass) or Savitzky-Golay polynomial order.
    """

    method: str = "butterworth"
    cutoff_hz: float = DEFAULT_CUTOFF_HZ
    order: int = DEFAULT_ORDER

    def __post_init__(self):
        if self.method not in METHODS:
            raise ValueError(f"filter method must be one of {METHODS}, got {self.method!r}")
        if self.method != "none":
            c = float(self.cutoff_hz)
            if not math.isfinite(c) or c <= 0:
                raise ValueError(f"cutoff_hz must be a positive frequency [Hz], got {self.cutoff_hz!r}")
            if int(self.order) != self.order or self.order < 1:
                raise ValueError(f"filter order must be a positive integer, got {self.order!r}")

    def check_rate(self, sample_rate: float) -> None:
        """Raise ``ValueError`` if the cut-off is not below the Nyquist frequency."""
        if self.method != "none" and not self.cutoff_hz < 0.5 * sample_rate:
            raise ValueError(
                f"cutoff_hz = {self.cutoff_hz} Hz must be below the Nyquist frequency "
                f"{0.5 * sample_rate:g} Hz of the {sample_rate:g} Hz recording"
            )

    def savgol_window(self, sample_rate: float) -> int:
        """Odd Savitzky-Golay window [samples] whose -3 dB point is near ``cutoff_hz``.

        For polynomial order ``p`` and window ``w`` samples the -3 dB
        frequency is about ``(p + 1) / (3.2 w - 4.6) * fs`` (Schafer, 2011).
        """
        w = int(round(((self.order + 1) * sample_rate / self.cutoff_hz + 4.6) / 3.2))
        w = max(w, self.order + 2)
        return w + 1 if w % 2 == 0 else w

    def describe(self) -> dict:
        """The filter as a JSON-ready ``dict`` (``method``, ``cutoff_hz``, ``order``)."""
        return {"method": self.method, "cutoff_hz": float(self.cutoff_hz), "order": int(self.order)}


def _check_uniform(t) -> float:
    t = np.asarray(t, dtype=np.float64)
    _check_increasing(t)
    d = np.diff(t)
    dt = float(np.mean(d))
    bad = np.abs(d - dt) > 1e-6 * dt
    if bad.any():
        row = int(np.flatnonzero(bad)[0]) + 1
        raise ValueError(
            f"differentiation needs uniform sampling: the interval before row {row} is {d[row - 1]:.9g} s, "
            f"the mean is {dt:.9g} s (resample the recording first)"
        )
    return dt


def _check_increasing(t) -> None:
    """Refuse sample times that are not a 1-D, strictly increasing array of at least 3 (rows 1-based)."""
    t = np.asarray(t, dtype=np.float64)
    if t.ndim != 1 or t.shape[0] < 3:
        raise ValueError(f"t must be a 1-D array of at least 3 sample times, got shape {t.shape}")
    d = np.diff(t)
    if np.any(d <= 0):
        row = int(np.flatnonzero(d <= 0)[0]) + 1
        raise ValueError(f"t must be strictly increasing: row {row + 1} ({t[row]}) follows {t[row - 1]}")


@functools.lru_cache(maxsize=64)
def _butter_sos(order: int, cutoff_hz: float, sample_rate: float) -> np.ndarray:
    """SciPy's Butterworth low-pass design in second-order sections (read-only: callers copy it; shared by every call with
    these settings; a least-squares fit filters with one design some 80 times)."""
    from scipy import signal

    sos = signal.butter(order, cutoff_hz, btype="low", fs=sample_rate, output="sos")
    sos.setflags(write=False)
    return sos


def lowpass(x, sample_rate: float, spec: FilterSpec = FilterSpec(), axis: int = 0) -> np.ndarray:
    """Zero-phase low-pass of ``x`` along ``axis`` (samples at ``sample_rate`` [Hz]).

    Args:
        x: array with the time axis ``axis``.
        sample_rate: [Hz].
        spec: the :class:`FilterSpec`.

    Returns:
        The filtered array (same shape); ``x`` itself for ``method="none"``.
    """
    from scipy import signal

    x = np.asarray(x, dtype=np.float64)
    if spec.method == "none":
        return x
    spec.check_rate(sample_rate)
    n = x.shape[axis]
    if spec.method == "butterworth":
        sos = _butter_sos(int(spec.order), float(spec.cutoff_hz), float(sample_rate)).copy()  # (SciPy writes to it)
        padlen = min(n - 1, edge_samples(sample_rate, spec))
        return signal.sosfiltfilt(sos, x, axis=axis, padtype="odd", padlen=padlen)
    w = spec.savgol_window(sample_rate)
    if w > n:
        raise ValueError(f"the recording ({n} samples) is shorter than the Savitzky-Golay window ({w})")
    return signal.savgol_filter(x, w, spec.order, axis=axis, mode="interp")


def derivative(x, dt: float, axis: int = 0) -> np.ndarray:
    """Second-order central difference ``(x_{k+1} - x_{k-1}) / (2 dt)`` (one-sided second-order at the ends).

    Args:
        x: samples with the time axis ``axis`` (at least 3 samples), e.g.
            (N, 4) wheel angles [rad].
        dt: sample interval [s].
        axis: the time axis.

    Returns:
        float64 array of the shape of ``x``: the time derivative [unit of ``x`` / s].
    """
    return np.gradient(np.asarray(x, dtype=np.float64), dt, axis=axis, edge_order=2)


def derivative4(x, dt: float, axis: int = 0) -> np.ndarray:
    """Fourth-order central difference ``(x_{k-2} - 8 x_{k-1} + 8 x_{k+1} - x_{k+2}) / (12 dt)``.

    The Savitzky-Golay derivative of a 5-sample window and polynomial order 4
    (``scipy.signal.savgol_filter(..., deriv=1)``, which that stencil is; at
    the ends the window's polynomial). Its relative error at frequency ``f``
    is ``(2 pi f dt)^4 / 30`` (1.3e-2 at 5 Hz and 40 Hz, where the
    second-order difference's ``(2 pi f dt)^2 / 6`` is 0.10).

    Args:
        x: samples with the time axis ``axis`` (at least 5 samples).
        dt: sample interval [s].
        axis: the time axis.

    Returns:
        float64 array of the shape of ``x`` [unit of ``x`` / s].
    """
    from scipy import signal

    return signal.savgol_filter(np.asarray(x, dtype=np.float64), 5, 4, deriv=1, delta=dt, axis=axis, mode="interp")


# Below this ratio of the grid's sample rate to the filter's cut-off, wheel_motion differentiates with
# the fourth-order difference (derivative4): the second-order one's error at the cut-off would exceed 7e-4.
LOW_RATE_RATIO = 100.0


def edge_samples(sample_rate: float, spec: FilterSpec = FilterSpec()) -> int:
    """Samples at each end where the filter's start-up transient is not negligible.

    About ``4 / cutoff_hz`` seconds (0.8 s at 5 Hz) for the Butterworth
    filter: by then the start-up error of the second derivative of a signal
    that does not start at rest is about 1e-5 of its amplitude,
    half a window for Savitzky-Golay, 1 sample without a filter (the
    one-sided end differences).

    Args:
        sample_rate: [Hz].
        spec: the :class:`FilterSpec`.

    Returns:
        The number of samples to trim at each end: ``ceil(4 sample_rate /
        cutoff_hz)`` (Butterworth), ``window // 2 + 1`` (Savitzky-Golay) or 1.
    """
    if spec.method == "none":
        return 1
    if spec.method == "savgol":
        return spec.savgol_window(sample_rate) // 2 + 1
    return int(math.ceil(4.0 * sample_rate / spec.cutoff_hz))


@dataclasses.dataclass(frozen=True)
class WheelMotion:
    """Wheel speeds and accelerations on the (uniform) grid of a recording.

    Attributes:
        t: (M,) grid times [s]: the sample times of a uniform recording
            without stale rows, else the uniform grid of :func:`resample_motion`.
        phi_dot: (M, 4) [rad/s].
        phi_ddot: (M, 4) [rad/s^2].
        source: which recorded group they came from (``"phi"``, ``"phi_dot"``, ``"pose"``,
            ``"twist"``, ``"given"``).
        spec: the filter used.
        edge: samples at each end affected by the filter's start-up.
        missing: (M,) bool, grid rows inside gaps left by stale rows (``None``: none).
        stale: the recording's stale rows (0-based sample indices).
        resampled: whether the motion was interpolated onto a new grid.
        stencil: the difference that gave the accelerations: ``"central"``
            (:func:`derivative`) or ``"five_point"`` (:func:`derivative4`).
        n_differences: how many times it was applied to the measured signal
            (1 for ``phi_dot`` and ``twist``, 2 for ``phi`` and ``pose``). The
            inputs are seen through the same stencil
            (:func:`identification.actuation.stencil_average`).
    """

    t: np.ndarray
    phi_dot: np.ndarray
    phi_ddot: np.ndarray
    source: str
    spec: FilterSpec
    edge: int
    missing: np.ndarray | None = None
    stale: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0, int))
    resampled: bool = False
    stencil: str = "central"
    n_differences: int = 1


STENCILS = {"central": derivative, "five_point": derivative4}

MOTION_SOURCES = ("phi", "phi_dot", "pose", "twist")


def time_grid(t, rtol: float = 1e-6) -> np.ndarray:
    """The uniform grid the motion is differentiated on: ``t`` itself when uniform (to ``rtol``),
    else ``N`` points evenly from ``t[0]`` to ``t[-1]`` (the mean rate).

    Args:
        t: (N,) strictly increasing sample times [s].

    Returns:
        (N,) float64 grid [s].
    """
    t = np.asarray(t, dtype=np.float64)
    d = np.diff(t)
    if np.all(np.abs(d - d.mean()) <= rtol * d.mean()):
        return t
    return np.linspace(t[0], t[-1], t.shape[0])


def resample_motion(recording, t_grid, stale=()):
    """The recording's motion groups on ``t_grid``, interpolated through the fresh samples.

    A cubic spline (``scipy.interpolate.CubicSpline``, not-a-knot) through
    the samples that are not ``stale``, per group and column (the heading
    unwrapped first).

    Args:
        recording: a :class:`mecjax.recording.Recording`.
        t_grid: (M,) times [s] within the recording.
        stale: 0-based indices of the rows to treat as missing.

    Returns:
        ``(groups, missing)``: name -> (M, k) array for each motion group
        present (``phi, phi_dot, pose, twist``), and the (M,) bool mask of
        grid rows strictly inside a gap left by stale rows.
    """
    from scipy.interpolate import CubicSpline

    t = np.asarray(recording.t, dtype=np.float64)
    tg = np.asarray(t_grid, dtype=np.float64)
    fresh = np.ones(t.shape[0], bool)
    fresh[np.asarray(stale, dtype=int)] = False
    if fresh.sum() < 4:
        raise ValueError(f"the recording has {int(fresh.sum())} fresh rows (not stale): too few to differentiate")
    groups = {}
    for name in MOTION_SOURCES:
        v = getattr(recording, name, None)
        if v is None:
            continue
        v = recording.unwrapped_pose() if name == "pose" else np.asarray(v, dtype=np.float64)
        groups[name] = v if (not (~fresh).any() and tg is t) else CubicSpline(t[fresh], v[fresh], axis=0)(tg)
    tf = t[fresh]
    k = np.searchsorted(tf, tg, side="left")  # tf[k-1] < tg <= tf[k]
    lo = tf[np.clip(k - 1, 0, tf.size - 1)]
    hi = tf[np.clip(k, 0, tf.size - 1)]
    # a gap is wider than the recorded interval there: some stale row lies between two fresh ones
    n_between = np.searchsorted(t, hi, side="left") - np.searchsorted(t, lo, side="right")
    missing = (n_between > 0) & (tg > lo) & (tg < hi)
    after_last = tg > tf[-1]
    before_first = tg < tf[0]
    missing |= after_last | before_first
    return groups, missing


def _pose_to_wheel_speeds(pose, dt, geometry, spec, fs, diff=None):
    """Wheel speeds (N, 4) of the no-slip motion through the given poses."""
    import jax
    import jax.numpy as jnp

    from mecjax import kinematics
    from .base_parameters import check_geometry, params_from_physical

    pose = np.array(pose, dtype=np.float64)
    pose[:, 2] = np.unwrap(pose[:, 2])
    pf = lowpass(pose, fs, spec)
    v_world = (diff or derivative)(pf, dt)
    g = check_geometry(geometry)
    p = params_from_physical({"m_pc": 1.0, "I_pc": 1.0, "I_k": 1.0, "f": 0.0}, g)  # kinematics only
    v_body = jax.vmap(kinematics.world_to_body)(jnp.asarray(pf[:, 2]), jnp.asarray(v_world))
    return np.asarray(jax.vmap(lambda v: kinematics.inverse(p, v))(v_body))


def _twist_to_wheel_speeds(twist, geometry):
    """Wheel speeds (N, 4) of the no-slip motion with the body-frame twist ``[v_x, v_y, beta_dot]``."""
    import jax
    import jax.numpy as jnp

    from mecjax import kinematics
    from .base_parameters import check_geometry, params_from_physical

    g = check_geometry(geometry)
    p = params_from_physical({"m_pc": 1.0, "I_pc": 1.0, "I_k": 1.0, "f": 0.0}, g)  # kinematics only
    return np.asarray(jax.vmap(lambda v: kinematics.inverse(p, v))(jnp.asarray(twist, dtype=jnp.float64)))


def wheel_motion(recording, spec: FilterSpec = FilterSpec(), source: str = "auto", stale=None) -> WheelMotion:
    """Filtered wheel speeds and accelerations of a recording (see the module docstring).

    Args:
        recording: a :class:`mecjax.recording.Recording` (uniform or irregular sample times).
        spec: the zero-phase filter.
        source: ``"phi"`` (encoder angles, differentiated twice), ``"phi_dot"``
            (speeds, filtered and differentiated once), ``"twist"``
            (odometry: the no-slip wheel speeds of the body-frame twist,
            filtered and differentiated once), ``"pose"`` (motion capture or
            odometry: the no-slip wheel speeds of the pose's body velocity; for
            both the wheels' counter-spin is unobservable), or ``"auto"``: the
            first present of ``phi``, ``phi_dot``, ``twist``, ``pose``.
        stale: rows to treat as missing (0-based); default
            :func:`mecjax.recording.stale_rows` of the recording.

    Returns:
        :class:`WheelMotion` on the grid :func:`time_grid` (the sample times
        of a uniform recording), with the rows in stale gaps marked ``missing``.
    """
    from mecjax import recording as _recording

    t = np.asarray(recording.t, dtype=np.float64)
    _check_increasing(t)
    groups = [g for g in ("phi", "phi_dot", "twist", "pose") if getattr(recording, g, None) is not None]
    if source == "auto":
        if not groups:
            raise ValueError("the recording has no motion (phi, phi_dot, twist or pose)")
        source = groups[0]
    elif source not in MOTION_SOURCES:
        raise ValueError(f"motion source must be 'auto', 'phi', 'phi_dot', 'twist' or 'pose', got {source!r}")
    elif source not in groups:
        raise ValueError(f"the recording has no {source!r} to take the motion from (it has {groups})")
    if stale is None:
        stale = _recording.stale_rows(recording) if hasattr(recording, "inputs") else np.zeros(0, int)
    stale = np.asarray(stale, dtype=int)
    tg = time_grid(t)
    resampled = tg is not t or stale.size > 0
    if resampled:
        values, missing = resample_motion(recording, tg, stale)
        values = values[source]
    else:
        values = recording.unwrapped_pose() if source == "pose" else np.asarray(getattr(recording, source))
        missing = None
    dt = float(np.mean(np.diff(tg)))
    fs = 1.0 / dt
    cutoff = spec.cutoff_hz if spec.method != "none" else 0.5 * fs
    diff = derivative4 if fs < LOW_RATE_RATIO * cutoff and tg.shape[0] >= 5 else derivative
    if source == "phi":
        phi_f = lowpass(values, fs, spec)
        phi_dot = diff(phi_f, dt)
    elif source == "phi_dot":
        phi_dot = lowpass(values, fs, spec)
    elif source == "twist":
        phi_dot = lowpass(_twist_to_wheel_speeds(values, recording.geometry), fs, spec)
    else:
        phi_dot = _pose_to_wheel_speeds(values, dt, recording.geometry, spec, fs, diff)
    phi_ddot = diff(phi_dot, dt)
    edge = edge_samples(fs, spec) + (1 if source == "phi" else 0)
    return WheelMotion(tg, phi_dot, phi_ddot, source, spec, edge, missing if (missing is not None and missing.any())
                       else None, stale, resampled, stencil="five_point" if diff is derivative4 else "central",
                       n_differences=2 if source in ("phi", "pose") else 1)


def ripple_frequency(phi_dot, n_rollers: int = DEFAULT_N_ROLLERS) -> np.ndarray:
    """Roller-passing frequency ``n_rollers |phi_dot| / (2 pi)`` [Hz] of each wheel and sample.

    Args:
        phi_dot: wheel speeds [rad/s], any shape (e.g. (N, 4)).
        n_rollers: rollers per wheel.

    Returns:
        float64 array of the shape of ``phi_dot`` [Hz].
    """
    return n_rollers * np.abs(np.asarray(phi_dot, dtype=np.float64)) / (2.0 * math.pi)


def attenuation(f_hz, spec: FilterSpec = FilterSpec(), sample_rate: float | None = None) -> np.ndarray:
    """Amplitude gain of the zero-phase filter at ``f_hz`` [Hz] (1 = passed unchanged).

    For the Butterworth filter run forward and backward the gain is
    ``1 / (1 + (f/f_c)^(2 order))`` (the square of one pass' magnitude).
    For Savitzky-Golay it is computed numerically and needs ``sample_rate``.

    Args:
        f_hz: frequencies [Hz], any shape.
        spec: the :class:`FilterSpec`.
        sample_rate: [Hz]; required for ``method="savgol"``, else unused.

    Returns:
        float64 array of the shape of ``f_hz``: the gain (dimensionless, 1
        everywhere for ``method="none"``).

    Raises:
        ValueError: for Savitzky-Golay without ``sample_rate``.
    """
    f = np.asarray(f_hz, dtype=np.float64)
    if spec.method == "none":
        return np.ones_like(f)
    if spec.method == "butterworth":
        return 1.0 / (1.0 + (f / spec.cutoff_hz) ** (2 * spec.order))
    if sample_rate is None:
        raise ValueError("attenuation of the Savitzky-Golay filter needs the sample rate")
    from scipy import signal

    w = spec.savgol_window(sample_rate)
    h = signal.savgol_coeffs(w, spec.order)
    _, resp = signal.freqz(h, worN=np.atleast_1d(f), fs=sample_rate)
    return np.abs(resp).reshape(f.shape)


def noise_gain(spec: FilterSpec, sample_rate: float, n: int = 4097) -> float:
    """``sum_k g_k^2`` of the filter's impulse response ``g``: white noise of
    variance ``s^2`` has variance ``s^2 sum g_k^2`` after filtering (1 without a filter).

    Args:
        spec: the :class:`FilterSpec`.
        sample_rate: [Hz].
        n: length of the unit impulse that is filtered (raised to at least
            ``8 edge_samples + 1`` so the response is not truncated).

    Returns:
        The variance gain (dimensionless float).
    """
    if spec.method == "none":
        return 1.0
    n = max(n, 8 * edge_samples(sample_rate, spec) + 1)
    delta = np.zeros(n)
    delta[n // 2] = 1.0
    g = lowpass(delta, sample_rate, spec)
    return float(np.sum(g * g))
