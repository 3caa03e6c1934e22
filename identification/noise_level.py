"""Model-free estimates of a sensor's noise level from its own samples.

The variance factor of a fit compares the model's residuals with the sensors'
noise; it means something only when the noise level does not come from the
same residuals. This module estimates it from the recorded signal alone.

**Differences of order k.** A signal sampled fast enough is smooth at the
sample scale: a polynomial of low degree fits ``k + 1`` neighbouring samples
almost exactly, while white measurement noise does not smooth out. The
``k``-th divided difference over samples ``i .. i+k`` at times ``t_i ..
t_i+k`` (uniform or not),

    D_k y_i = sum_j w_j y_i+j,      w_j = 1 / prod_(l != j) (t_j - t_l),

annihilates polynomials of degree ``< k``; divided by ``||w||`` it leaves
white noise of sd ``sigma`` with sd ``sigma`` exactly, on any time grid, and
the signal ``y^(k)(xi) / (k! ||w||)``, which for a signal of bandwidth
``omega`` sampled every ``h`` falls like ``(omega h / 2)^k``. On a uniform
grid this is ``sd(Delta^k y) / sqrt(binom(2k, k))``. The estimate per order,
``s_k``, is the RMS of these normalised differences about their mean, after
leaving out those beyond :data:`TRIM` robust standard deviations (1.4826
times the median absolute deviation) from their median: sparse features such
as the jerk of a torque step. Over the orders ``1 ..`` :data:`MAX_ORDER`,
``s_k`` falls while the signal dominates and then stays at ``sigma`` (the
noise floor). The *plateau* starts at the first order ``k0`` from which
every ``s_k`` (at least :data:`MIN_PLATEAU` orders up to :data:`MAX_ORDER`)
lies within a factor ``1 +`` :data:`PLATEAU_RTOL` of the others; the estimate
is ``s_k0+1`` (on smooth signals with white noise: about 1 % high, with a
scatter of about 7 % at 200 samples and 2 % at 2000, uniform or jittered).

**Quantised sensors.** Encoder angles lie on a lattice: every step between
samples is an integer number of counts ``q`` (:func:`quantisation_step`
finds ``q`` from the steps themselves). A count's rounding error is uniform,
sd ``q / sqrt(12)``; that is the level, unless the differences find more
(noise added before the quantisation), whichever is larger. (At low speed
the rounding errors of neighbouring samples are correlated, and the
differences alone would underestimate them.)

**Failure modes** (:class:`NoiseLevel` ``ok`` is then false for the
channel, and ``note`` says why; callers fall back to a stated default and
say so):

* *no plateau*: ``s_k`` still falls at :data:`MAX_ORDER`, or never settles:
  the signal is not smooth at the sample scale (slow sampling of a fast
  motion: 20-40 Hz odometry of a jerky robot), or the noise is below what
  the signal's smoothness reveals (noise-free or filtered data). The last
  ``s_k`` is then only an upper bound;
* *no noise*: the plateau lies at the float resolution of the values
  (:data:`FLOAT_FLOOR` times their magnitude), or the channel never changes;
* *too few samples*: fewer than :data:`MIN_SAMPLES` valid samples.

Noise that is correlated in time (odometry drift, a filtered speed) is not
white: the differences then see only its high-frequency part, and the plateau
test usually fails on it; a level the differences find is then a lower
bound of the residuals' scale, and a variance factor above 1 is its sign.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

__all__ = ["NoiseLevel", "MAX_ORDER", "PLATEAU_RTOL", "MIN_PLATEAU", "TRIM", "MIN_SAMPLES", "FLOAT_FLOOR",
           "difference_sd", "quantisation_step", "noise_level", "recording_noise"]

# Highest order of the differences [-].
MAX_ORDER = 8
# The plateau: the orders whose estimates lie within a factor 1 + PLATEAU_RTOL of each other [-].
PLATEAU_RTOL = 0.1
# Fewest orders in a plateau (k0 .. MAX_ORDER) [-].
MIN_PLATEAU = 3
# Normalised differences farther than TRIM robust sd from their median are left out [-].
TRIM = 5.0
# The level on the grid of every second sample may differ from the level by a factor 1 + this
# (more for short signals: _interval_tol) [-].
INTERVAL_RTOL = 0.15
# Fewest valid samples of a channel for an estimate [-].
MIN_SAMPLES = 30
# A plateau below FLOAT_FLOOR times the channel's largest magnitude is float rounding, not noise [-].
FLOAT_FLOOR = 1e-12
# Quantisation: every step within QUANT_TOL counts of an integer number of counts [-], at least
# QUANT_MIN_STEPS nonzero steps, and a count of at most 1/QUANT_MAX_DIVISOR of the smallest step.
QUANT_TOL = 1e-3
QUANT_MIN_STEPS = 5
QUANT_MAX_DIVISOR = 8


@dataclasses.dataclass(frozen=True)
class NoiseLevel:
    """A model-free noise estimate of a signal's columns (:func:`noise_level`).

    Attributes:
        sd: (c,) the noise sd per column, in the signal's units; ``nan`` where ``ok`` is false.
        ok: (c,) bool, whether the column's estimate is usable.
        method: (c,) per column, how it was found: ``"differences"``, ``"quantisation"``,
            or ``""`` where not ok.
        order: (c,) the order of the differences whose ``s_k`` is the estimate (0: none).
        quantum: (c,) the quantisation step ``q`` found (``nan``: not quantised).
        upper_bound: (c,) the smallest ``s_k`` over the orders: an upper bound of the noise sd
            even where no plateau was found (``nan`` with too few samples).
        per_order: (MAX_ORDER, c) ``s_k`` of orders 1 .. MAX_ORDER (``nan``: too few samples).
        note: (c,) per column, why it is not ok (``""`` where ok).
    """

    sd: np.ndarray
    ok: np.ndarray
    method: tuple
    order: np.ndarray
    quantum: np.ndarray
    upper_bound: np.ndarray
    per_order: np.ndarray
    note: tuple


def _difference_weights(t, k):
    """(M, k+1) normalised divided-difference weights of order ``k`` over windows of ``k + 1``
    consecutive samples at times ``t`` (N,): each row annihilates polynomials of degree < k
    and has unit norm; ``None`` on a uniform grid (then the binomial weights apply)."""
    t = np.asarray(t, np.float64)
    d = np.diff(t)
    h = float(np.mean(d))
    if np.all(np.abs(d - h) <= 1e-9 * h):
        return None
    tau = (t - t[0]) / h  # O(1) spacing: the products below stay in range for k <= MAX_ORDER
    M = t.shape[0] - k
    idx = np.arange(M)[:, None] + np.arange(k + 1)[None, :]
    T = tau[idx]  # (M, k+1)
    diff = T[:, :, None] - T[:, None, :]  # (M, k+1, k+1)
    diff[:, np.arange(k + 1), np.arange(k + 1)] = 1.0
    w = 1.0 / np.prod(diff, axis=2)
    return w / np.linalg.norm(w, axis=1, keepdims=True)


def _normalised_differences(t, y, k):
    """(M, c) normalised k-th differences of ``y`` (N, c) at times ``t`` (N,)."""
    W = _difference_weights(t, k)
    if W is None:
        return np.diff(y, n=k, axis=0) / math.sqrt(math.comb(2 * k, k))
    M = y.shape[0] - k
    out = np.zeros((M, y.shape[1]))
    for j in range(k + 1):
        out += W[:, j : j + 1] * y[j : j + M]
    return out


def _robust_rms(d):
    """RMS about the mean of ``d`` (M,) after leaving out values beyond :data:`TRIM` robust sd of the median."""
    med = np.median(d)
    mad = 1.4826 * np.median(np.abs(d - med))
    if mad > 0:
        d = d[np.abs(d - med) <= TRIM * mad]
    return float(np.std(d)) if d.size > 1 else math.nan


def difference_sd(t, y, max_order: int = MAX_ORDER) -> np.ndarray:
    """Noise sd estimates ``s_k`` of each column from its differences of orders 1 .. ``max_order``.

    Args:
        t: (N,) sample times [s], strictly increasing (uniform or not).
        y: (N,) or (N, c) samples, any units.
        max_order: the highest order.

    Returns:
        (max_order, c) ``s_k``: for white noise of sd ``sigma`` on a smooth signal, ``sigma``
        at every order where the signal's k-th differences are negligible (see the module
        docstring); rows of orders with fewer than ``2 k`` differences are ``nan``.
    """
    t = np.asarray(t, np.float64)
    y = np.asarray(y, np.float64)
    y = y[:, None] if y.ndim == 1 else y
    if t.ndim != 1 or t.shape[0] != y.shape[0]:
        raise ValueError(f"t must be (N,) with N = {y.shape[0]} (the samples' rows), got shape {t.shape}")
    if t.shape[0] > 1 and not np.all(np.diff(t) > 0):
        row = int(np.argmin(np.diff(t)))
        raise ValueError(f"t must be strictly increasing; row {row + 2} (t = {t[row + 1]:g} s) does not follow "
                         f"row {row + 1} (t = {t[row]:g} s)")
    out = np.full((max_order, y.shape[1]), np.nan)
    for k in range(1, max_order + 1):
        if y.shape[0] - k < 2 * k:
            break
        d = _normalised_differences(t, y, k)
        out[k - 1] = [_robust_rms(d[:, c]) for c in range(y.shape[1])]
    return out


def quantisation_step(y) -> float:
    """The quantisation step ``q`` of a signal whose every change is a whole number of steps.

    Args:
        y: (N,) samples (e.g. encoder angles [rad]).

    Returns:
        ``q`` in the units of ``y`` (the least-squares step over the changes, given their
        counts), or ``nan`` when the changes are not whole multiples of one step to
        :data:`QUANT_TOL` counts (a continuous signal), or there are fewer than
        :data:`QUANT_MIN_STEPS` nonzero changes.
    """
    y = np.asarray(y, np.float64).ravel()
    if y.size < 2:
        return math.nan
    scale = float(np.max(np.abs(y)))
    d = np.abs(np.diff(y))
    d = d[d > 64 * np.finfo(float).eps * max(scale, np.finfo(float).tiny)]
    if d.size < QUANT_MIN_STEPS:
        return math.nan
    q0 = float(d.min())
    for m in range(1, QUANT_MAX_DIVISOR + 1):
        q = q0 / m
        tol = QUANT_TOL + 8 * np.finfo(float).eps * scale / q
        counts = np.round(d / q)
        if np.all(np.abs(d / q - counts) <= tol):
            return float(np.sum(d * counts) / np.sum(counts * counts))
    return math.nan


def noise_level(t, y, valid=None, max_order: int = MAX_ORDER) -> NoiseLevel:
    """Model-free noise sd of each column of a sampled signal (see the module docstring).

    Args:
        t: (N,) sample times [s], strictly increasing; uniform or jittered.
        y: (N,) or (N, c) samples (e.g. wheel angles [rad], a pose [m, m, rad]: unwrap
            angles first, a wrap is a step the differences would count as noise).
        valid: (N,) bool, the samples to use (e.g. without the stale rows a logger
            repeated); default all. The others are left out, and the differences taken
            on the remaining samples' times.
        max_order: the highest order of the differences.

    Returns:
        :class:`NoiseLevel`.
    """
    t = np.asarray(t, np.float64)
    y = np.asarray(y, np.float64)
    y = y[:, None] if y.ndim == 1 else y
    if valid is not None:
        valid = np.asarray(valid, bool)
        if valid.shape != t.shape:
            raise ValueError(f"valid must be (N,) = {t.shape} bool, got shape {valid.shape}")
        t, y = t[valid], y[valid]
    c = y.shape[1]
    n = t.shape[0]
    per = difference_sd(t, y, max_order) if n >= 2 else np.full((max_order, c), np.nan)
    sd = np.full(c, np.nan)
    ok = np.zeros(c, bool)
    order = np.zeros(c, int)
    quantum = np.full(c, np.nan)
    upper = np.full(c, np.nan)
    method, note = [""] * c, [""] * c
    for j in range(c):
        col = y[:, j]
        s = per[:, j]
        finite = np.isfinite(s)
        upper[j] = float(np.nanmin(s)) if finite.any() else math.nan
        if n < MIN_SAMPLES:
            note[j] = f"too few samples for a noise estimate ({n}, need {MIN_SAMPLES})"
            continue
        scale = float(np.max(np.abs(col)))
        if not np.any(col != col[0]):
            note[j] = "the signal never changes: no noise to measure"
            continue
        quantum[j] = quantisation_step(col)
        k0, level = _plateau(s)
        why = ""
        held = float(np.mean(np.diff(col) == 0))
        if upper[j] <= FLOAT_FLOOR * scale:
            k0 = 0
            why = (f"no measurable noise: the differences fall to {upper[j]:.3g}, the float resolution of values "
                   f"up to {scale:.3g} (noise-free data)")
        elif held > 0.5:
            k0 = 0
            why = (f"the signal repeats its previous value in {100 * held:.0f} % of the samples (held or quantised "
                   "too coarsely for its motion, without a recognisable quantisation step): its differences do "
                   "not measure its noise")
        elif k0 and n // 2 >= MIN_SAMPLES:
            ratio = _interval_check(t, col, level, max_order)
            if abs(math.log(ratio)) > _interval_tol(n):
                k0 = 0
                why = (f"the level changes with the sampling interval ({ratio:.3g} times at twice the interval; "
                       "white noise does not): the differences see the signal (not smooth at the sample scale: "
                       "sampled too slowly for its motion) or noise correlated in time; "
                       f"the noise is at most {upper[j]:.3g}")
        if not k0 and not why:
            top = int(np.flatnonzero(finite)[-1]) if finite.any() else -1
            falling = top >= 1 and s[top] < (1 - PLATEAU_RTOL) * s[top - 1]
            why = (f"no noise floor: the differences of order {top + 1} are still falling ({s[top]:.3g} after "
                   f"{s[top - 1]:.3g}): the noise is below what the signal's smoothness reveals (noise-free or "
                   f"filtered data), at most {upper[j]:.3g}" if falling else
                   "no noise floor: the differences of orders 1 to "
                   f"{top + 1} do not settle (the signal is not smooth at the sample scale: sampled too slowly "
                   f"for its motion, or its noise is correlated in time); the noise is at most {upper[j]:.3g}")
        if math.isfinite(quantum[j]):
            q_sd = quantum[j] / math.sqrt(12.0)
            if k0 and level > (1 + PLATEAU_RTOL) * q_sd:
                sd[j], method[j], order[j] = level, "differences", k0
            else:
                sd[j], method[j] = q_sd, "quantisation"
                order[j] = k0
            ok[j] = True
        elif k0:
            sd[j], method[j], order[j], ok[j] = level, "differences", k0, True
        else:
            note[j] = why
    return NoiseLevel(sd=sd, ok=ok, method=tuple(method), order=order, quantum=quantum, upper_bound=upper,
                      per_order=per, note=tuple(note))


def _plateau(s):
    """``(order, level)``: the plateau's second order (1-based) and its ``s_k``, the estimate; the
    plateau is the first order ``k0`` from which every finite ``s_k`` lies within a factor
    ``1 + PLATEAU_RTOL`` of the others, over at least :data:`MIN_PLATEAU` orders; ``(0, nan)``
    when there is none. (Of the plateau's orders, the second has the least error on smooth
    signals with white noise: at ``k0`` a little of the signal can remain, the higher orders'
    differences overlap more and scatter more.)"""
    s = np.asarray(s, np.float64)
    n = int(np.flatnonzero(np.isfinite(s))[-1]) + 1 if np.isfinite(s).any() else 0
    for k0 in range(1, n - MIN_PLATEAU + 2):
        tail = s[k0 - 1 : n]
        if np.all(tail > 0) and tail.max() <= (1 + PLATEAU_RTOL) * tail.min():
            return k0 + 1, float(s[k0])
    return 0, math.nan


def recording_noise(rec, groups=None) -> dict:
    """:func:`noise_level` of each motion group of a recording, on its sample times.

    The heading is unwrapped first (:meth:`~mecjax.recording.Recording.unwrapped_pose`), and the
    rows the logger repeated (:func:`mecjax.recording.stale_rows`) are left out.

    Args:
        rec: a :class:`mecjax.recording.Recording`.
        groups: the motion groups to estimate (default: all it has, of ``phi`` (N, 4) [rad],
            ``phi_dot`` (N, 4) [rad/s], ``pose`` (N, 3) [m, m, rad], ``twist`` (N, 3)
            [m/s, m/s, rad/s], ``yaw_rate`` (N,) [rad/s]).

    Returns:
        dict group -> :class:`NoiseLevel` (in the group's units), for the groups the recording has.
    """
    from mecjax.recording import stale_rows

    valid = np.ones(rec.n, bool)
    valid[stale_rows(rec)] = False
    out = {}
    for name in groups if groups is not None else rec.motion_groups:
        y = rec.unwrapped_pose() if name == "pose" else getattr(rec, name, None)
        if y is not None:
            out[name] = noise_level(rec.t, y, valid)
    return out


def _interval_tol(n: int) -> float:
    """Tolerance of the logarithm of :func:`_interval_check`'s ratio for ``n`` samples: for white noise
    that logarithm scatters with sd about ``1.3 / sqrt(n)`` (measured, 100 to 5000 samples), and
    exceeds ``4.5 / sqrt(n)`` in about 0.5 % of signals; at least ``log(1 +`` :data:`INTERVAL_RTOL` ``)``."""
    return max(math.log1p(INTERVAL_RTOL), 4.5 / math.sqrt(n))


def _interval_check(t, y, level, max_order):
    """The noise level on the grid of every second sample (both phases pooled) over ``level``: 1 for white
    noise (its level does not depend on the sampling interval), above 1 where the differences see signal
    or correlated noise (a random walk's: sqrt(2)); 1 where the coarser grid finds no plateau."""
    s2 = [difference_sd(t[p::2], y[p::2], max_order)[:, 0] for p in (0, 1)]
    pooled = np.sqrt(0.5 * (s2[0] ** 2 + s2[1] ** 2))
    k, level2 = _plateau(pooled)
    return level2 / level if k and level > 0 else 1.0
