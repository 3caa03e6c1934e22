"""Plausible values of the lumped parameters a fit leaves undetermined (issue 12).

A parameter the data do not determine can come out of an estimator at any value its (wide)
interval allows: a straight line gives least squares a yaw inertia of -75 % (MuJoCo roller data,
2 s at 50 Hz), and output error, which holds undetermined directions at their start, would keep
it. The rule here decides, for both estimators, which value is reported instead:

* ``I_pc`` (yaw inertia of the whole robot about its centre, kg m^2): the geometry prior
  ``I_PC_PRIOR m d^2``, ``d^2 = s_x^2 + s_y^2`` (the squared distance from the centre to a
  wheel, :func:`centre_distance2`; not the paper's ``rho = R + r``), with the plausible band
  ``I_PC_PLAUSIBLE = [1/6, 1.5] m d^2``. Physical basis: the platform's mass is spread over
  the wheelbase; a uniform plate of half-sides ``s_x, s_y`` has ``m d^2 / 3``, all of the mass
  at the wheel centres ``m d^2``. The band goes from half the
  plate (mass concentrated towards the centre) to 1.5 times the wheel-centre value (parts beyond
  the wheels); the prior is half-way, 0.5. The paper's robot has 0.60, the competition preset 0.59.

  The mass scale ``m`` must be one the data (or the user) determine, else the band means nothing
  (a least-squares ``m_pc`` on its bound 1e-9 kg made a determined-looking 0.06 kg m^2
  "implausible" and put 1.7e-11 kg m^2 in its place): :func:`mass_scale` takes ``m_pc`` where it
  is identifiable or fixed and not on its bound; else the effective mass ``m_e = m_pc + 4 I_k /
  rho^2`` (base parameter of both models, :mod:`identification.base_parameters`) where that is
  identifiable: every log that moves the robot determines it, ``m_pc <= m_e`` (``I_k >= 0``), and
  it exceeds ``m_pc`` only by the wheels' spin inertia (0.8 kg of 4.4 kg on the paper's robot),
  well inside the band's width; else there is no scale and the rule does not apply (the value is
  reported as the estimator gives it, not identifiable, with its own interval).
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
outside its band (with a determined mass scale), so a determined value, even an odd one, is always the data's, and a plausible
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
    """The geometry-based yaw inertia ``I_PC_PRIOR m (s_x^2 + s_y^2)`` [kg m^2].

    Args:
        m_pc: the mass scale [kg] (``m_pc``, or the effective mass ``m_e``: :func:`mass_scale`).
        geometry: ``s_x, s_y`` [m] (half the wheelbase and half the track).

    Returns:
        The prior of ``I_pc`` [kg m^2].
    """
    return I_PC_PRIOR * float(m_pc) * centre_distance2(geometry)


def i_pc_band(m_pc, geometry: Mapping) -> tuple[float, float]:
    """The plausible band ``I_PC_PLAUSIBLE m (s_x^2 + s_y^2)`` of ``I_pc`` [kg m^2].

    Args:
        m_pc: the mass scale [kg] (``m_pc``, or the effective mass ``m_e``: :func:`mass_scale`).
        geometry: ``s_x, s_y`` [m].

    Returns:
        ``(low, high)`` [kg m^2].
    """
    scale = float(m_pc) * centre_distance2(geometry)
    return I_PC_PLAUSIBLE[0] * scale, I_PC_PLAUSIBLE[1] * scale


def _positive(x) -> bool:
    return x is not None and math.isfinite(float(x)) and float(x) > 0


def mass_scale(values: Mapping, identifiable: Mapping, *, at_bound=(), fixed=()) -> tuple[float, str] | None:
    """The determined mass [kg] that scales ``I_pc``'s band and prior, and its name (module docstring).

    Args:
        values: ``m_pc`` [kg] and optionally ``m_e`` [kg] (the effective mass ``m_pc + 4 I_k / rho^2``).
        identifiable: ``m_pc`` (missing: counts as identifiable) and ``m_e`` (missing: not identifiable).
        at_bound: names on their physical lower bound (``m_pc`` there is not a scale).
        fixed: names the user fixed (a fixed ``m_pc`` is a scale).

    Returns:
        ``(mass, "m_pc")`` for a finite positive ``m_pc`` that is fixed, or identifiable and not on its
        bound; else ``(mass, "m_e")`` for a finite positive, identifiable ``m_e``; else ``None`` (no
        determined scale: the rule does not apply).
    """
    m_pc, m_e = values.get("m_pc"), values.get("m_e")
    if _positive(m_pc) and ("m_pc" in fixed or (identifiable.get("m_pc", True) and "m_pc" not in at_bound)):
        return float(m_pc), "m_pc"
    if _positive(m_e) and identifiable.get("m_e", False):
        return float(m_e), "m_e"
    return None


@dataclasses.dataclass(frozen=True)
class Replacement:
    """One value the rule replaced.

    Attributes:
        name: the parameter, e.g. ``"I_pc"``.
        value: the prior put in its place (SI).
        estimate: the estimator's own value (SI).
        band: ``(low, high)`` the plausible band the estimate lay outside (SI).
        note: a sentence saying so (for ``ParameterEstimate.note`` and the warnings).
        scale: the mass that scaled the band, ``"m_pc"`` or ``"m_e"`` (:func:`mass_scale`).
    """

    name: str
    value: float
    estimate: float
    band: tuple[float, float]
    note: str
    scale: str = "m_pc"


def plausible_values(values: Mapping, identifiable: Mapping, geometry: Mapping, *, fixed=(), at_bound=(),
                     who: str = "the estimate") -> tuple[dict, dict]:
    """The values to report: each parameter with a rule (:data:`RULES`) that is not identifiable and lies
    outside its plausible band replaced by its prior, the band scaled by the determined mass
    (:func:`mass_scale`; without one nothing is replaced).

    Args:
        values: name -> value (SI), at least ``m_pc`` [kg] and the parameters to check (``I_pc`` [kg m^2]);
            optionally ``m_e`` [kg], the effective mass, the scale where ``m_pc`` is not determined.
        identifiable: name -> whether the estimator determined it (a missing name counts as identifiable:
            kept; a missing ``m_e``: not determined).
        geometry: ``s_x, s_y`` [m].
        fixed: names the user fixed (kept; a fixed ``m_pc`` is a scale).
        at_bound: names on their physical lower bound (an ``m_pc`` there is no scale).
        who: how the note names the value's origin, e.g. ``"least squares' value"``.

    Returns:
        ``(values, replaced)``: a copy of ``values`` with the replacements, and name -> :class:`Replacement`
        of each replaced value (empty when nothing was replaced).
    """
    out, replaced = dict(values), {}
    scale = mass_scale(values, identifiable, at_bound=at_bound, fixed=fixed)
    if scale is None:
        return out, replaced  # no determined mass, no geometric scale
    mass, mass_name = scale
    for name in RULES:
        v = values.get(name)
        if name in fixed or v is None or identifiable.get(name, True) or not math.isfinite(float(v)):
            continue
        lo, hi = i_pc_band(mass, geometry)
        if lo <= float(v) <= hi:
            continue
        prior = i_pc_prior(mass, geometry)
        ratio = float(v) / (mass * centre_distance2(geometry))
        unit = f"{mass_name} (s_x^2 + s_y^2)"
        note = (f"{who} {float(v):.4g} is not determined by this data and implausible ({ratio:.3g} {unit}, outside "
                f"[{I_PC_PLAUSIBLE[0]:.3g}, {I_PC_PLAUSIBLE[1]:.3g}]): {PRIOR_SOURCE} {prior:.4g} kg m^2 "
                f"({I_PC_PRIOR:g} {unit}) is used instead")
        if mass_name == "m_e":
            note += f" (m_pc is not determined: the scale is the determined m_e = m_pc + 4 I_k/rho^2 = {mass:.4g} kg)"
        out[name] = prior
        replaced[name] = Replacement(name, prior, float(v), (lo, hi), note, mass_name)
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
    values, ident, at_bound, fixed_mass = masses_of(estimate)
    values.update({k: params[k].value for k in RULES if k in params})
    ident.update({k: params[k].identifiable for k in RULES if k in params})
    fixed = set(fixed) | fixed_mass | {k for k in RULES if k in params and params[k].fixed}
    _, replaced = plausible_values(values, ident, geometry, fixed=fixed, at_bound=at_bound, who=who)
    held = estimate.extra.setdefault("held_at_start", {}) if replaced else None
    for name, rep in replaced.items():
        pe = params[name]
        ci = [c for c in pe.ci95 if math.isfinite(c)]
        lo, hi = min([rep.band[0], *ci]), max([rep.band[1], *ci])
        unit = f"{rep.scale} (s_x^2 + s_y^2)"
        note = (f"not determined by this data: reported at {PRIOR_SOURCE} {rep.value:.4g} ({I_PC_PRIOR:g} {unit}); "
                f"{who} {rep.estimate:.4g} lies outside the plausible [{rep.band[0]:.4g}, {rep.band[1]:.4g}] "
                f"([{I_PC_PLAUSIBLE[0]:.3g}, {I_PC_PLAUSIBLE[1]:.3g}] {unit}); the interval is the data's, "
                "widened to that band")
        params[name] = dataclasses.replace(pe, value=rep.value, ci95=(max(lo, 0.0), hi), identifiable=False,
                                           bound_active=False, note=note + (f"; {pe.note}" if pe.note else ""))
        held[name] = {"start": rep.value, "source": PRIOR_SOURCE, "estimate": rep.estimate, "band": list(rep.band),
                      "scale": rep.scale}
        estimate.warnings.append(f"{name}: {rep.note}")
    return estimate


def masses_of(estimate) -> tuple[dict, dict, set, set]:
    """What :func:`mass_scale` needs from an :class:`~identification.result.Estimate`.

    Args:
        estimate: a fit with ``parameters["m_pc"]`` and the base parameters (``base_names`` with ``m_e``,
            ``base_values``, ``extra["base_identifiable"]``).

    Returns:
        ``(values, identifiable, at_bound, fixed)``: ``m_pc`` [kg] and ``m_e`` [kg] where the estimate has
        them, whether each is identifiable, and the sets of those on their bound and fixed.
    """
    values, ident, at_bound, fixed = {}, {}, set(), set()
    pe = estimate.parameters.get("m_pc")
    if pe is not None:
        values["m_pc"], ident["m_pc"] = float(pe.value), bool(pe.identifiable)
        if pe.bound_active:
            at_bound.add("m_pc")
        if pe.fixed:
            fixed.add("m_pc")
    names = list(getattr(estimate, "base_names", ()) or ())
    base_ident = (estimate.extra or {}).get("base_identifiable")
    if "m_e" in names and base_ident is not None:
        j = names.index("m_e")
        values["m_e"], ident["m_e"] = float(estimate.base_values[j]), bool(base_ident[j])
    return values, ident, at_bound, fixed
