"""Least squares' variance factor against the sensors' noise (identification.ls_adequacy) and the
lateral-gain warning of the estimators themselves (identification.kinematic_gain.fit_warning).

Independent references: the noise the test itself adds (its sd and its whiteness), the filter's
variance gain ``sum g^2`` (identification.differentiation.noise_gain) with the rigid target's
projection of rank 3, and the unmodelled effects of experiments/mismatch_dynamics.py.
"""

import functools
import re

import numpy as np
import pytest

import mecjax
from experiment_loader import load_experiment
from identification import fit_least_squares
from identification.differentiation import FilterSpec, noise_gain

P = mecjax.RobotParams.paper()
RATE = 1000.0
MODEL_ERROR = "does not explain the data to the noise level"


@functools.lru_cache(maxsize=1)
def _ms():
    return load_experiment("mismatch_study")


@functools.lru_cache(maxsize=4)
def _family(name, seed=0, duration=5.0):
    return _ms().synthetic_recording(name, duration, seed)


@functools.lru_cache(maxsize=1)
def _clean(duration=5.0):
    """The rigid model's 5 s multisine log of the study (1 kHz, wheel angles), without sensor noise."""
    return _ms().synthetic_recording("none", duration, 0, noise_free=True)[0]


def _white(rec, seed, torque_sd, phi_sd):
    """``rec`` with white Gaussian noise on the torques and wheel angles, and its levels in the sidecar."""
    rng = np.random.default_rng(seed)
    meta = {"hold": "zoh", "noise": {"torque_sd_total": torque_sd, "phi_sd": phi_sd}}
    return rec.replace(tau=rec.tau + rng.normal(0.0, torque_sd, rec.tau.shape),
                       phi=rec.phi + rng.normal(0.0, phi_sd, rec.phi.shape), meta=meta)


def _model_error_warnings(est):
    return [w for w in est.warnings if MODEL_ERROR in w]


def test_model_made_data_does_not_warn_and_unmodelled_effects_do():
    """The rigid model's own data with the study's sensors (torque noise 2 % of the RMS torque,
    4096-count encoders): variance factor about 1, no warning; the same excitation, sensors and seed
    with a 1 cm centre-of-mass offset (the rigid model has none; the lateral gain: in the gain's test):
    far above the threshold, the warning says the intervals describe the best fit, not the truth, and
    the residuals are correlated in time (lag-1 autocorrelation high, unlike the noise's)."""
    est = fit_least_squares(_family("none")[0], model="rigid")
    vf = est.fit["variance_factor"]
    assert 0.6 < vf < 1.4, vf  # measured 0.9 (the encoders' rounding errors are less than white noise in band)
    assert not _model_error_warnings(est)
    assert est.fit["noise"]["tau"]["source"] == "sidecar" and est.fit["noise"]["phi"]["source"] == "sidecar"
    assert est.fit["groups"]["torque"]["variance_factor"] == vf == est.extra["variance_factor"]
    assert abs(est.fit["groups"]["torque"]["lag1_autocorrelation"]) < 0.3
    bad = fit_least_squares(_family("com_offset")[0], model="rigid")
    assert bad.fit["variance_factor"] > 100  # measured 820
    (w,) = _model_error_warnings(bad)
    assert "least squares" in w and "not the truth" in w
    assert bad.fit["groups"]["torque"]["lag1_autocorrelation"] > 0.5
    assert bad.fit["recordings"][0]["variance_factor"] == pytest.approx(bad.fit["variance_factor"], rel=1e-12)


def test_variance_factor_of_white_sensor_noise_is_one():
    """Data the model explains, with white Gaussian torque noise (sd 2 % of the RMS torque) and wheel-angle
    noise (5e-4 rad): four 5 s logs fitted together, about 450 independent filtered residuals, so the
    factor scatters by sqrt(2 / 450) = 0.067 about 1; within 3 of those with the known levels and with the
    model-free ones. The torque noise's share of the residual is checked against the filter's variance
    gain: sd^2 * 3 * sum g^2 per sample (the rigid target P tau keeps 3 of 4 dimensions)."""
    clean = _clean()
    sd = 0.02 * float(np.sqrt(np.mean(clean.tau**2)))
    recs = [_white(clean, seed, sd, 5e-4) for seed in (11, 12, 13, 14)]
    est = fit_least_squares(recs, model="rigid")
    assert est.fit["noise"]["tau"]["source"] == "sidecar" and est.fit["noise"]["phi"]["source"] == "sidecar"
    assert est.fit["variance_factor"] == pytest.approx(1.0, abs=0.2)
    assert not _model_error_warnings(est)
    # the residual's coefficients reproduce the fit's residual
    fitted = est.extra["fitted"][0]
    assert np.sqrt(np.mean((fitted["measured"] - fitted["predicted"]) ** 2)) == pytest.approx(
        est.fit["recordings"][0]["residual_rms"], rel=1e-9)
    # the input noise's expected variance against the filter's gain (independent of the perturbation)
    budget = est.fit["noise_budget"]
    expected_in = sd**2 * 3.0 / 4.0 * noise_gain(FilterSpec(), RATE)  # per row and wheel
    assert budget["noise_rms"] ** 2 * budget["input"] == pytest.approx(expected_in, rel=0.1)
    assert 0.2 < budget["motion"] < 0.8
    # the model-free levels (no sidecar): the same factor within the levels' own error
    bare = [r.replace(meta={"hold": "zoh"}) for r in recs]
    est_data = fit_least_squares(bare, model="rigid")
    assert est_data.fit["noise"]["tau"]["source"] == "data" and est_data.fit["noise"]["phi"]["source"] == "data"
    assert est_data.fit["variance_factor"] == pytest.approx(1.0, abs=0.2)
    assert est_data.fit["variance_factor"] == pytest.approx(est.fit["variance_factor"], rel=0.1)


def test_noise_free_data_fall_back_to_the_design_effect():
    """Without sensor noise there is no level to compare with: the factor is the design effect, as before,
    and the reason is reported."""
    est = fit_least_squares(_clean(), model="rigid")
    assert est.fit["variance_factor"] == est.fit["design_effect"]
    assert "not established" in est.fit["variance_factor_meaning"]
    assert "no sensor noise" in est.fit["variance_factor_meaning"]
    assert est.fit["noise"]["tau"]["sd"] == [0.0] * 4 and est.fit["noise"]["phi"]["sd"] == [0.0] * 4


def test_lateral_gain_warning_from_fit_least_squares():
    """A log made with a lateral gain of 0.99 and a pose: least squares assuming the ideal wheel (1) says
    once that the wheel and platform motion show 0.99, and that its model does not explain the torques
    to the noise level (variance factor measured 15); assuming 0.99 it says neither."""
    rec = _family("lateral_gain")[0]
    assert rec.pose is not None and "lateral_gain" not in rec.geometry
    est = fit_least_squares(rec, model="rigid")
    assert est.fit["variance_factor"] > 6 and len(_model_error_warnings(est)) == 1
    gain = [w for w in est.warnings if "lateral kinematic gain" in w]
    assert len(gain) == 1 and "assumes 1.00000" in gain[0]
    shown = float(re.search(r"g_y = ([0-9.]+)", gain[0]).group(1))
    assert shown == pytest.approx(0.99, abs=1e-4)
    right = fit_least_squares(rec, model="rigid", geometry={"lateral_gain": 0.99})
    assert not [w for w in right.warnings if "lateral kinematic gain" in w]
    # with the gain right, the rigid model explains these data: no model-error warning either
    assert not _model_error_warnings(right) and right.fit["variance_factor"] < 2
