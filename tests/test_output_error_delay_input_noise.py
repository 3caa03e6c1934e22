"""Output error's delay interval counts the recorded input's noise (issue 13, 1 kHz current logs).

A current log drives output error's simulation, so its noise is process noise: it hardly shows in the
residuals' variance factor, but the delay, read from the input's changes, feels it. The delay's model-based
variance adds ``sum_s var_u ((dr/dd)^T dr/du_s)^2 / C''^2``. The reference for that sum is a Monte Carlo
independent of its VJP: the recorded current perturbed by white noise, re-gridded and simulated again, the
spread of the residuals' projection on ``dr/dd``.
"""

from __future__ import annotations

import warnings

import jax
import numpy as np
import pytest

from identification.output_error import delay_profile, fit, inputs, jacobian, normal_equations
from identification.output_error import fit_output_error
from test_output_error_actuators import DELAY, P, _duties, _recording, _times, reference

jax.config.update("jax_enable_x64", True)

CURRENT_SD = 0.05  # [A]
START = {"m_pc": float(P.m_pc), "I_pc": float(P.I_pc), "I_k": float(P.I_k), "f": float(P.f), "delay": 0.012}


def test_delay_variance_adds_the_input_noise_share():
    """Hand values: sigma^2 / C'' + input / C''^2, the cluster-robust one where it is larger."""
    var, kind = delay_profile.delay_variance(4.0, 2.0, None, 8.0)
    assert var == pytest.approx(2.0 / 4.0 + 8.0 / 16.0) and "input's noise" in kind
    var, kind = delay_profile.delay_variance(4.0, 2.0, None, None)
    assert var == pytest.approx(0.5) and "input" not in kind
    g = np.full(12, 3.0)  # 12 segments: cluster-robust 12 * 9 / 16 = 6.75 > 1
    assert delay_profile.delay_variance(4.0, 2.0, g, 8.0)[0] == pytest.approx(6.75)


def test_profile_slope_is_the_parabola_slope():
    """The slope at the minimum of a quantity known at three points: exact for a quadratic."""
    d, pts = 0.02, (0.0195, 0.02, 0.0205)
    prof = delay_profile.DelayProfile(d, 0.0, 1.0, np.zeros(1), None, None, [], [], (0, 1), False,
                                      tuple((p, None) for p in pts))
    q = [np.array([3.0 + 5.0 * (p - d) + 7.0 * (p - d) ** 2, -2.0 * (p - d)]) for p in pts]
    np.testing.assert_allclose(delay_profile.profile_slope(prof, q), [5.0, -2.0], rtol=1e-9)


@pytest.fixture(scope="module")
def current_fit():
    """A 3 s, 40 Hz current log with its current noise given in the sidecar, the delay estimated; what the
    fit passed to the input-noise sum (captured) and the grids it re-grids with."""
    t = _times(n=121)
    u = 8.0 * _duties(t, stops=True)
    rec = _recording(t, u, reference(t, u, "current"), "current")
    rec = rec.replace(meta={"hold": "zoh", "noise": {"current_sd": CURRENT_SD}})
    seen, grids = {}, {}
    original, original_regrid = normal_equations._input_score_variance, inputs.regrid

    def capture(*args):
        seen["args"], seen["value"] = args, original(*args)
        return seen["value"]

    def capture_regrid(recs_in, recs, g, d):
        grids["value"] = g
        return original_regrid(recs_in, recs, g, d)

    normal_equations._input_score_variance, inputs.regrid = capture, capture_regrid
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            est = fit_output_error(rec, segments=2, weights={"pose": (1e-4, 1e-4, 1e-4)}, delay="auto", init=START)
    finally:
        normal_equations._input_score_variance, inputs.regrid = original, original_regrid
    return rec, est, seen, grids["value"]


def test_input_noise_sum_matches_a_monte_carlo_of_the_perturbed_current(current_fit):
    rec, est, seen, grids = current_fit
    z, S_list, recs, opts, coords, cot = seen["args"]
    r, S, c = recs[0], S_list[0], np.asarray(cot[0])
    d = est.extra["delay"]["value"]

    def projection(current):
        rp = inputs.regrid([rec.replace(current=current)], recs, grids, d)[0]
        res = jacobian._residuals(z, coords.lin, S, rp.tau, r.y, r.w, r.geometry, r.dt, opts.slope,
                                  **opts.static(), actuator=r.actuator)[0]
        return float(np.sum(c * np.asarray(res)))

    base = projection(rec.current)
    s = 1e-3  # [A]: small, so the residuals are linear in it
    rng = np.random.default_rng(0)
    draws = [projection(rec.current + rng.normal(0.0, s, rec.current.shape)) - base for _ in range(400)]
    mc = np.mean(np.square(draws)) / s**2  # the sum per unit input variance (relative sd sqrt(2/400) = 7 %)
    assert seen["value"] / CURRENT_SD**2 == pytest.approx(mc, rel=0.25)


def test_the_delay_interval_includes_the_input_noise(current_fit):
    """Two segments (model-based): var = sigma^2 / C'' + input / C''^2, reported and widening the interval."""
    _, est, seen, _ = current_fit
    d = est.extra["delay"]
    curvature = d["profile"]["curvature"]
    share = seen["value"] / curvature**2
    assert share > 0 and est.extra["delay_input_score_variance"] == pytest.approx(seen["value"])
    assert est.extra["delay_variance"] == pytest.approx(est.extra["variance_factor"] / curvature + share, rel=1e-9)
    assert "input's noise" in d["method"]
    assert d["ci95"][0] <= DELAY <= d["ci95"][1]
