"""Plausible values of the lumped parameters a fit leaves undetermined (issue 12).

A parameter the data do not determine can come out of an estimator at any value its (wide)
interval allows: a straight line gives least squares a yaw inertia of -75 % (MuJoCo roller data,
2 s at 50 Hz), and output error, which holds undetermined directions at their start, would keep
it. The rule here decides, for both estimators, which value is reported instead:

* ``I_pc`` (yaw inertia of the whole robot about its centre, kg m^2): the geometry prior
  ``I_PC_PRIOR m_pc d^2``, ``d^2 = s_x^2 + s_y^2`` (the squared distance from the centre to a
  wheel, :func:`centre_distance2`; not the paper's ``rho = R + r``), with the plausible band
  ``I_PC_PLAUSIBLE = [1/6, 1.5] m_pc d^2``. Physical basis: the platform's mass is spread over
  the wheelbase; a uniform plate of half-sides ``s_x, s_y`` has ``m d^2 / 3``, all of the mass
  at the wheel centres ``m d^2``. The band goes from half the
  plate (mass concentrated towards the centre) to 1.5 times the wheel-centre value (parts beyond
  the wheels); the prior is half-way, 0.5. The paper's robot has 0.60, the competition preset 0.59.
* ``m_pc``: no rule. No geometry gives a mass (the same frame carries 3.6 kg or 13 kg), and every
  excitation that moves the robot determines ``m_e = m_pc + 4 I_k / rho^2``, which with
  ``I_k >= 0`` already bounds ``m_pc`` by ``m_e``.
* ``I_k`` (a wheel's spin inertia about its axle): no rule beyond its bound ``I_k >= 0``. A
  ``m_k R^2 / 2``-type bound would need the wheel mass ``m_k``, which the geometry does not give
  (``m_pc = m_p + 4 m_k`` only), and ``I_k`` includes the motor's rotor seen through the
  gearbox (``G^2 I_rotor``), which no wheel-size argument bounds.
* ``f`` (rolling resistance, m): no rule beyond ``f >= 0``: its size depends on the floor and
  the wheels, not on the geometry, and ``m_pc f`` is determined by any log whose wheels turn.

The rule only replaces a value that is *both* not identifiable (the estimator's own decision) and
outside its band, so a determined value, even an odd one, is always the data's, and a plausible
undetermined one is left as it is. A value that is not finite (not determined at all) is not
replaced either: no value is printed then.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping

# Where a value the rule put in place comes from, as ``extra["held_at_start"][name]["source"]`` says.
PRIOR_SOURCE = "the geometry prior"

# I_pc's prior and plausible band, as multiples of m_pc (s_x^2 + s_y^2) (see the module docstring).
I_PC_PRIOR = 0.5
I_PC_PLAUSIBLE = (1.0 / 6.0, 1.5)

# The parameters that have a rule (the others: see the module docstring, why not).
RULES = ("I_pc",)


def centre_distance2(geometry: Mapping) -> float:
    """``s_x^2 + s_y^2`` [m^2]: the squared distance from the platform's centre to a wheel's contact point.

    Args:
        geometry: ``s_x``, ``s_y`` [m] (half the wheelbase and half the track).
    """
    return float(geometry["s_x"]) ** 2 + float(geometry["s_y"]) ** 2


def i_pc_prior(m_pc, geometry: Mapping) -> float:
    """The geometry-based yaw inertia ``I_PC_PRIOR m_pc (s_x^2 + s_y^2)`` [kg m^2].

    Args:
        m_pc: total mass [kg].
        geometry: ``s_x, s_y`` [m] (half the wheelbase and half the track).

    Returns:
        The prior of ``I_pc`` [kg m^2].
    """
    return I_PC_PRIOR * float(m_pc) * centre_distance2(geometry)


def i_pc_band(m_pc, geometry: Mapping) -> tuple[float, float]:
    """The plausible band ``I_PC_PLAUSIBLE m_pc (s_x^2 + s_y^2)`` of ``I_pc`` [kg m^2].

    Args:
        m_pc: total mass [kg].
        geometry: ``s_x, s_y`` [m].

    Returns:
        ``(low, high)`` [kg m^2].
    """
    scale = float(m_pc) * centre_distance2(geometry)
    return I_PC_PLAUSIBLE[0] * scale, I_PC_PLAUSIBLE[1] * scale


@dataclasses.dataclass(frozen=True)
class Replacement:
    """One value the rule replaced.

    Attributes:
        name: the parameter, e.g. ``"I_pc"``.
        value: the prior put in its place (SI).
        estimate: the estimator's own value (SI).
        band: ``(low, high)`` the plausible band the estimate lay outside (SI).
        note: a sentence saying so (for ``ParameterEstimate.note`` and the warnings).
    """

    name: str
    value: float
    estimate: float
    band: tuple[float, float]
    note: str


def plausible_values(values: Mapping, identifiable: Mapping, geometry: Mapping, *, fixed=(),
                     who: str = "the estimate") -> tuple[dict, dict]:
    """The values to report: each parameter with a rule (:data:`RULES`) that is not identifiable and lies
    outside its plausible band replaced by its prior.

    Args:
        values: name -> value (SI), at least ``m_pc`` [kg] and the parameters to check (``I_pc`` [kg m^2]).
        identifiable: name -> whether the estimator determined it (a missing name counts as identifiable:
            kept).
        geometry: ``s_x, s_y`` [m].
        fixed: names the user fixed (kept).
        who: how the note names the value's origin, e.g. ``"least squares' value"``.

    Returns:
        ``(values, replaced)``: a copy of ``values`` with the replacements, and name -> :class:`Replacement`
        of each replaced value (empty when nothing was replaced).
    """
    out, replaced = dict(values), {}
    m_pc = values.get("m_pc")
    if m_pc is None or not math.isfinite(float(m_pc)) or float(m_pc) <= 0:
        return out, replaced  # no mass, no geometric scale
    for name in RULES:
        v = values.get(name)
        if name in fixed or v is None or identifiable.get(name, True) or not math.isfinite(float(v)):
            continue
        lo, hi = i_pc_band(m_pc, geometry)
        if lo <= float(v) <= hi:
            continue
        prior = i_pc_prior(m_pc, geometry)
        ratio = float(v) / (float(m_pc) * centre_distance2(geometry))
        note = (f"{who} {float(v):.4g} is not determined by this data and implausible ({ratio:.3g} m_pc (s_x^2 + "
                f"s_y^2), outside [{I_PC_PLAUSIBLE[0]:.3g}, {I_PC_PLAUSIBLE[1]:.3g}]): {PRIOR_SOURCE} {prior:.4g} kg m^2 "
                f"({I_PC_PRIOR:g} m_pc (s_x^2 + s_y^2)) is used instead")
        out[name] = prior
        replaced[name] = Replacement(name, prior, float(v), (lo, hi), note)
    return out, replaced


def report_plausible(estimate, geometry: Mapping, *, fixed=(), who: str = "least squares' value"):
    """``estimate`` (an :class:`~identification.result.Estimate`) with the values :func:`plausible_values`
    replaces reported at their prior.

    Each replaced parameter keeps ``identifiable = False`` and its standard error (what the data say about
    it); its value becomes the prior, its 95 % interval the hull of the estimator's interval and the
    plausible band (never a narrow interval around the prior: the data do not determine it), and
    ``bound_active`` is cleared (the reported value is off the bound; the note keeps the estimator's own
    value). It is marked as output error marks the values it holds: the note (table and
    ``result.json``'s ``parameters``), a warning, and ``extra["held_at_start"][name] = {"start": prior,
    "source": PRIOR_SOURCE, "estimate": the estimator's value, "band": [low, high]}``.

    Args:
        estimate: the fit (its ``parameters`` are replaced in place; the base parameters, the covariance and
            the fitted system, :func:`identification.fitted.fitted_system`, stay the estimator's own).
        geometry: ``s_x, s_y`` [m].
        fixed: names the user fixed.
        who: how the note names the estimator's value.

    Returns:
        ``estimate``.
    """
    params = estimate.parameters
    values = {k: params[k].value for k in ("m_pc", *RULES) if k in params}
    ident = {k: params[k].identifiable for k in RULES if k in params}
    fixed = set(fixed) | {k for k in RULES if k in params and params[k].fixed}
    _, replaced = plausible_values(values, ident, geometry, fixed=fixed, who=who)
    held = estimate.extra.setdefault("held_at_start", {}) if replaced else None
    for name, rep in replaced.items():
        pe = params[name]
        ci = [c for c in pe.ci95 if math.isfinite(c)]
        lo, hi = min([rep.band[0], *ci]), max([rep.band[1], *ci])
        note = (f"not determined by this data: reported at {PRIOR_SOURCE} {rep.value:.4g} ({I_PC_PRIOR:g} m_pc (s_x^2 "
                f"+ s_y^2)); {who} {rep.estimate:.4g} lies outside the plausible [{rep.band[0]:.4g}, {rep.band[1]:.4g}] "
                f"([{I_PC_PLAUSIBLE[0]:.3g}, {I_PC_PLAUSIBLE[1]:.3g}] m_pc (s_x^2 + s_y^2)); the interval is the data's, "
                "widened to that band")
        params[name] = dataclasses.replace(pe, value=rep.value, ci95=(max(lo, 0.0), hi), identifiable=False,
                                           bound_active=False, note=note + (f"; {pe.note}" if pe.note else ""))
        held[name] = {"start": rep.value, "source": PRIOR_SOURCE, "estimate": rep.estimate, "band": list(rep.band)}
        estimate.warnings.append(f"{name}: {rep.note}")
    return estimate
