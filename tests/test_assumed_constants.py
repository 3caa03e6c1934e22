"""The rollers' lateral gain assumed (nothing gives it): its uncertainty in both estimators' intervals.

A phi-only log cannot see the gain g_y (identification.assumed_constants). The data are a
short rollout of the rigid model with g_y = 0.99, realistic sensors, and a geometry without
lateral_gain or n_rollers. Independent checks: the added variance against finite-difference
refits of the whole fit at a given gain 1 +- h (h twenty times the estimators' own step, through
every stage of the pipeline), and the truth against the intervals.
"""

import json
import math

import jax
import pytest

import mecjax
from identification import assumed_constants, fit_least_squares, fit_output_error
from identification.report import result_dict
from mecjax import excitation, simulation
from mecjax.recording import Recording
from mecjax.sensors import SensorNoise, apply_noise

# The module's fixtures are built once: its tests run on one worker (pytest -n 2 --dist loadgroup).
pytestmark = pytest.mark.xdist_group("assumed_constants")

jax.config.update("jax_enable_x64", True)

G = 0.99
P = mecjax.RobotParams.paper(lateral_gain=G)
TRUTH = {"m_pc": float(P.m_pc), "I_pc": float(P.I_pc), "I_k": float(P.I_k), "f": float(P.f)}
NAMES = tuple(TRUTH)
H = 2e-3  # the refits' step in g_y


@pytest.fixture(scope="module")
def rec():
    sim = simulation.simulate_excitation(P, excitation.default_excitation(duration=4.0), 1e-3, model="rigid")
    geometry = {k: sim.geometry[k] for k in ("R", "r", "s_x", "s_y", "g")}  # no lateral_gain, no n_rollers
    clean = Recording(sim.t, sim.tau, phi=sim.phi, geometry=geometry, meta={"hold": "zoh"})
    return apply_noise(clean, SensorNoise.realistic(), 3)


def test_prior_mean_square_by_hand():
    c = assumed_constants.lateral_gain_prior()
    low = float(mecjax.kinematics.roller_tilt_gain(8))
    assert c.low == pytest.approx(0.97400, abs=5e-5)
    # E[(g - 1)^2] for g uniform on [low, 1]: the integral of x^2 over [low - 1, 0] over its length
    assert c.mean_square == pytest.approx((1 - low) ** 2 / 3, rel=1e-12)
    assert c.rms == pytest.approx(0.0150, abs=1e-4)


def _added_variance(est):
    rec_ = est.extra["assumed_constants"]["lateral_gain"]
    return {n: rec_["stderr_total"][n] ** 2 - rec_["stderr_statistical"][n] ** 2 for n in NAMES}


def _refit_slopes(fit, rec):
    plus = fit(rec, {"lateral_gain": 1.0 + H})
    minus = fit(rec, {"lateral_gain": 1.0 - H})
    assert "assumed_constants" not in plus.extra  # the gain given: nothing added
    return {n: (plus.parameters[n].value - minus.parameters[n].value) / (2 * H) for n in NAMES}


def _check_coverage(est):
    q_rec = est.extra["assumed_constants"]["lateral_gain"]
    missed = 0
    for n in NAMES:
        pe = est.parameters[n]
        lo, hi = pe.ci95
        assert lo <= TRUTH[n] <= hi, (n, pe)  # the widened 95 % interval covers the truth
        q = (hi - lo) / (2 * pe.stderr)
        se = q_rec["stderr_statistical"][n]
        missed += not (pe.value - q * se <= TRUTH[n] <= pe.value + q * se)
    assert missed >= 2  # the statistical-only intervals miss it (they do in 3 or 4 of 4 here)


def test_least_squares_added_variance_equals_refits(rec):
    def fit(r, geometry=None):
        return fit_least_squares(r, model="rigid", geometry=geometry)

    est = fit(rec)
    assert any(w.startswith(assumed_constants.NOTE_PREFIX) and "n_rollers" in w for w in est.warnings)
    added, ms = _added_variance(est), assumed_constants.lateral_gain_prior().mean_square
    slopes = _refit_slopes(fit, rec)
    for n in NAMES:
        assert added[n] == pytest.approx(ms * slopes[n] ** 2, rel=0.02), n
        assert est.extra["assumed_constants"]["lateral_gain"]["sensitivity"][n] == pytest.approx(slopes[n], rel=0.01)
        assert est.extra["assumed_constants"]["lateral_gain"]["variance_share"][n] > 0.5
    _check_coverage(est)
    # result.json carries it under assumed_constants (JSON-ready)
    out = json.loads(json.dumps(result_dict(est), allow_nan=False))
    assert set(out["assumed_constants"]["lateral_gain"]["variance_share"]) == set(NAMES)
    # the roller count given: the gain is known, nothing is added
    known = fit(rec.replace(geometry={**rec.geometry, "n_rollers": 12}))
    assert "assumed_constants" not in known.extra
    assert not any(w.startswith(assumed_constants.NOTE_PREFIX) for w in known.warnings)
    assert known.parameters["m_pc"].stderr < 0.2 * est.parameters["m_pc"].stderr


def test_a_measured_gain_adds_its_own_variance(rec):
    """A gain measured to sd (geometry lateral_gain + lateral_gain_sd): the added variance is sd^2 s^2, with
    the sensitivity s from refits at the measured value +- H; without the sd the gain is exact."""
    sd, geometry = 0.004, {"lateral_gain": G}

    def fit(r, geom=None):
        return fit_least_squares(r, model="rigid", geometry={**geometry, **(geom or {})})

    est = fit(rec, {"lateral_gain_sd": sd})
    rec_ = est.extra["assumed_constants"]["lateral_gain"]
    assert rec_["measured"] and rec_["value"] == G and rec_["rms_deviation"] == pytest.approx(sd)
    assert any("was measured, not known exactly" in w for w in est.warnings)
    plus, minus = fit(rec, {"lateral_gain": G + H}), fit(rec, {"lateral_gain": G - H})
    assert "assumed_constants" not in plus.extra  # an exact gain: nothing added
    for n in NAMES:
        slope = (plus.parameters[n].value - minus.parameters[n].value) / (2 * H)
        assert _added_variance(est)[n] == pytest.approx(sd ** 2 * slope ** 2, rel=0.02), n
    with pytest.raises(ValueError, match="one robot has one gain"):
        assumed_constants.assumed_lateral_gain([{"lateral_gain": G, "lateral_gain_sd": sd},
                                                {"lateral_gain": 0.98, "lateral_gain_sd": sd}], "rigid")


def test_output_error_added_variance_equals_refits(rec):
    def fit(r, geometry=None):
        r = r if geometry is None else r.replace(geometry={**r.geometry, **geometry})
        return fit_output_error(r, model="rigid")

    est = fit(rec)
    assert any(w.startswith(assumed_constants.NOTE_PREFIX) for w in est.warnings)
    added, ms = _added_variance(est), assumed_constants.lateral_gain_prior().mean_square
    slopes = _refit_slopes(fit, rec)
    for n in NAMES:
        # the implicit function theorem at the optimum against two whole refits (holds, restarts and all)
        assert math.sqrt(added[n]) == pytest.approx(math.sqrt(ms) * abs(slopes[n]), rel=0.05), n
    _check_coverage(est)
