r"""Adequacy checks: signals that the model does not describe the data.

Two estimators that rest on different residuals (least squares on torques,
output error on motion) estimate the same parameters; with a model that
describes the data, they agree within their uncertainty. So :func:`compare`
flags

* a parameter (``m_pc, I_pc, I_k, f``, or a base parameter where the
  physical one is not determined) that both determine and whose two
  estimates differ by more than ``q sqrt(se_ls^2 + se_oe^2)`` (``q`` the
  normal quantile of ``level``; the two estimates' correlation is ignored,
  which makes the test conservative where they are positively correlated);
* an output-error fit that, on a held-out recording, predicts the motion
  worse with its final parameters than with its start (least squares by
  default): the fit then followed model error in the fitted data. Start and
  end are simulated as the whole fitted system of
  :func:`identification.fitted.fitted_system` (the robot with its fitted
  losses, the motor in the loop, the delay), so a fit with losses is judged
  with them.

Both are model-error signals, not proofs: they say the intervals of at
least one estimator describe the best fit of its model, not the truth.
"""

from __future__ import annotations

import math

import numpy as np

from . import uncertainty
from .result import Estimate

COMPARED = ("m_pc", "I_pc", "I_k", "f")


# Differences smaller than this fraction of the value are not reported as
# disagreements, however small the intervals: on data a model explains to
# rounding (a simulation of itself) two methods differ by their numerics alone.
MIN_RELATIVE_DIFFERENCE = 1e-3


def disagreements(ls: Estimate, oe: Estimate, *, level: float = 0.95,
                  min_relative: float = MIN_RELATIVE_DIFFERENCE) -> list[dict]:
    """The parameters on which two fits of one robot disagree beyond their combined intervals.

    Args:
        ls, oe: two :class:`~identification.result.Estimate` of the same model (any two methods).
        level: confidence level of the combined interval.
        min_relative: a difference below this fraction of the larger value is
            not a disagreement (see :data:`MIN_RELATIVE_DIFFERENCE`).

    Returns:
        list of dicts ``name, a, b, difference, combined_stderr, z`` (``z`` =
        difference / combined standard error), for each parameter both
        determine with ``|z| > q`` and a relative difference above ``min_relative``.
    """
    if ls.model != oe.model:
        raise ValueError(f"compare fits of one model: got {ls.model!r} and {oe.model!r}")
    q = uncertainty.quantile(level)
    out = []
    checked = set()
    for name in COMPARED:
        a, b = ls.parameters[name], oe.parameters[name]
        if a.fixed or b.fixed or not (a.identifiable and b.identifiable):
            continue
        checked.add(name)
        se = math.hypot(a.stderr, b.stderr)
        d = b.value - a.value
        if se > 0 and abs(d) > q * se and abs(d) > min_relative * max(abs(a.value), abs(b.value)):
            out.append(dict(name=name, a=a.value, b=b.value, difference=d, combined_stderr=se, z=d / se))
    # base parameters both determine, where the physical ones are not compared
    ia = np.asarray(ls.extra.get("base_identifiable", np.ones(len(ls.base_names), bool)))
    ib = np.asarray(oe.extra.get("base_identifiable", np.ones(len(oe.base_names), bool)))
    sa, sb = ls.base_stderr(), oe.base_stderr()
    if not checked:
        for j, name in enumerate(ls.base_names):
            if not (ia[j] and ib[j]):
                continue
            se = math.hypot(sa[j], sb[j])
            d = float(oe.base_values[j] - ls.base_values[j])
            scale = max(abs(float(ls.base_values[j])), abs(float(oe.base_values[j])))
            if se > 0 and abs(d) > q * se and abs(d) > min_relative * scale:
                out.append(dict(name=name, a=float(ls.base_values[j]), b=float(oe.base_values[j]), difference=d,
                                combined_stderr=se, z=d / se))
    return out


def held_out_motion_error(params, recording, *, model: str, sign: str = "smooth", slope: float = 10.0,
                          delay: float = 0.0, motor: dict | None = None) -> float:
    """Mean over the recorded motion groups of the relative RMS simulation error of ``params`` on ``recording``.

    Args:
        params: :class:`mecjax.RobotParams` (its ``losses`` included).
        recording: a held-out :class:`mecjax.recording.Recording` (uniformly sampled).
        model, sign, slope: as in :func:`identification.output_error.fit_output_error`.
        delay, motor: the input delay [s] and the motor model of a current or duty recording
            (:func:`identification.output_error.simulate_outputs`).

    Returns:
        ``mean_g rms(sim_g - rec_g) / rms(rec_g - rec_g[0])`` (dimensionless), over the groups
        ``phi``, ``phi_dot``, ``pose`` the recording has.
    """
    from .output_error import simulate_outputs

    sim = simulate_outputs(params, recording, model=model, sign=sign, slope=slope, delay=delay, motor=motor)
    errs = []
    for name, rec in (("phi", recording.phi), ("phi_dot", recording.phi_dot), ("pose", recording.unwrapped_pose())):
        if rec is None:
            continue
        rec = np.asarray(rec)
        scale = float(np.sqrt(np.mean((rec - rec[0]) ** 2)))
        if scale > 0:
            errs.append(float(np.sqrt(np.mean((sim[name] - rec) ** 2))) / scale)
    return float(np.mean(errs)) if errs else math.nan


def system_motion_error(system, recording) -> float:
    """:func:`held_out_motion_error` of a :class:`~identification.fitted.FittedSystem`: its robot with the
    fitted losses, its motor in the loop, its delay and sign law."""
    return held_out_motion_error(system.params, recording, model=system.model, sign=system.sign,
                                 slope=system.slope, delay=system.delay, motor=system.motor)


def start_and_end_errors(oe_estimate: Estimate, held_out) -> list[tuple[float, float]]:
    """The output-error fit's held-out motion error at its start and at its end.

    Both are simulated with the whole fitted system (:func:`identification.fitted.fitted_system`): the
    robot with its fitted losses (body damping, the wheel-friction family), the fitted motor in the loop
    and the delay; the start takes every fitted quantity at its start value (``extra["init"]``).

    Args:
        oe_estimate: :func:`~identification.output_error.fit_output_error`'s result.
        held_out: a held-out :class:`~mecjax.recording.Recording` or a sequence of them.

    Returns:
        list of ``(start, end)`` relative motion errors (:func:`held_out_motion_error`), one per recording.

    Raises:
        ValueError: the estimate lacks its start (``extra["init"]``), or a quantity the simulation needs.
    """
    from .fitted import fitted_system

    recs = held_out if isinstance(held_out, (list, tuple)) else [held_out]
    init = (oe_estimate.extra or {}).get("init")
    if init is None:
        raise ValueError("the output-error estimate lacks extra['init'] (its start)")
    out = []
    for rec in recs:
        start = fitted_system(oe_estimate, rec, values=init)
        end = fitted_system(oe_estimate, rec)
        out.append((system_motion_error(start, rec), system_motion_error(end, rec)))
    return out


def compare(ls_estimate: Estimate, oe_estimate: Estimate, held_out=None, *, level: float = 0.95) -> list[str]:
    """Model-error warnings from a least-squares and an output-error fit of the same data.

    Args:
        ls_estimate: :func:`~identification.least_squares.fit_least_squares`'s result.
        oe_estimate: :func:`~identification.output_error.fit_output_error`'s result
            (its ``extra["init"]`` is the start it was run from).
        held_out: optional held-out :class:`~mecjax.recording.Recording` (or a
            sequence) of the same robot: the output-error fit's final system must
            predict its motion no worse than its start did (:func:`start_and_end_errors`:
            both with the fitted losses, motor and delay).
        level: confidence level of the combined intervals.

    Returns:
        list of ``str`` warnings (empty when no check fires).
    """
    warn = []
    for d in disagreements(ls_estimate, oe_estimate, level=level):
        warn.append(
            f"least squares and output error disagree on {d['name']}: {d['a']:.4g} vs {d['b']:.4g} "
            f"({abs(d['z']):.1f} combined standard errors, beyond the {level:.0%} interval): a model-error signal; "
            "the intervals describe each method's best fit of this model, not the truth")
    if held_out is not None:
        for i, (e0, e1) in enumerate(start_and_end_errors(oe_estimate, held_out)):
            if e1 > e0:
                warn.append(
                    f"output error ends worse than its start on held-out recording {i + 1}: relative motion error "
                    f"{e1:.3g} against {e0:.3g} at the start: the fit followed model error in the fitted data")
    return warn
