"""Least squares with the body-frame damping ``D = diag(d_x, d_y, d_beta)`` (``damping="body"``).

Data: the rigid model with the damping (mecjax.losses) in the simulator, so the recordings contain the
physics the regressor's hand-written columns must match; and data without damping, where d must come out ~0.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mecjax
from identification import least_squares as ls
from identification import regressor
from identification.report import table
from mecjax import dynamics, excitation, sensors, simulation
from mecjax.losses import Losses

jax.config.update("jax_enable_x64", True)

D = (0.5, 2.0, 0.02)  # [N s/m, N s/m, N m s/rad]: time constants of 2-4 s on the paper's robot
P = mecjax.RobotParams.paper(losses=Losses(d=D))
GEOMETRY = {k: float(getattr(P, k)) for k in ("R", "r", "s_x", "s_y", "g")}


def test_columns_are_the_simulators_damping_moments():
    """W_d d == the simulator's J_od^T D J_od phi_dot (mecjax.losses), and a hand value."""
    rng = np.random.default_rng(1)
    w = rng.normal(0, 3, (6, 4))
    cols = regressor.damping_columns(GEOMETRY, w, "body")
    for k in range(6):
        moments = mecjax.losses.loss_moments(P, jnp.asarray(w[k]))
        np.testing.assert_allclose(cols[k] @ np.asarray(D), moments, rtol=1e-12, atol=1e-15)
    # sideways at v_y: phi_dot = v_y/rho [-1, 1, 1, -1]; the d_y column is J_od[1] v_y = rho/4 [-1, 1, 1, -1] v_y
    rho, v = P.rho, 0.4
    side = regressor.damping_columns(GEOMETRY, v / rho * np.array([[-1.0, 1.0, 1.0, -1.0]]), "body")
    np.testing.assert_allclose(side[0, :, 1], rho / 4 * v * np.array([-1.0, 1.0, 1.0, -1.0]), atol=1e-15)
    np.testing.assert_allclose(side[0, :, [0, 2]], 0.0, atol=1e-15)
    assert regressor.damping_names("none") == () and regressor.damping_columns(GEOMETRY, w, "none").shape == (6, 4, 0)
    with pytest.raises(ValueError, match="damping"):
        regressor.damping_names("roller")


@pytest.mark.parametrize("model", ["rigid", "paper"])
def test_exact_data_recover_the_damping(model):
    """Exact accelerations of the simulator's forward dynamics: every parameter to 1e-6."""
    rng = np.random.default_rng(2)
    n = 400
    w = rng.normal(0, 4, (n, 4))
    if model == "rigid":
        w = np.asarray(mecjax.models.rigid.project(jnp.asarray(w.T))).T
    tau = rng.normal(0, 0.3, (n, 4))
    acc = np.asarray(jax.vmap(lambda a, b: dynamics.forward_dynamics(P, a, b, model=model))(w, tau))
    data = ls.prepare_arrays(np.arange(n) * 1e-3, tau, w, acc, model, GEOMETRY, damping="body")
    est = ls.fit_least_squares(None, model=model, data=[data], geometry=GEOMETRY, damping="body", covariance="white")
    for name, true in zip(("d_x", "d_y", "d_beta"), D):
        assert est.parameters[name].value == pytest.approx(true, rel=1e-6), name
    for name in ("m_pc", "I_pc", "I_k", "f"):
        assert est.parameters[name].value == pytest.approx(float(getattr(P, name)), rel=1e-6), name


@pytest.fixture(scope="module")
def recordings():
    exc = excitation.default_excitation(duration=6.0)
    damped = simulation.simulate_excitation(P, exc, 1e-3, model="rigid")
    plain = simulation.simulate_excitation(P.replace(losses=None), exc, 1e-3, model="rigid")
    noise = sensors.SensorNoise.realistic()
    return sensors.apply_noise(damped, noise, 0), sensors.apply_noise(plain, noise, 1)


def test_noisy_damped_log(recordings):
    """With noise: d within 3 % and covered; without the damping columns f is biased and its interval misses."""
    damped, _ = recordings
    est = ls.fit_least_squares(damped, model="rigid", damping="body")
    for name, true in zip(("d_x", "d_y", "d_beta"), D):
        pe = est.parameters[name]
        assert pe.identifiable and not pe.bound_active, name
        assert pe.value == pytest.approx(true, rel=0.03), name
        assert pe.ci95[0] <= true <= pe.ci95[1], name
    for name in ("m_pc", "I_pc", "I_k", "f"):
        assert est.parameters[name].value == pytest.approx(float(getattr(P, name)), rel=0.02), name
    assert "d_beta" in table(est) and "N s/m" in table(est)
    without = ls.fit_least_squares(damped, model="rigid")
    f = without.parameters["f"]
    assert f.value > 1.05 * float(P.f) and not f.ci95[0] <= float(P.f) <= f.ci95[1]


def test_undamped_log_gives_no_damping(recordings):
    """No damping in the data: each d is near 0 (within 3 standard errors), >= 0, and its interval covers 0."""
    _, plain = recordings
    est = ls.fit_least_squares(plain, model="rigid", damping="body")
    for name in ("d_x", "d_y", "d_beta"):
        pe = est.parameters[name]
        assert 0.0 <= pe.value <= 3 * pe.stderr, name
        assert pe.ci95[0] <= 0.0 <= pe.ci95[1], name
    assert est.parameters["m_pc"].value == pytest.approx(3.6, rel=0.01)


def test_common_viscous_friction_and_body_damping_are_one_direction():
    """Rigid model: b common to the wheels equals d = 4 b / rho^2 (1, 1, L^2); with both fitted the
    estimator says they are determined only together instead of splitting them at random."""
    rng = np.random.default_rng(4)
    n = 300
    w = np.asarray(mecjax.models.rigid.project(jnp.asarray(rng.normal(0, 4, (4, n))))).T
    rho, L = P.rho, P.L
    b = 1e-3
    Pb = mecjax.RobotParams.paper(losses=Losses(b=b))
    Pd = mecjax.RobotParams.paper(losses=Losses(d=4 * b / rho**2 * np.array([1.0, 1.0, L**2])))
    for k in range(3):  # the same torques for every no-slip motion
        np.testing.assert_allclose(dynamics.inverse_dynamics(Pb, w[k], jnp.zeros(4)),
                                   dynamics.inverse_dynamics(Pd, w[k], jnp.zeros(4)), rtol=1e-12)
    tau = rng.normal(0, 0.3, (n, 4))
    acc = np.asarray(jax.vmap(lambda a, t: dynamics.forward_dynamics(Pb, a, t))(w, tau))
    kw = dict(friction="coulomb-viscous", shared_friction=True, damping="body")
    data = ls.prepare_arrays(np.arange(n) * 1e-3, tau, w, acc, "rigid", GEOMETRY, **kw)
    est = ls.fit_least_squares(None, model="rigid", data=[data], geometry=GEOMETRY, covariance="white", **kw)
    assert any("determined only in combination" in m for m in est.warnings)
    assert not est.parameters["b"].identifiable
    assert est.parameters["m_pc"].value == pytest.approx(3.6, rel=1e-6)
