r"""Low-speed rows: where the friction law (4.2) does not describe the wheel, and least squares leaves them out.

The rolling friction of the models is ``N f g(phi_dot_i)`` with the paper's
bipolar sigmoid ``g(x) = 2 / (1 + exp(-10 x)) - 1 = tanh(5 x)`` (4.2), a
smooth stand-in for ``sgn`` (3.20)-(3.23). It describes a wheel well where
the wheel turns fast enough for ``g`` to be saturated (``|phi_dot| >=
0.5 rad/s``: ``tanh(2.5) = 0.987``). Below that the model's friction torque
is a guess in both directions:

- a real wheel (and MuJoCo's joint ``frictionloss``, Coulomb with a
  regularisation of a few hundredths of a rad/s) *sticks*: at rest or
  reversing, its friction torque is whatever holds it, anything within
  ``+-N f``, undetermined by the wheel's motion; while ``g`` gives
  ``N f tanh(5 phi_dot)``, e.g. 15 % of ``N f`` at 0.03 rad/s where MuJoCo
  gives 79 %;
- the regression evaluates ``g`` at the *filtered* wheel speed, which near
  a reversal lags and smooths the true one.

The inverse-dynamics residual of such a sample is therefore not noise but an
unknown torque up to ``N f``, and it does not average out: it biased least
squares on MuJoCo roller logs by up to +4 points in ``f`` and +5 in ``I_k``
(multisine) and by tens of percent in ``I_pc``, ``I_k`` on a
translate-while-turning log (``docs/identification_study.md``, "Stiction:
the low-speed rows"). Leaving those rows out is honest (they carry no
information the model can use) and costs only precision.

:func:`low_speed_rows` marks the samples at which any wheel's speed is below
a threshold (or changes sign between two samples), optionally dilated by a
margin. It works on the wheel speeds the regressor is evaluated on (the
filtered ones, :func:`identification.differentiation.wheel_motion`), and the
rows are left out *after* the zero-phase filter
(:func:`identification.least_squares.prepare_arrays`), which keeps the
covariance exact (the filter's transpose sees the gaps). Measured on the
MuJoCo logs, the threshold alone already removes the friction law's share of
the bias (to within 0.7 points) at :data:`STICTION_LOW_SPEED` = 0.5 rad/s;
dilating the mask by the filter's support (:func:`filter_support`, 0.15 s
holds 90 % of the 5 Hz filter's impulse response) left out 45-62 % of the
rows instead of 26-54 % without removing more of it, so the margin's
default is 0. The option is off by default (:data:`DEFAULT_LOW_SPEED` = 0,
see there why); ``fit_least_squares(..., low_speed=0.5)`` or
``mecjax identify --low-speed 0.5`` turns it on.
"""

from __future__ import annotations

import math

import numpy as np

from .differentiation import FilterSpec, lowpass

# The threshold [rad/s] measured to remove the friction law's share of the bias on data whose wheels
# stick (docs/identification_study.md): below it tanh(5 phi_dot) of (4.2) is under 0.987 of sgn.
STICTION_LOW_SPEED = 0.5
# The default: 0, every row kept (the behaviour before). Leaving the low-speed rows out is not the
# default yet: on the MuJoCo roller logs it removes the friction law's share, but the intervals,
# no longer widened by that misfit, then miss the roller tilt's bias where the geometry does not give
# the rollers (the test log of tests/test_physical_consistency.py: 4 -> 0 of 4 covered; with
# n_rollers given, 4 of 4), and on short logs it costs precision (a third to a half of the rows).
# See docs/identification_study.md, "Stiction: the low-speed rows".
DEFAULT_LOW_SPEED = 0.0
# Default dilation of the low-speed mask on each side [s].
DEFAULT_MARGIN_S = 0.0


def check(threshold, margin_s) -> tuple[float, float]:
    """``(threshold, margin_s)`` as floats, or ``ValueError`` naming the bad one.

    Args:
        threshold: wheel speed [rad/s], ``>= 0`` (0: no low-speed rows).
        margin_s: dilation on each side [s], ``>= 0``.
    """
    out = []
    for label, v, unit in (("low_speed", threshold, "rad/s"), ("low_speed_margin", margin_s, "s")):
        try:
            x = float(v)
        except (TypeError, ValueError):
            raise ValueError(f"{label} must be a number of {unit} >= 0, got {v!r}") from None
        if not (math.isfinite(x) and x >= 0.0):
            raise ValueError(f"{label} must be a finite number of {unit} >= 0, got {v!r}")
        out.append(x)
    return out[0], out[1]


def low_speed_rows(phi_dot, threshold: float = STICTION_LOW_SPEED, margin: int = 0) -> np.ndarray:
    """The samples at which some wheel is slow or reverses, dilated by ``margin`` samples.

    A sample is low-speed when any wheel's ``|phi_dot| < threshold``, or when a
    wheel's speed changes sign between it and a neighbouring sample (a zero
    crossing between two samples, both then marked: a reversal faster than the
    threshold per sample).
    Every sample within ``margin`` samples of a low-speed one is marked too.

    Args:
        phi_dot: (N, 4) wheel speeds [rad/s] on a uniform grid.
        threshold: [rad/s], ``>= 0``; 0 marks nothing (the option off).
        margin: dilation on each side [samples], ``>= 0``.

    Returns:
        (N,) bool, True at the rows to leave out.
    """
    from scipy import ndimage

    w = np.asarray(phi_dot, dtype=np.float64)
    if w.ndim != 2 or w.shape[1] != 4:
        raise ValueError(f"phi_dot must have shape (N, 4) [rad/s], got {w.shape}")
    threshold, _ = check(threshold, 0.0)
    margin = int(margin)
    if margin < 0:
        raise ValueError(f"margin must be a non-negative number of samples, got {margin}")
    low = np.any(np.abs(w) < threshold, axis=1)
    if threshold == 0.0:
        return low  # all False: off
    s = np.sign(w)
    cross = np.any(s[1:] * s[:-1] < 0, axis=1)
    low[1:] |= cross
    low[:-1] |= cross
    if margin > 0 and low.any():
        low = ndimage.binary_dilation(low, structure=np.ones(2 * margin + 1, dtype=bool))
    return low


def filter_support(spec: FilterSpec, sample_rate: float, tol: float = 0.01) -> int:
    """Half-width [samples] of the zero-phase filter's impulse response holding all but ``tol`` of it.

    The smallest ``K`` with ``sum_{|j| > K} |h_j| <= tol sum_j |h_j|`` for the
    impulse response ``h`` of :func:`identification.differentiation.lowpass`
    (computed, not assumed): a disturbance of the raw rows moves the filtered
    rows at most ``K`` samples away by more than ``tol`` of its size. At 1 kHz
    the default Butterworth (5 Hz, order 4, forward-backward) gives 150, 253 and
    350 samples for ``tol`` = 0.1, 0.03, 0.01; Savitzky-Golay its half window.

    Args:
        spec: the filter.
        sample_rate: [Hz].
        tol: the share of the impulse response's absolute sum left outside, in (0, 1).

    Returns:
        ``K`` >= 0 (0 without a filter).
    """
    if not 0.0 < float(tol) < 1.0:
        raise ValueError(f"tol must be in (0, 1), got {tol!r}")
    if spec.method == "none":
        return 0
    if spec.method == "savgol":
        return spec.savgol_window(sample_rate) // 2
    half = int(math.ceil(20.0 * sample_rate / spec.cutoff_hz))
    x = np.zeros(2 * half + 1)
    x[half] = 1.0
    a = np.abs(lowpass(x, sample_rate, spec))
    outside = np.cumsum(a[::-1])[::-1]  # outside[j] = sum_{i >= j} a_i
    total = float(a.sum())
    for K in range(half):
        if outside[half + K + 1] + (total - outside[half - K]) <= tol * total:
            return K
    return half
