r"""Least squares' variance factor: its residuals against the noise the sensors alone would put there.

The equation-error residual of recording ``i`` is ``r_i = [W_i | U_i | y_i] c``
(:func:`identification.least_squares.fit_least_squares`'s rows: regressor,
input columns and target, filtered; ``c`` from the estimate,
``extra["row_coefficients"]``). With a model that describes the data, ``r_i`` is
the sensors' noise carried through the regression: the input's (torque,
current or supply voltage) directly, the measured motion's through the
differentiated, filtered regressor. Both are measured by *perturbation*, the
machinery of the errors-in-variables correction
(:func:`identification.motion_noise.perturbation_moments`): the recording gets
``n_draws`` extra draws of white Gaussian noise of the sensor's level, each goes
through the pipeline, and the mean squared change of the residual is the
variance that noise adds:

* input noise: the input rows redone (:func:`identification.regression_data.with_inputs`)
  on each perturbed input, ``E ||d r||^2`` (a pass of the filter per draw, :data:`DRAWS` draws);
* motion noise: ``c^T S_xx c`` with ``S_xx`` the moments of the rows
  (:func:`identification.motion_noise.noise_xx`; the correction's own when it
  was computed at the same level, else :data:`DRAWS` draws).

The variance factor is the residual sum of squares over that expectation, less
the share the fit absorbs (the rank over the effective number of rows),

    vf = sum_i ||r_i||^2 / sum_i (E_in,i + E_motion,i) (1 - rank / n_eff),

about 1 (within ``sqrt(2 / n_eff)`` and the noise levels' own error, a few
per cent) when the model explains the data to the noise level. The levels:
the recording's ``meta["noise"]`` (the sidecar: ``torque_sd_total`` or
``torque_sd`` / ``torque_sd_rel``, ``current_sd``, ``voltage_sd``;
``encoder_counts`` or ``phi_sd``, ``speed_sd``, ``pose_sd``, ``twist_sd``),
else the fit's ``noise_sd`` / ``motion_noise`` where given, else the
model-free level of :mod:`identification.noise_level` from the samples
themselves. Where a level is not established (noise-free or commanded
torques, noise correlated in time: the level's ``note`` says which), the factor
is not measured (``nan``) and least squares reports its design effect instead,
as before.

Above :data:`identification.uncertainty.VARIANCE_FACTOR_WARN` (4, the threshold
output error uses: residuals twice the noise) a warning says that the model does
not explain the data to the noise level and that the intervals then describe
the best fit of this model, not the truth. The threshold is far above the
factor's chance scatter on data a model explains (``sqrt(2 / n_eff)``: under
10 % for a 10 s, 1 kHz log at the default 5 Hz filter) and the noise levels'
error (2-7 %); on the mismatch study's synthetic families it separates the
effects whose residuals are model error from those the model absorbs
(docs/identification_study.md, "Least squares says when the model is wrong").

There is one residual group, the torques (the input side of the regression),
reported in ``fit["groups"]["torque"]`` (``variance_factor``, ``lag1_autocorrelation``:
the keys of output error's motion groups), the expected noise in ``fit["noise_budget"]``
(``noise_rms`` [N m] per row and wheel, and the shares of ``input`` and ``motion`` noise),
the levels used in ``fit["noise"]`` (per sensor group: ``sd``, ``source``, ``note``),
and per recording in ``fit["recordings"][i]`` (``variance_factor``, ``lag1_autocorrelation``).

Quantised encoders: a smooth motion's rounding errors are not white in the band
the regression uses, and the white-noise perturbation of the same sd
(``q / sqrt(12)``) overstates their share: on the 10 s multisine of the paper's
robot, model-made data with 4096-count encoders alone give 0.68 (1024 counts:
0.54), so with the mismatch study's sensors (torque noise 2 % of the RMS
torque, 4096 counts) the factor is about 0.9 on data the model explains. The
error is on the safe side (no false warning), at the cost of some sensitivity.
"""

from __future__ import annotations

import math

import numpy as np

from mecjax.sensors import SensorNoise

from . import motion_noise, uncertainty
from .regression_data import with_inputs

# Noise draws of the perturbations made for the variance factor alone (the input noise's, and the motion
# noise's where the errors-in-variables correction did not measure it at the same level): the expected sum
# of squares from d draws has a relative sampling error of about sqrt(2 / (d n_eff)), 2.7 % with 4 draws
# on a 30 s, 1 kHz log at the 5 Hz filter (n_eff ~ 680 independent residuals): negligible against the
# threshold, at a quarter of the cost of the correction's DEFAULT_DRAWS (each draw is a pass of the pipeline).
DRAWS = 4

# The input group each input kind's noise enters through (a duty's is the supply voltage's reading).
INPUT_GROUP = {"tau": "tau", "current": "current", "duty": "voltage"}
# The sidecar's sd of each input group (meta["noise"]).
_INPUT_KEY = {"current": "current_sd", "voltage": "voltage_sd"}


def _noise_meta(rec) -> dict:
    noise = rec.meta.get("noise") if isinstance(rec.meta, dict) else None
    return noise if isinstance(noise, dict) else {}


# The notes of identification.noise_level for a channel that has no noise at all (its level is then 0).
_NO_NOISE = ("no measurable noise", "the signal never changes")


def _data_level(rec, group, values, stale=()):
    """Model-free level (k,) of a group's channels, or ``(None, note)`` where some channel has none.

    A channel without measurable noise (at the float resolution of its values, or constant) has level 0.
    """
    from .noise_level import noise_level

    fresh = np.ones(rec.n, bool)
    fresh[np.asarray(stale, dtype=int)] = False
    level = noise_level(rec.t, values, valid=fresh)
    none = np.array([n.startswith(_NO_NOISE) for n in level.note])
    bad = ~level.ok & ~none
    if bad.any():
        notes = [n for n, b in zip(level.note, bad) if b]
        return None, notes[0] + (f" (and {len(notes) - 1} more channel(s))" if len(notes) > 1 else "")
    return np.where(level.ok, np.nan_to_num(np.asarray(level.sd, dtype=np.float64)), 0.0), ""


def input_noise_sd(rec, given=None) -> dict:
    """The noise sd of a recording's input samples.

    Args:
        rec: a :class:`mecjax.recording.Recording`.
        given: a torque sd [N m] the caller knows (``fit_least_squares(noise_sd=...)``; torque inputs only).

    Returns:
        ``{"group", "sd" ((k,) in the group's units, or None: not established), "source" ("given",
        "sidecar", "data" or "none"), "note"}``.
    """
    group = INPUT_GROUP[rec.input_kind]
    values = np.asarray(getattr(rec, group), dtype=np.float64).reshape(rec.n, -1)
    k = values.shape[1]
    out = {"group": group, "sd": None, "source": "none", "note": ""}
    if given is not None and group == "tau":
        return {**out, "sd": np.full(k, float(given)), "source": "given"}
    noise = _noise_meta(rec)
    if group == "tau":
        if noise.get("torque_sd_total") is not None:
            sd = float(noise["torque_sd_total"])
        elif noise.get("torque_sd") is not None or noise.get("torque_sd_rel") is not None:
            sd = SensorNoise(torque_sd=float(noise.get("torque_sd") or 0.0),
                             torque_sd_rel=float(noise.get("torque_sd_rel") or 0.0)).torque_sd_for(values)
        else:
            sd = None
    else:
        sd = noise.get(_INPUT_KEY[group])
    if sd is not None:
        return {**out, "sd": np.full(k, float(sd)), "source": "sidecar"}
    sd, note = _data_level(rec, group, values)
    if sd is None:
        return {**out, "note": f"{group}: {note}"}
    return {**out, "sd": sd, "source": "data"}


def motion_noise_level(rec, motion, fitted_sd=None, given: bool = False) -> dict:
    """The noise sd of the motion group the regression differentiates.

    Args:
        rec: the recording; motion: its :class:`~identification.differentiation.WheelMotion`.
        fitted_sd: the sd (k,) the errors-in-variables correction used (or ``None``).
        given: whether ``fitted_sd`` was given by the caller (``motion_noise=`` numbers) rather than estimated.

    Returns:
        ``{"group", "sd" ((k,) or None), "source", "note"}`` as :func:`input_noise_sd`.
    """
    group = motion.source
    out = {"group": group, "sd": None, "source": "none", "note": ""}
    values = motion_noise.source_values(rec, group)
    k = values.shape[1]
    if given and fitted_sd is not None:
        return {**out, "sd": np.asarray(fitted_sd, dtype=np.float64), "source": "given"}
    noise = _noise_meta(rec)
    sd = None
    if group == "phi":
        counts = noise.get("encoder_counts")
        sd = 2 * math.pi / float(counts) / math.sqrt(12.0) if counts else noise.get("phi_sd")
    elif group == "phi_dot":
        sd = noise.get("speed_sd")
    elif group in ("pose", "twist"):
        sd = noise.get(f"{group}_sd")
    if sd is not None and np.any(np.asarray(sd, dtype=np.float64) > 0):
        return {**out, "sd": np.broadcast_to(np.asarray(sd, dtype=np.float64), (k,)).copy(), "source": "sidecar"}
    if fitted_sd is not None and np.all(np.asarray(fitted_sd) > 0):
        return {**out, "sd": np.asarray(fitted_sd, dtype=np.float64), "source": "data"}
    sd, note = _data_level(rec, group, values, motion.stale)
    if sd is None:
        return {**out, "note": f"{group}: {note}"}
    return {**out, "sd": sd, "source": "data"}


def _split(c, d):
    """``c`` of :func:`~identification.least_squares._row_coefficients` by part: (W (p,), {input name: c}, y)."""
    p = d.W.shape[2]
    return c[:p], {n: float(c[p + j]) for j, n in enumerate(d.input_names)}, float(c[-1])


def _residual(d, c_w, c_u, c_y):
    """``[W | U | y] @ c`` (n, 4) of prepared data ``d`` (input columns by name; those ``d`` lacks count 0)."""
    r = d.W @ c_w + c_y * d.y
    for j, n in enumerate(d.input_names):
        r = r + c_u.get(n, 0.0) * d.U[..., j]
    return r


def input_noise_variance(rec, data, motion, c, sd, group, *, model, spec, delay, zero_power, efficiency,
                         n_draws=DRAWS, seed=motion_noise.SEED) -> float:
    """``E ||d r||^2``: what white input noise of sd ``sd`` adds to the residual's sum of squares.

    Args:
        rec: the recording; data: its :class:`~identification.regression_data.RegressionData` as fitted;
        motion: its wheel motion; c: the residual's row coefficients; sd: (k,) the input group's noise sd;
        group: that group (``"tau"``, ``"current"``, ``"voltage"``).
        model, spec, delay, zero_power, efficiency: as the fit prepared ``data``
            (:func:`~identification.regression_data.with_inputs`).
        n_draws, seed: the perturbation's draws.

    Returns:
        The expected sum of squares over the fitted rows and wheels [N^2 m^2].
    """
    c_w, c_u, c_y = _split(np.asarray(c, dtype=np.float64), data)

    def rows_of(r):
        d = with_inputs(data, r, motion, model, spec, delay, zero_power, efficiency)
        return _residual(d, c_w, c_u, c_y)[..., None]

    base = rows_of(rec)
    S = motion_noise.perturbation_moments(rec, group, sd, rows_of, base, n_draws=n_draws, seed=seed)
    return float(S[0, 0])


def motion_noise_variance(S_xx, c, data) -> float:
    """``c^T S_xx c``: what the motion noise adds to the residual's sum of squares.

    ``S_xx`` (q, q): the moments of the rows ``[W | U | y]`` (:func:`identification.motion_noise.noise_xx`),
    with or without the delay column the fit may have appended to ``U`` (it carries no motion noise).
    """
    c = np.asarray(c, dtype=np.float64)
    if S_xx.shape[0] != c.size:  # moments of rows without the delay column
        keep = [j for j in range(c.size) if not (j >= data.W.shape[2] and j < c.size - 1
                                                 and data.input_names[j - data.W.shape[2]] == "delay")]
        c = c[keep]
    if S_xx.shape != (c.size, c.size):
        raise ValueError(f"the motion noise moments have shape {S_xx.shape}, the rows {c.size} columns")
    return float(c @ S_xx @ c)


def variance_factor(ss, expected, n_eff, rank) -> float:
    """``sum ss / sum expected (1 - rank / n_eff)``, ``nan`` where the expectation is not positive."""
    ss, expected = np.asarray(ss, dtype=np.float64), np.asarray(expected, dtype=np.float64)
    den = float(np.sum(expected)) * max(1.0 - float(rank) / max(float(np.sum(n_eff)), 1.0), 1e-3)
    return float(np.sum(ss)) / den if den > 0 else math.nan


def report(est, residual_ss, inputs, motions, expected_in, expected_motion) -> None:
    """Put the variance factor in ``est`` (``fit``, ``extra``) and warn above the threshold.

    Args:
        est: least squares' :class:`~identification.result.Estimate` (from ``_fit_core(..., adequacy=False)``).
        residual_ss: (R,) each recording's residual sum of squares.
        inputs, motions: per recording, :func:`input_noise_sd` / :func:`motion_noise_level`'s dicts.
        expected_in, expected_motion: (R,) the expected sums of squares of each noise (``nan``: not established).
    """
    fit, extra = est.fit, est.extra
    e_in, e_mo = np.asarray(expected_in, float), np.asarray(expected_motion, float)
    n_eff = np.asarray(extra["effective_rows"], float)
    rank = est.rank
    established = bool(np.all(np.isfinite(e_in)) and np.all(np.isfinite(e_mo)) and np.sum(e_in + e_mo) > 0)
    noise = {}
    for entries in (inputs, motions):
        e = entries[0]
        item = {"sd": None if e["sd"] is None else [float(x) for x in e["sd"]], "source": e["source"]}
        if e["note"]:
            item["note"] = e["note"]
        noise[e["group"]] = item
    fit["noise"] = noise
    for i, rep in enumerate(fit["recordings"]):
        tot = e_in[i] + e_mo[i]
        rep["variance_factor"] = (variance_factor([residual_ss[i]], [tot], [n_eff[i]], rank * n_eff[i] / n_eff.sum())
                                  if np.isfinite(tot) else math.nan)
    g = fit["groups"]["torque"]
    if established:
        vf = variance_factor(residual_ss, e_in + e_mo, n_eff, rank)
        total = float(np.sum(e_in + e_mo))
        n_rows = sum(r["samples_used"] for r in fit["recordings"]) * 4
        g["variance_factor"] = vf
        fit["noise_budget"] = {"noise_rms": math.sqrt(total / max(n_rows, 1)),
                               "input": float(np.sum(e_in)) / total, "motion": float(np.sum(e_mo)) / total}
        fit["variance_factor"] = vf
        fit["variance_factor_meaning"] = ("residual variance / the variance the sensors' noise alone gives it "
                                          "(input and motion noise through the regression, "
                                          "identification.ls_adequacy)")
    else:
        vf = fit["variance_factor"]  # the design effect (or the given torque noise's), as _fit_core found it
        why = "; ".join(e["note"] for e in (*inputs, *motions) if e["note"]) or "no sensor noise"
        fit["variance_factor_meaning"] = (f"{fit['variance_factor_meaning']} (the sensors' noise level is not "
                                          f"established: {why})")
    extra["variance_factor"] = vf
    if np.isfinite(vf) and vf > uncertainty.VARIANCE_FACTOR_WARN:
        est.warnings.append(uncertainty.model_error_warning(vf, "least squares"))
