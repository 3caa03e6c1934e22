"""Actuators against hand values: the DC motor's torque formula, its no-load speed (back-EMF
balancing the supply), braking against coasting, and gradients with respect to its constants."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mecjax
from mecjax import actuators

MOTOR = dict(G=19.2, k_t=0.0111, k_e=0.0111, R_a=2.3, V=12.0)


def test_hand_values():
    w = jnp.array([0.0, 10.0, -5.0, 30.0])
    u = jnp.array([0.5, 0.5, -0.2, 0.0])
    tau = actuators.DCMotor(**MOTOR).torque(u, w)
    G, kt, ke, R, V = 19.2, 0.0111, 0.0111, 2.3, 12.0
    hand = [G * kt * 6.0 / R, G * kt * (6.0 - G * ke * 10.0) / R, G * kt * (-2.4 + G * ke * 5.0) / R,
            -G * kt * G * ke * 30.0 / R]  # u V - G k_e phi_dot over R_a, times G k_t
    np.testing.assert_allclose(tau, hand, rtol=1e-12)
    coast = actuators.DCMotor(**MOTOR, zero_power="coast").torque(u, w)
    np.testing.assert_allclose(coast[:3], tau[:3], rtol=1e-12)
    assert float(coast[3]) == 0.0
    np.testing.assert_allclose(actuators.Current(G=19.2, k_t=0.0111, efficiency=0.8).torque(jnp.full(4, 2.0), w),
                               19.2 * 0.0111 * 0.8 * 2.0, rtol=1e-12)
    with pytest.raises(ValueError, match="zero_power"):
        actuators.DCMotor(**MOTOR, zero_power="float")


def test_no_load_speed_and_braking(params):
    # Without friction, a constant duty drives the wheels to u V / (G k_e), where the torque vanishes.
    p = params.replace(f=0.0)
    u = actuators.drive(actuators.DCMotor(**MOTOR), lambda t: jnp.full(4, 0.25))
    tr = mecjax.rollout(p, mecjax.State.zeros(), u, 2e-3, n_steps=2000, model="rigid", save_every=2000)
    np.testing.assert_allclose(tr.phi_dot[-1], 0.25 * 12.0 / (19.2 * 0.0111), rtol=1e-6)
    # From that speed at zero duty: braking slows the wheels, coasting (no friction) keeps the speed.
    s0 = mecjax.State(tr.pose[-1], tr.phi[-1], tr.phi_dot[-1])
    zero = lambda t: jnp.zeros(4)  # noqa: E731
    brake = mecjax.rollout(p, s0, actuators.drive(actuators.DCMotor(**MOTOR), zero), 1e-3, n_steps=200, model="rigid")
    coast = mecjax.rollout(p, s0, actuators.drive(actuators.DCMotor(**MOTOR, zero_power="coast"), zero), 1e-3,
                           n_steps=200, model="rigid")
    assert np.all(brake.phi_dot[-1] < 0.5 * s0.phi_dot)
    np.testing.assert_allclose(coast.phi_dot[-1], s0.phi_dot, rtol=1e-10)


def test_gradient_with_respect_to_motor_constants(params):
    def final_speed(k_e):
        motor = actuators.DCMotor(G=19.2, k_t=0.0111, k_e=k_e, R_a=2.3, V=12.0)
        u = actuators.drive(motor, lambda t: jnp.full(4, 0.25))
        return mecjax.rollout(params, mecjax.State.zeros(), u, 1e-2, n_steps=50, model="rigid").phi_dot[-1, 0]

    k = jnp.asarray(0.0111)
    g = jax.grad(final_speed)(k)
    fd = (final_speed(k + 1e-7) - final_speed(k - 1e-7)) / 2e-7
    np.testing.assert_allclose(g, fd, rtol=1e-6)
    assert g < 0  # more back-EMF, slower wheels
