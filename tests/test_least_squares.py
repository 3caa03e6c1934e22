"""Inverse-dynamics least squares: regressor, exact and filtered recovery, noise, batching, fixing."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mecjax
from identification import base_parameters as bp
from identification import least_squares as ls
from identification import regressor
from identification.differentiation import FilterSpec
from mecjax import excitation, sensors, simulation

P = mecjax.RobotParams.paper()


def _truth(model):
    return np.asarray(bp.base_parameters(model).base_from_physical(P))


@pytest.fixture(scope="module")
def rich():
    """6 s of the default (rich) excitation, rigid model, perfect sensors."""
    return simulation.simulate_excitation(P, excitation.default_excitation(duration=6.0), 1e-3, model="rigid")


@pytest.fixture(scope="module")
def paper_rich():
    """The paper's model driven by its own excitation torques plus a counter-spin torque along n."""
    exc = excitation.default_excitation(duration=4.0)
    tau_exc = exc.torques(P, model="paper")
    n = jnp.array([1.0, 1.0, -1.0, -1.0])

    def tau(t):
        return tau_exc(t) + 0.002 * jnp.sin(2 * jnp.pi * 0.7 * t) * n

    return simulation.simulate_recording(P, tau, 1e-3, model="paper", n_steps=4000, state0=exc.initial_state(P))


def test_regressor_matches_hand_written_columns():
    """The jacfwd regressor against the rigid/paper equations written out column by column."""
    rng = np.random.default_rng(0)
    w, wd = rng.normal(size=(6, 4)) * 5, rng.normal(size=(6, 4)) * 20
    geom = dict(R=P.R, r=P.r, s_x=P.s_x, s_y=P.s_y, g=P.g)
    Jod = np.asarray(mecjax.kinematics.J_od(P))
    n = np.array([1.0, 1.0, -1.0, -1.0])
    Pr = np.eye(4) - np.outer(n, n) / 4
    sg = np.tanh(0.5 * 10.0 * w)  # the smooth sign (4.2)
    for k in range(6):
        V, Vd = Jod @ w[k], Jod @ wd[k]
        rigid = np.column_stack([
            Jod.T @ [Vd[0], Vd[1], 0.0],
            Jod.T @ (V[2] * np.array([-V[1], V[0], 0.0])),
            Jod.T @ [0.0, 0.0, Vd[2]],
            9.81 / 4 * Pr @ np.tanh(5.0 * (Pr @ w[k])),  # the rigid model reads the speeds through V = J_od w
        ])
        paper = np.column_stack([
            Jod.T @ [Vd[0], Vd[1], 0.0],
            Jod.T @ [0.0, 0.0, Vd[2]],
            9.81 / 4 * sg[k],
            n * (n @ wd[k]) / 4,
        ])
        np.testing.assert_allclose(regressor.base_regressor("rigid", geom, w, wd)[k], rigid, atol=1e-12)
        np.testing.assert_allclose(regressor.base_regressor("paper", geom, w, wd)[k], paper, atol=1e-12)


@pytest.mark.parametrize("model", ["rigid", "paper"])
def test_exact_derivatives_recover_base_parameters_to_1e_6(rich, paper_rich, model):
    """Noise-free data, phi_dot from the simulation and phi_ddot from the model: relative error <= 1e-6."""
    rec = rich if model == "rigid" else paper_rich
    acc = np.asarray(jax.vmap(lambda w, u: mecjax.dynamics.forward_dynamics(P, w, u, model=model))(rec.phi_dot, rec.tau))
    data = ls.prepare_arrays(rec.t, rec.tau, rec.phi_dot, acc, model, rec.geometry)
    est = ls.fit_least_squares(None, data=[data], geometry=rec.geometry, model=model)
    assert est.rank == 4
    err = np.abs(est.base_values - _truth(model)) / _truth(model)
    assert np.all(err <= 1e-6), err
    for name in ("m_pc", "I_pc", "I_k", "f"):
        assert est.parameters[name].identifiable
        assert est.parameters[name].value == pytest.approx(float(getattr(P, name)), rel=1e-6)


def test_encoder_angles_through_the_filter(rich):
    """Noise-free encoder angles, differentiated through the default 5 Hz filter: relative error <= 1e-4
    (measured about 2e-6 on 30 s)."""
    est = ls.fit_least_squares(rich.replace(phi_dot=None, pose=None), model="rigid")
    assert est.fit["recordings"][0]["motion_source"] == "phi"
    err = np.abs(est.base_values - _truth("rigid")) / _truth("rigid")
    assert np.all(err <= 1e-4), err


@pytest.fixture(scope="module")
def rich30():
    return simulation.simulate_excitation(P, excitation.default_excitation(duration=30.0), 1e-3, model="rigid")


@pytest.mark.parametrize("seed", [0, 1])
def test_noisy_30s_within_2_percent_and_95_interval(rich30, seed):
    """2 % torque noise, 4096-count encoders, 1 kHz, 30 s: base parameters within 2 % and their 95 % intervals."""
    rec = sensors.apply_noise(rich30, sensors.SensorNoise.realistic(), seed)
    sd = 0.02 * float(np.sqrt(np.mean(rich30.tau**2)))
    est = ls.fit_least_squares(rec, model="rigid", noise_sd=sd)
    truth = _truth("rigid")
    assert np.all(np.abs(est.base_values - truth) / truth < 0.02)
    lo, hi = est.extra["base_ci95"].T
    assert np.all((lo <= truth) & (truth <= hi)), (est.base_values - truth) / est.base_stderr()
    # the standard errors are of the order of the Cramer-Rao bound (filtering and encoder noise cost a little)
    ratio = est.base_stderr() / est.extra["crb_base_stderr"]
    assert np.all((ratio > 0.8) & (ratio < 2.0)), ratio
    assert est.fit["noise_sd_estimate"] == pytest.approx(sd, rel=0.5)


def test_batched_recordings_and_fixed_values():
    """Straight line + turning on the spot: each alone misses parameters, together they determine
    m_e, I_e and m_pc f; with m_pc fixed the wheel inertia follows."""
    noise = sensors.SensorNoise(torque_sd_rel=0.01)
    t = np.arange(1000) * 4e-3
    a = 0.05 * np.sin(2 * np.pi * 0.5 * t) + 0.03 * np.sin(2 * np.pi * 1.3 * t)
    # equal torques: straight ahead; torques along J's rotation column: turning on the spot
    straight = simulation.simulate_recording(P, (a + 0.02)[:, None] * np.ones(4), 4e-3, noise=noise, seed=1,
                                             record=("phi",))
    turn = simulation.simulate_recording(P, (a + 0.02)[:, None] * np.array([-1.0, 1.0, -1.0, 1.0]), 4e-3,
                                         noise=noise, seed=2, record=("phi",))
    truth = _truth("rigid")
    one = ls.fit_least_squares(straight, model="rigid")
    assert one.rank == 2 and not one.parameters["I_k"].identifiable
    both = ls.fit_least_squares([straight, turn], model="rigid")
    assert both.rank == 3
    ident = both.extra["base_identifiable"]
    assert ident.tolist() == [True, False, True, True]
    np.testing.assert_allclose(both.base_values[ident], truth[ident], rtol=0.02)
    assert len(both.fit["recordings"]) == 2
    fixed = ls.fit_least_squares([straight, turn], model="rigid", fixed={"m_pc": 3.6})
    assert fixed.rank == 3 and fixed.extra["free"] == ("I_pc", "I_k", "m_pc_f")
    for name in ("I_k", "I_pc", "f"):
        assert fixed.parameters[name].identifiable, name
    assert fixed.parameters["I_k"].value == pytest.approx(float(P.I_k), rel=0.1)
    assert fixed.parameters["m_pc"].fixed and fixed.parameters["m_pc"].value == 3.6
    # per-recording weighting: same estimate class, weights from each log's residual variance
    w = ls.fit_least_squares([straight, turn], model="rigid", weighting="per_recording")
    assert w.rank == 3 and [r["weight"] for r in w.fit["recordings"]] != [1.0, 1.0]


def test_weighted_covariance_matches_textbook_without_filter(rich):
    """Without a filter the sandwich covariance reduces to sigma^2 (A^T A)^-1."""
    rng = np.random.default_rng(3)
    acc = np.asarray(jax.vmap(lambda w, u: mecjax.dynamics.forward_dynamics(P, w, u, model="rigid"))(rich.phi_dot, rich.tau))
    tau = rich.tau + 0.01 * rng.normal(size=rich.tau.shape)
    data = ls.prepare_arrays(rich.t, tau, rich.phi_dot, acc, "rigid", rich.geometry)
    est = ls.fit_least_squares(None, data=[data], geometry=rich.geometry, model="rigid")
    A = data.W.reshape(-1, 4)
    r = data.y.reshape(-1) - A @ est.base_values
    s2 = r @ r / (3 * data.y.shape[0] - 4)  # the range part has 3 degrees of freedom per sample
    np.testing.assert_allclose(est.base_cov, s2 * np.linalg.inv(A.T @ A), rtol=1e-6)
    assert math.sqrt(s2) == pytest.approx(0.01, rel=0.05)


def test_errors_name_the_problem(rich):
    other = rich.replace(geometry=dict(rich.geometry, s_x=0.2))
    with pytest.raises(ValueError, match="geometry s_x"):
        ls.fit_least_squares([rich, other], model="rigid")
    with pytest.raises(ValueError, match="weighting"):
        ls.fit_least_squares(rich, model="rigid", weighting="magic")
    with pytest.raises(ValueError, match="too short"):
        ls.fit_least_squares(rich.slice(0, 500), model="rigid")
    with pytest.raises(ValueError, match="cannot fix"):
        ls.fit_least_squares(rich, model="rigid", fixed={"mass": 3.0})
    with pytest.raises(ValueError, match="Nyquist"):
        ls.fit_least_squares(rich, model="rigid", spec=FilterSpec(cutoff_hz=800.0))


def test_validation_predicts_a_held_out_part(rich):
    """Fit the first 4 s, predict the last 2 s: tiny torque residuals, and the simulation from the recorded
    torques follows the recorded motion (noise-free data)."""
    from identification.validation import validate

    est = ls.fit_least_squares(rich.slice(0, 4000), model="rigid")
    v = validate(est, rich.slice(3000, None))
    assert v["torque"]["relative"] < 1e-3
    assert set(v["motion"]) == {"phi", "phi_dot", "pose"}
    for group, res in v["motion"].items():
        assert res["relative"] < 1e-3, group
    # a wrong mass is visible in both residuals
    bad = dataclasses_replace_base(est, 0, 1.2)
    vb = validate(bad, rich.slice(3000, None))
    assert vb["torque"]["relative"] > 10 * v["torque"]["relative"]
    assert vb["motion"]["phi"]["relative"] > 10 * v["motion"]["phi"]["relative"]


def dataclasses_replace_base(est, j, factor):
    import dataclasses

    values = np.array(est.base_values)
    values[j] *= factor
    return dataclasses.replace(est, base_values=values)
