"""Least squares with the rollers' lateral gain g_y as known geometry, and its measurement from motion.

The data come from rollouts of the rigid model with ``lateral_gain = 0.95``; the
estimator takes ``g_y`` from the recording's geometry (written by the
simulation), from the roller count, or measures it from the wheel and
platform motion (identification.kinematic_gain).
"""

import jax
import numpy as np
import pytest

import mecjax
from identification import kinematic_gain
from identification import least_squares as ls
from identification.base_parameters import check_geometry
from mecjax import excitation, kinematics, simulation

G = 0.95
P = mecjax.RobotParams.paper(lateral_gain=G)
TRUTH = {"m_pc": float(P.m_pc), "I_pc": float(P.I_pc), "I_k": float(P.I_k), "f": float(P.f)}


@pytest.fixture(scope="module")
def rec():
    return simulation.simulate_excitation(P, excitation.default_excitation(duration=6.0), 1e-3, model="rigid")


def _errors(est):
    return {k: est.parameters[k].value / v - 1.0 for k, v in TRUTH.items()}


def test_least_squares_with_the_gain_recovers_the_parameters(rec):
    assert rec.geometry["lateral_gain"] == G  # the simulation records the kinematics it used
    acc = np.asarray(jax.vmap(lambda w, u: mecjax.dynamics.forward_dynamics(P, w, u, model="rigid"))(
        rec.phi_dot, rec.tau))
    data = ls.prepare_arrays(rec.t, rec.tau, rec.phi_dot, acc, "rigid", rec.geometry)
    est = ls.fit_least_squares(None, data=[data], geometry=rec.geometry, model="rigid")
    assert max(abs(e) for e in _errors(est).values()) <= 1e-6, _errors(est)
    # The same data read with the ideal wheel's kinematics: biased by more than 1 % in some parameter.
    ideal = {k: v for k, v in rec.geometry.items() if k != "lateral_gain"}
    data = ls.prepare_arrays(rec.t, rec.tau, rec.phi_dot, acc, "rigid", ideal)
    est = ls.fit_least_squares(None, data=[data], geometry=ideal, model="rigid")
    assert max(abs(e) for e in _errors(est).values()) > 0.01, _errors(est)


def test_gain_measured_from_wheel_and_platform_motion(rec):
    est = kinematic_gain.estimate(rec)
    assert est["determined"]
    lo, hi = est["interval"]
    assert lo <= est["value"] <= hi and hi - lo < 2e-3
    assert est["value"] == pytest.approx(G, abs=1e-5)  # noise-free: only the filter's rounding of the motion
    assert est["forward_gain"] == pytest.approx(1.0, abs=1e-3)
    assert "--lateral-gain" in kinematic_gain.disagreement(est, 1.0)
    assert kinematic_gain.disagreement(est, est["value"]) is None
    assert kinematic_gain.estimate(rec.replace(pose=None, twist=None)) is None  # no platform motion


def test_gain_from_roller_count_and_the_paper_model_refuses_it(rec):
    g = {k: rec.geometry[k] for k in ("R", "r", "s_x", "s_y", "g")}
    assert check_geometry({**g, "n_rollers": 12})["lateral_gain"] == pytest.approx(
        float(kinematics.roller_tilt_gain(12)), rel=1e-15)
    assert check_geometry({**g, "n_rollers": 12, "lateral_gain": 0.97})["lateral_gain"] == 0.97
    assert check_geometry(g)["lateral_gain"] == 1.0
    with pytest.raises(ValueError, match=r"lateral gain g_y = 0\.95 .*rigid model"):
        ls.fit_least_squares(rec, model="paper")
    with pytest.raises(ValueError, match=r"geometry\['n_rollers'\].*integer >= 3"):
        rec.replace(geometry={**g, "n_rollers": 2.5})
    with pytest.raises(ValueError, match=r"geometry\['lateral_gain'\].*\[0\.5, 1\.5\]"):
        rec.replace(geometry={**g, "lateral_gain": 0.2})
    for bad in ({"lateral_gain_sd": 0.01}, {"lateral_gain": 0.99, "lateral_gain_sd": -0.01},
                {"lateral_gain": 0.99, "lateral_gain_sd": 0.0}):
        with pytest.raises(ValueError, match=r"geometry\['lateral_gain_sd'\].*\(0, 0\.5\]"):
            rec.replace(geometry={**g, **bad})


def test_identify_lateral_gain_auto_and_the_warning(tmp_path, capsys):
    import json

    from mecjax import recording, sensors
    from mecjax.cli import main

    rec = simulation.simulate_excitation(P, excitation.default_excitation(duration=5.0), 1e-3, sample_every=4,
                                         noise=sensors.SensorNoise.realistic(), seed=3, record=("phi", "pose"))
    rec = rec.replace(geometry={k: v for k, v in rec.geometry.items() if k != "lateral_gain"})  # a user who does not know
    recording.save(rec, tmp_path / "run.npz")
    res = {}
    for name, extra in (("plain", []), ("auto", ["--lateral-gain", "auto"])):
        assert main(["identify", str(tmp_path / "run.npz"), "--out", str(tmp_path / name), "--no-figures", *extra]) == 0
        res[name] = json.loads((tmp_path / name / "result.json").read_text())
    out = capsys.readouterr()
    plain, auto = res["plain"]["lateral_gain"], res["auto"]["lateral_gain"]
    assert plain["value"] == 1.0 and plain["source"] == "default (ideal wheel)"
    lo, hi = plain["estimate"]["interval"]
    assert lo <= G <= hi and plain["estimate"]["determined"]
    # warned by the estimator itself (Estimate.warnings), once: not a second time by the command
    assert sum("--lateral-gain" in w for w in res["plain"]["warnings"]) == 1
    assert auto["value"] == pytest.approx(G, abs=2e-3) and auto["source"].startswith("measured")
    assert not any("--lateral-gain" in w for w in res["auto"]["warnings"])
    # the measured gain is known to its standard error, which the intervals include; the assumed one to its prior
    measured, assumed = res["auto"]["assumed_constants"]["lateral_gain"], res["plain"]["assumed_constants"]["lateral_gain"]
    assert measured["measured"] and not assumed["measured"]
    assert measured["value"] == auto["value"] and measured["rms_deviation"] == pytest.approx(auto["estimate"]["stderr"])
    assert 0 < measured["rms_deviation"] < 0.2 * assumed["rms_deviation"]
    assert any("was measured, not known exactly" in w for w in res["auto"]["warnings"])
    assert "lateral kinematic gain g_y = 1.00000" in out.out and "--lateral-gain" in out.err
    err = {k: abs(res[k]["parameters"]["I_k"]["value"] / TRUTH["I_k"] - 1) for k in res}
    assert err["auto"] < err["plain"]
    assert main(["identify", str(tmp_path / "run.npz"), "--out", str(tmp_path / "bad"), "--lateral-gain", "2"]) == 2
    assert "--lateral-gain 2" in capsys.readouterr().err
