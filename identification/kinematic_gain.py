r"""The rollers' lateral kinematic gain ``g_y`` measured from wheel and platform motion.

A mecanum wheel of ``N`` rollers moves the platform sideways ``g_y`` times as
far per wheel turn as the paper's ideal wheel
(:func:`mecjax.kinematics.roller_tilt_gain`, ``RobotParams.lateral_gain``). A recording with both wheel
motion (``phi`` / ``phi_dot``) and platform motion (``pose`` / ``twist``)
measures it: with the ideal wheel's sideways velocity of the wheel speeds
``x = rho/4 ((phi_dot_2 - phi_dot_1) + (phi_dot_3 - phi_dot_4))`` (2.17) and
the platform's measured sideways velocity ``y = v_y``, both filtered alike
(the least-squares filter, :func:`identification.conventions.wheel_and_body_speeds`),

    y = g_y x + e,    g_y = sum(x y) / sum(x^2),

a linear least-squares fit through the origin. Its standard error is the
cluster-robust sandwich over time blocks of :data:`BLOCK_S` (the filtered
residuals are correlated over many samples), ``var = B/(B-1) sum_b (sum_{i in b}
x_i e_i)^2 / (sum x^2)^2``. The counter-spin direction ``n`` does not enter
``x``. The fit takes the rolling radius ``rho = R + r`` as known: a radius
off by 1 % scales ``g_y`` by 1 % (the forward gain ``v_x`` over ``rho/4 sum
phi_dot`` would show it, and is reported as ``forward_gain``). Only the
sideways motion is used; the yaw rate, which carries ``g_y`` through the lever
``s_x/g_y + s_y`` with 0.4 times the sensitivity, is not.
"""

from __future__ import annotations

import numpy as np
from scipy import stats

from .differentiation import FilterSpec

BLOCK_S = 1.0
"""Length [s] of the time blocks of the cluster-robust standard error."""

DETERMINED_HALF_WIDTH = 0.005
"""A gain whose 95 % interval is wider than +- this (0.5 %) is reported as not determined: under half the
difference between 12 rollers (0.9885) and the ideal wheel."""


def _columns(recording, spec):
    from . import conventions, regression_data

    speeds = conventions.wheel_and_body_speeds(recording, spec)
    if speeds is None:
        return None
    w, v_body, keep = speeds
    g = regression_data.geometry_of(recording)
    rho = g["R"] + g["r"]
    w, v_body = w[keep], v_body[keep]
    x = rho / 4.0 * ((w[:, 1] - w[:, 0]) + (w[:, 2] - w[:, 3]))
    fx = rho / 4.0 * ((w[:, 0] + w[:, 1]) + (w[:, 2] + w[:, 3]))
    t = np.asarray(recording.t, dtype=np.float64)[keep]
    return t, x, v_body[:, 1], fx, v_body[:, 0]


def estimate(recordings, spec: FilterSpec = FilterSpec(), level: float = 0.95, block_s: float = BLOCK_S):
    """The lateral gain the recordings' wheel and platform motion show.

    Args:
        recordings: a :class:`mecjax.recording.Recording` or a sequence of them (one robot).
            Those without both wheel and platform motion are skipped.
        spec: the zero-phase filter applied to both (least squares' default: Butterworth, 5 Hz).
        level: the interval's confidence level.
        block_s: the time blocks [s] of the cluster-robust standard error.

    Returns:
        ``None`` when no recording has both motions; else a dict with ``value`` (``g_y`` [-]),
        ``stderr``, ``interval`` ``[low, high]`` at ``level``, ``level``, ``determined`` (the
        interval's half-width at most :data:`DETERMINED_HALF_WIDTH`), ``forward_gain`` (the same fit
        of ``v_x``; 1 when ``rho`` is right), ``n_samples``, ``n_blocks``, ``recordings`` (the
        0-based indices used) and ``sideways_rms`` [m/s] (RMS of ``x``).
    """
    recs = list(recordings) if isinstance(recordings, (list, tuple)) else [recordings]
    used, cols = [], []
    for i, rec in enumerate(recs):
        c = _columns(rec, spec)
        if c is not None and c[0].size > 2:
            used.append(i)
            cols.append(c)
    if not cols:
        return None
    sxx = sum(float(x @ x) for _, x, _, _, _ in cols)
    fxx = sum(float(fx @ fx) for _, _, _, fx, _ in cols)
    n = sum(c[0].size for c in cols)
    out = {"value": float("nan"), "stderr": float("inf"), "interval": [float("nan"), float("nan")], "level": level,
           "determined": False, "forward_gain": float("nan"), "n_samples": int(n), "n_blocks": 0,
           "recordings": used, "sideways_rms": float(np.sqrt(sxx / n))}
    if fxx > 0:
        out["forward_gain"] = sum(float(fx @ vx) for _, _, _, fx, vx in cols) / fxx
    if sxx == 0.0:
        return out
    g = sum(float(x @ y) for _, x, y, _, _ in cols) / sxx
    scores = []
    for t, x, y, _, _ in cols:
        e = y - g * x
        block = np.floor((t - t[0]) / block_s).astype(int)
        scores.append(np.bincount(block, weights=x * e))
    s = np.concatenate(scores)
    B = s.size
    var = (B / (B - 1) if B > 1 else 1.0) * float(s @ s) / sxx**2
    se = float(np.sqrt(var))
    z = float(stats.norm.ppf(0.5 + level / 2.0))
    out.update(value=float(g), stderr=se, interval=[g - z * se, g + z * se], n_blocks=int(B),
               determined=bool(z * se <= DETERMINED_HALF_WIDTH))
    return out


def disagreement(est: dict | None, assumed: float) -> str | None:
    """A warning when a determined estimate's interval excludes the assumed gain, else ``None``.

    Args:
        est: :func:`estimate`'s result (or ``None``).
        assumed: the lateral gain the fit uses [-].

    Returns:
        The warning text (naming ``--lateral-gain``), or ``None``.
    """
    if not est or not est["determined"]:
        return None
    lo, hi = est["interval"]
    if lo <= assumed <= hi:
        return None
    return (f"the wheel and platform motion show a lateral kinematic gain g_y = {est['value']:.5f} "
            f"({est['level']:.0%} interval {lo:.5f} to {hi:.5f}), but the fit assumes {assumed:.5f}: the rollers' "
            "sideways motion per wheel turn differs from the model's; pass --lateral-gain auto (or the value, or "
            "the roller count n_rollers in the sidecar's geometry)")


def assumed_gain(recordings, geometry=None) -> float:
    """The lateral gain a fit of ``recordings`` assumes: the first one's geometry (updated by ``geometry``),
    :func:`mecjax.recording.lateral_gain_of` (its ``lateral_gain``, else its ``n_rollers``' formula, else 1)."""
    from mecjax.recording import lateral_gain_of

    recs = list(recordings) if isinstance(recordings, (list, tuple)) else [recordings]
    value, _ = lateral_gain_of({**(recs[0].geometry or {}), **(geometry or {})})
    return float(value)


def fit_warning(recordings, spec: FilterSpec = FilterSpec(), geometry=None) -> str | None:
    """The estimators' warning when the recordings' wheel and platform motion measure a lateral gain that
    disagrees with the one the fit assumes (:func:`estimate`, :func:`disagreement`, :func:`assumed_gain`).

    Args:
        recordings: a :class:`mecjax.recording.Recording` or a sequence of them (one robot).
        spec: the filter of the estimate (least squares': default Butterworth, 5 Hz).
        geometry: the fit's geometry overrides (e.g. ``{"lateral_gain": 0.99}``).

    Returns:
        The warning text, or ``None`` (no recording measures the gain, it is not determined, or it agrees).
    """
    return disagreement(estimate(recordings, spec), assumed_gain(recordings, geometry))
