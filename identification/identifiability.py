"""Which parameter combinations a recording determines.

For a model and one or more recordings the report gives the base parameters
(:mod:`identification.base_parameters`), the numerical rank and condition
number of the column-scaled regressor, and for each physical parameter
whether the data determine it on its own, only in combination (and which),
or not at all. It is read off the least-squares regressor
(:func:`analyse`) or off any :class:`~identification.result.Estimate`
(:func:`from_estimate`); the output-error fit's estimate carries the same
information for its sensitivity matrix.

Three levels, always in this order:

0. *Structural, the paper model*: its ``I_k`` enters on its own only through
   counter-spinning wheels, which no-slip motion lacks; below 5 % counter-spin
   both estimators report ``m_pc, I_pc, I_k`` (and ``f``) as determined only
   through ``m_e, I_e`` (and ``m_pc f``).
1. *Structural, always*: ``m_p, m_k`` enter both models only through
   ``m_pc = m_p + 4 m_k`` and ``I_pzp, I_kzp`` only through
   ``I_pc = I_pzp + 4 I_kzp``; no data separate them unless one of a pair is fixed.
2. *By this data (numerical rank)*: a base parameter whose regressor column
   is empty or a combination the column-scaled regressor's numerical null
   space touches is not determined (straight-line driving in the rigid model:
   no Coriolis excitation, so ``m_pc`` and ``I_k`` are not separable; no
   rotation, so ``I_e`` is not determined at all).
3. *Statistically*: determined, but with a 95 % interval wider than the
   value (``2 q stderr > |value|``, a relative standard error above 0.255;
   ``max_rel_stderr`` overrides it): reported as poorly determined (not identifiable),
   with the other poorly determined parameters it is correlated with
   (``|correlation| > 0.9``) named as practically not separable (a
   straight-line log whose yaw rate is only sensor noise: the Coriolis
   column is noise, not zero).
"""

from __future__ import annotations

import math

import numpy as np

from .result import REPORTED, Estimate


def from_estimate(estimate: Estimate) -> dict:
    """The identifiability report of a fit (JSON-friendly).

    Args:
        estimate: the :class:`~identification.result.Estimate` of a fit.

    Returns:
        dict with ``model``, ``rank``, ``n_base``, ``condition_number``
        (``None`` when infinite), ``condition_number_determined``,
        ``singular_values``, ``base_parameters`` (name -> expression,
        identifiable), ``parameters`` (name -> identifiable, fixed, note),
        ``not_separable`` (groups of parameters the data do not tell apart)
        and ``warnings``.
    """
    extra = estimate.extra or {}
    base_id = extra.get("base_identifiable")
    exprs = extra.get("base_expressions", estimate.base_names)
    base = {}
    for j, name in enumerate(estimate.base_names):
        base[name] = {
            "expression": exprs[j],
            "identifiable": bool(base_id[j]) if base_id is not None else None,
        }
    params = {
        name: {
            "identifiable": bool(pe.identifiable),
            "fixed": bool(pe.fixed),
            "note": pe.note,
        }
        for name, pe in estimate.parameters.items()
    }
    groups = []
    for name in REPORTED:
        pe = estimate.parameters.get(name)
        if pe is None or pe.identifiable or "not separable from" not in pe.note:
            continue
        partners = pe.note.split("not separable from ", 1)[1].split(";")[0].split(" (")[0]
        group = sorted({name, *[p.strip() for p in partners.split(",")]}, key=REPORTED.index)
        if group not in groups:
            groups.append(group)
    cond = float(estimate.condition_number)
    sv = extra.get("singular_values")
    cdet = extra.get("condition_number_determined")
    return {
        "model": estimate.model,
        "method": estimate.method,
        "rank": int(estimate.rank),
        "n_base": len(estimate.base_names),
        "free_coordinates": list(extra.get("free", estimate.base_names)),
        "condition_number": cond if math.isfinite(cond) else None,
        "condition_number_determined": (float(cdet) if cdet is not None and math.isfinite(cdet) else None),
        "singular_values": [float(s) for s in sv] if sv is not None else None,
        "base_parameters": base,
        "parameters": params,
        "always_in_combination": {
            "m_pc = m_p + 4 m_k": ["m_p", "m_k"],
            "I_pc = I_pzp + 4 I_kzp": ["I_pzp", "I_kzp"],
        },
        "not_separable": groups,
        "warnings": list(estimate.warnings),
    }


def analyse(recordings, *, model: str = "rigid", fixed=None, **kwargs) -> dict:
    """Identifiability report of recordings for ``model`` from the least-squares regressor.

    Args:
        recordings: one :class:`mecjax.recording.Recording` or a sequence.
        model: ``"rigid"`` or ``"paper"``.
        fixed: known values (see :func:`identification.base_parameters.resolve_fixed`).
        **kwargs: passed to :func:`identification.least_squares.fit_least_squares`.

    Returns:
        The report of :func:`from_estimate` (a JSON-friendly ``dict``: rank,
        condition number, base parameters, per-parameter identifiability,
        ``not_separable`` groups, warnings); :func:`summary_lines` prints it.
    """
    from .least_squares import fit_least_squares

    return from_estimate(fit_least_squares(recordings, model=model, fixed=fixed, **kwargs))


def separable(report: dict, a: str, b: str) -> bool:
    """Whether the report's data tell ``a`` and ``b`` apart (both determined).

    Args:
        report: a report of :func:`from_estimate`.
        a, b: parameter names (keys of ``report["parameters"]``, e.g. ``"m_pc"``).

    Returns:
        ``True`` when both ``a`` and ``b`` are identifiable.
    """
    pa, pb = report["parameters"][a], report["parameters"][b]
    return bool(pa["identifiable"] and pb["identifiable"])


def summary_lines(report: dict) -> list[str]:
    """Human-readable lines of the report.

    Args:
        report: a report of :func:`from_estimate`.

    Returns:
        list of ``str``: rank and column-scaled condition number, one line
        per base parameter (expression, identifiable or not), the groups the
        data do not separate, and the combinations that are never separable.
    """
    cond = report["condition_number"]
    lines = [
        f"regressor ({report['method']}, model {report['model']}): rank {report['rank']} of {report['n_base']}, "
        f"condition number (column-scaled) {'inf' if cond is None else f'{cond:.3g}'}",
        "base parameters:",
    ]
    for name, b in report["base_parameters"].items():
        flag = "identifiable" if b["identifiable"] else "NOT determined"
        lines.append(f"  {name:7s} = {b['expression']:26s} {flag}")
    for group in report["not_separable"]:
        lines.append(f"not separable by this data: {', '.join(group)}")
    lines.append("always only in combination: m_p, m_k (through m_pc); I_pzp, I_kzp (through I_pc)")
    return lines


def noise_free_check(estimate: Estimate, truth_base) -> np.ndarray:
    """Relative errors of the identifiable base parameters against true values (nan where not identifiable).

    Args:
        estimate: the :class:`~identification.result.Estimate` of a fit.
        truth_base: (p,) true base parameters in the order of
            ``estimate.base_names`` (SI units).

    Returns:
        (p,) float64 ``|theta_hat - theta| / |theta|`` (dimensionless), ``nan``
        where ``estimate.extra["base_identifiable"]`` is false.
    """
    truth = np.asarray(truth_base, dtype=np.float64)
    ident = np.asarray(estimate.extra.get("base_identifiable", np.ones(truth.shape, bool)))
    err = np.abs(np.asarray(estimate.base_values) - truth) / np.abs(truth)
    return np.where(ident, err, np.nan)
