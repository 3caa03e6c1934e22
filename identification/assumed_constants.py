r"""Systematic uncertainty of an assumed model constant.

An estimator's model holds constants that are not fitted: the geometry, the
rollers' lateral kinematic gain ``g_y`` (``RobotParams.lateral_gain``). When
the data's sidecar gives such a constant it is known; when nothing gives it the
estimator assumes a value ``c_0`` and the estimate ``z(c_0)`` carries the
error ``z(c) - z(c_0) ~ s (c - c_0)`` of the true ``c``, with the sensitivity
``s = dz/dc`` at the solution. That error is the same in every sample (it is
not noise: more data do not shrink it), so the intervals must include it:

    cov z  +=  s s^T  E[(c - c_0)^2],

the *mean square deviation* of the constant from the assumed value under a
documented prior (not the prior's variance about its own mean: the estimate
stays at ``c_0``, so that the model's own data, made with ``c_0``, still fit
exactly).

A measured constant is known only to its standard error ``sd``: the same
widening with ``E[(c - c_0)^2] = sd^2`` (a normal prior about the measured
value). ``--lateral-gain auto`` measures ``g_y`` from the recordings' wheel and
platform motion (:func:`identification.kinematic_gain.estimate`) and gives the
estimators both (geometry ``lateral_gain`` and ``lateral_gain_sd``); a sidecar may
give them too.

This module holds the priors (:class:`AssumedConstant`), the decision whether
a constant is assumed (:func:`assumed_lateral_gain`), the widening
(:func:`widen`) and the report (:func:`report`, :func:`note`); the estimators
compute ``s`` (least squares: implicit differentiation of the normal
equations, :mod:`identification.least_squares`; output error: the implicit
function theorem at the optimum, :mod:`identification.output_error.fit`).

The lateral gain's prior. A mecanum wheel has 8 or more rollers (commercial
wheels: 8 to 16; the tilted-roller formula
:func:`mecjax.kinematics.roller_tilt_gain` gives 0.9740 for 8, 0.9885 for 12,
0.9935 for 16), and ``g_y <= 1`` (the ideal wheel is the limit of many
rollers). So ``g_y`` is taken uniform on ``[roller_tilt_gain(8), 1]``:
with the assumed value 1 its mean square deviation is ``(1 - 0.97400)^2 / 3``,
a root mean square of 0.0150 (the uniform's own sd about its mean 0.987 is
0.0075; its mean is 0.013 from the assumed 1).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Mapping, Sequence

import numpy as np

# Fewest rollers a mecanum wheel of the prior has (see the module docstring).
MIN_ROLLERS = 8
# The relative step of the central differences the estimators take in the constant.
DELTA = 1e-4
# The prefix of the note each fit with an assumed constant carries in Estimate.warnings.
NOTE_PREFIX = "assumed constant"


@dataclasses.dataclass(frozen=True)
class AssumedConstant:
    """A model constant the data's sidecar did not give, and its prior.

    Attributes:
        name: the constant's name (a geometry key, e.g. ``"lateral_gain"``).
        value: the value assumed, ``c_0`` (SI).
        low, high: the prior's support (uniform on ``[low, high]``).
        prior: the prior in words.
        remedy: what the user gives to remove the uncertainty.
        sd: for a measured constant, the measurement's standard error (SI): the prior is then normal,
            ``N(value, sd^2)`` (``low``, ``high``: its 95 % interval), not uniform; ``None`` for an assumed one.
    """

    name: str
    value: float
    low: float
    high: float
    prior: str
    remedy: str
    sd: float | None = None

    @property
    def measured(self) -> bool:
        """Whether the value was measured (a normal prior of sd :attr:`sd`), not assumed."""
        return self.sd is not None

    @property
    def mean_square(self) -> float:
        """``E[(c - value)^2]`` (SI squared): ``sd^2`` for a measured constant, else under the uniform
        prior on ``[low, high]``."""
        if self.sd is not None:
            return float(self.sd) ** 2
        a, b = self.low - self.value, self.high - self.value
        return (a * a + a * b + b * b) / 3.0

    @property
    def rms(self) -> float:
        """``sqrt(E[(c - value)^2])`` (SI)."""
        return math.sqrt(self.mean_square)

    @property
    def delta(self) -> float:
        """The step of the central differences in the constant (:data:`DELTA` of its value)."""
        return DELTA * max(abs(self.value), 1.0)


def lateral_gain_prior(value: float = 1.0) -> AssumedConstant:
    """The prior of the rollers' lateral gain ``g_y``: uniform on ``[roller_tilt_gain(8), 1]``.

    Args:
        value: the gain assumed (default 1, the ideal wheel).

    Returns:
        :class:`AssumedConstant` (root mean square deviation from 1: 0.0150).
    """
    from mecjax.kinematics import roller_tilt_gain

    low = float(roller_tilt_gain(MIN_ROLLERS))
    return AssumedConstant(
        name="lateral_gain", value=float(value), low=low, high=1.0,
        prior=f"g_y uniform on [{low:.3f}, 1] (a wheel of {MIN_ROLLERS} or more rollers)",
        remedy="give n_rollers (or lateral_gain) in the sidecar's geometry, or measure it from a pose (identify's "
               "lateral gain auto)")


def measured_lateral_gain(value: float, sd: float) -> AssumedConstant:
    """A lateral gain measured to a standard error ``sd`` (``--lateral-gain auto``, or a sidecar's
    ``lateral_gain`` with ``lateral_gain_sd``): a normal prior ``N(value, sd^2)``.

    Args:
        value: the measured gain ``g_y`` [-].
        sd: its standard error [-] (positive).

    Returns:
        :class:`AssumedConstant` with :attr:`~AssumedConstant.sd` set (mean square deviation ``sd^2``).
    """
    from .uncertainty import quantile

    value, sd = float(value), float(sd)
    if not (math.isfinite(sd) and sd > 0):
        raise ValueError(f"lateral_gain_sd must be a positive number, got {sd!r}")
    z = quantile(0.95)
    return AssumedConstant(
        name="lateral_gain", value=value, low=value - z * sd, high=value + z * sd,
        prior=f"g_y measured {value:.5g} +- {sd:.2g} (1 sd, normal)",
        remedy="give n_rollers (or an exact lateral_gain without lateral_gain_sd) in the sidecar's geometry",
        sd=sd)


def assumed_lateral_gain(geometries: Sequence[Mapping], model: str) -> AssumedConstant | None:
    """The lateral gain's prior when no recording's geometry gives it exactly, else ``None``.

    The gain is known when a geometry has ``lateral_gain`` (given, or set by
    ``--lateral-gain VALUE``) or ``n_rollers`` (:func:`mecjax.recording.lateral_gain_of`).
    A ``lateral_gain`` with ``lateral_gain_sd`` (measured: ``--lateral-gain auto``
    writes both) is known only to that standard error: :func:`measured_lateral_gain`.
    The paper's model has the ideal wheel's kinematics by definition (no gain to
    be uncertain about): ``None`` for it.

    Args:
        geometries: each fitted recording's geometry (with the caller's overrides).
        model: ``"rigid"`` or ``"paper"``.

    Returns:
        :func:`lateral_gain_prior`, :func:`measured_lateral_gain` or ``None``.

    Raises:
        ValueError: recordings that give a measured gain disagree on it (one robot has one gain; the
            estimators move it for all recordings at once).
    """
    from mecjax.recording import lateral_gain_of

    if model != "rigid" or not geometries:
        return None
    measured = [(float(g["lateral_gain"]), float(g["lateral_gain_sd"])) for g in geometries
                if g.get("lateral_gain_sd") is not None and g.get("lateral_gain") is not None]
    if measured:
        if any(lateral_gain_of(g) != lateral_gain_of(geometries[0]) for g in geometries) or len(set(measured)) > 1:
            raise ValueError("the recordings give different lateral gains or lateral_gain_sd "
                             f"({sorted({lateral_gain_of(g)[0] for g in geometries})}): one robot has one gain; "
                             "give the same lateral_gain (and lateral_gain_sd) in every sidecar")
        value, sd = measured[0]
        return measured_lateral_gain(value, sd) if sd > 0 else None
    if any(lateral_gain_of(g)[1] != "default (ideal wheel)" for g in geometries):
        return None
    return lateral_gain_prior(1.0)


def widen(cov, s, constant: AssumedConstant) -> np.ndarray:
    """``cov + s s^T E[(c - c_0)^2]``.

    Args:
        cov: (k, k) the statistical covariance of the estimate.
        s: (k,) the estimate's sensitivity ``dz/dc`` to the constant at the solution.
        constant: the :class:`AssumedConstant`.

    Returns:
        (k, k) the covariance with the constant's systematic part.
    """
    s = np.asarray(s, dtype=np.float64).reshape(-1)
    return np.asarray(cov, dtype=np.float64) + constant.mean_square * np.outer(s, s)


def note(constant: AssumedConstant) -> str:
    """The note of a fit whose intervals include the constant's uncertainty (for ``Estimate.warnings``)."""
    what = {"lateral_gain": "the rollers' lateral gain g_y"}.get(constant.name, constant.name)
    if constant.measured:
        return (f"{NOTE_PREFIX}: {what} was measured, not known exactly: {constant.value:.5g} +- {constant.sd:.2g} "
                f"(1 sd); the intervals include its uncertainty; {constant.remedy} to remove it")
    given = {"lateral_gain": "(n_rollers or lateral_gain)"}.get(constant.name, "")
    return (f"{NOTE_PREFIX}: {what} was not given {given} nor measured: assumed {constant.value:g}; the intervals "
            f"include its uncertainty ({constant.prior}, rms deviation {constant.rms:.4f}); {constant.remedy} "
            "to remove it").replace("  ", " ")


def report(constant: AssumedConstant, stat_stderr: Mapping[str, float], total_stderr: Mapping[str, float],
           sensitivity: Mapping[str, float] | None = None) -> dict:
    """The JSON-ready record of an assumed constant (``result.json``'s ``assumed_constants[name]``).

    Args:
        constant: the :class:`AssumedConstant`.
        stat_stderr: parameter -> its statistical standard error (SI).
        total_stderr: parameter -> its standard error with the constant's part (SI).
        sensitivity: parameter -> ``d(parameter)/d(constant)`` at the solution (SI per unit of the constant).

    Returns:
        dict with ``value``, ``prior``, ``low``, ``high``, ``measured``, ``rms_deviation``, ``stderr_statistical``,
        ``stderr_total``, ``variance_share`` (parameter -> the constant's share of the total variance,
        in [0, 1]), ``sensitivity`` and ``note``.
    """
    share = {}
    for k, tot in total_stderr.items():
        st = stat_stderr.get(k, math.nan)
        ok = math.isfinite(tot) and math.isfinite(st) and tot > 0
        share[k] = max(0.0, 1.0 - (st * st) / (tot * tot)) if ok else math.nan
    return {"value": constant.value, "prior": constant.prior, "low": constant.low, "high": constant.high,
            "measured": constant.measured, "rms_deviation": constant.rms, "stderr_statistical": dict(stat_stderr),
            "stderr_total": dict(total_stderr), "variance_share": share,
            "sensitivity": dict(sensitivity or {}), "note": note(constant)}


def physical_report(constant: AssumedConstant, z, dz_dc, linear_fn, parameters: Mapping, stat: Mapping,
                    fixed: Mapping) -> dict:
    """:func:`report` for the physical parameters ``m_pc, I_pc, I_k, f`` of a fit in free coordinates ``z``.

    Args:
        constant: the :class:`AssumedConstant`.
        z: (k,) the estimate's free coordinates; dz_dc: (k,) their sensitivity to the constant.
        linear_fn: ``z -> q = [m_pc, I_pc, I_k, m_pc f]`` (JAX-traceable).
        parameters: name -> :class:`~identification.result.ParameterEstimate` with the constant's uncertainty.
        stat: the same without it (the statistical intervals).
        fixed: the user's fixed values (left out).

    Returns:
        :func:`report`'s dict, with ``sensitivity`` ``d(m_pc, I_pc, I_k, f)/dc`` (SI per unit of ``c``).
    """
    import jax
    import jax.numpy as jnp

    zj = jnp.asarray(np.asarray(z, dtype=np.float64))
    dq = np.asarray(jax.jacfwd(linear_fn)(zj)) @ np.asarray(dz_dc, dtype=np.float64)
    q = np.asarray(linear_fn(zj))
    sens = {"m_pc": dq[0], "I_pc": dq[1], "I_k": dq[2],
            "f": (dq[3] - q[3] / q[0] * dq[0]) / q[0] if q[0] != 0 else math.nan}
    names = [n for n in ("m_pc", "I_pc", "I_k", "f") if n not in (fixed or {})]
    return report(constant, {n: float(stat[n].stderr) for n in names}, {n: float(parameters[n].stderr) for n in names},
                  {n: float(sens[n]) for n in names})
