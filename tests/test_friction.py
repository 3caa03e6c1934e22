"""Rolling friction (3.20)-(3.23), (3.47) and the bipolar sigmoid (4.2)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mecjax
from mecjax import dynamics, friction

N_F = 3.6 * 9.81 / 4 * 0.002  # N f of the paper's robot [N m]: (3.47) times f


def test_bipolar_sigmoid_equals_4_2_as_printed():
    x = np.linspace(-3.0, 3.0, 121)
    printed = 2.0 / (1.0 + np.exp(-10.0 * x)) - 1.0
    np.testing.assert_allclose(friction.bipolar_sigmoid(jnp.asarray(x)), printed, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(friction.sign(jnp.asarray(x)), printed, rtol=1e-13, atol=1e-15)
    # The slope is a parameter.
    for slope in (0.5, 3.0, 40.0):
        expected = 2.0 / (1.0 + np.exp(-slope * x)) - 1.0
        np.testing.assert_allclose(friction.bipolar_sigmoid(jnp.asarray(x), slope), expected, atol=1e-14)
        np.testing.assert_allclose(friction.sign(jnp.asarray(x), "smooth", slope), expected, atol=1e-14)


def test_bipolar_sigmoid_no_overflow():
    out = np.asarray(friction.bipolar_sigmoid(jnp.array([-1e4, -100.0, 0.0, 100.0, 1e4])))
    np.testing.assert_array_equal(out, [-1.0, -1.0, 0.0, 1.0, 1.0])


def test_exact_sign():
    x = jnp.array([-2.0, -1e-300, 0.0, 1e-300, 5.0])
    np.testing.assert_array_equal(friction.sign(x, "exact"), [-1.0, -1.0, 0.0, 1.0, 1.0])


def test_bad_sign_name():
    with pytest.raises(ValueError, match=r"sign must be one of .*'smooth'.*'exact'.*got 'tanh'"):
        friction.sign(jnp.zeros(4), "tanh")
    with pytest.raises(ValueError, match="sign"):
        friction.rolling_friction_moment(mecjax.RobotParams.paper(), jnp.zeros(4), sign="bogus")


def test_friction_moment_hand_values(params):
    phi_dot = jnp.array([20.0, -20.0, 3.0, -0.5])
    np.testing.assert_allclose(
        friction.rolling_friction_moment(params, phi_dot, sign="exact"), N_F * np.array([1, -1, 1, -1]), rtol=1e-14
    )
    assert N_F == pytest.approx(0.017658, rel=1e-12)
    smooth = np.asarray(friction.rolling_friction_moment(params, phi_dot))
    np.testing.assert_allclose(smooth, N_F * (2 / (1 + np.exp(-10 * np.asarray(phi_dot))) - 1), rtol=1e-13)
    # f = 0: no rolling resistance.
    np.testing.assert_array_equal(
        friction.rolling_friction_moment(mecjax.RobotParams.paper(f=0.0), phi_dot, sign="exact"), np.zeros(4)
    )
    # Friction dissipates: its power is never negative.
    _, loss = dynamics.power(params, phi_dot, jnp.zeros(4))
    assert float(loss) > 0


@pytest.mark.parametrize("sign", ["smooth", "exact"])
def test_zero_speed_gives_zero_moment(params, sign):
    np.testing.assert_array_equal(friction.rolling_friction_moment(params, jnp.zeros(4), sign=sign), np.zeros(4))


@pytest.mark.parametrize("slope", [10.0, 4.0])
def test_smooth_gradient_finite_at_zero(params, slope):
    """d/d phi_dot of N f g(phi_dot) at 0 is N f slope / 2 (the derivative of (4.2) at 0)."""
    jac = jax.jacfwd(lambda w: friction.rolling_friction_moment(params, w, "smooth", slope))(jnp.zeros(4))
    np.testing.assert_allclose(jac, np.eye(4) * N_F * slope / 2, rtol=1e-13)
    jac_rev = jax.jacrev(lambda w: friction.rolling_friction_moment(params, w, "smooth", slope))(jnp.zeros(4))
    np.testing.assert_allclose(jac_rev, jac, rtol=1e-14)
    # Central difference of the printed (4.2).
    h = 1e-6
    g = lambda x: 2.0 / (1.0 + np.exp(-slope * x)) - 1.0  # noqa: E731
    assert float(jac[0, 0]) == pytest.approx(N_F * (g(h) - g(-h)) / (2 * h), rel=1e-8)
    # The dynamics stay differentiable through the friction at rest.
    grad = jax.grad(lambda w: jnp.sum(dynamics.forward_dynamics(params, w, jnp.full(4, 0.01))))(jnp.zeros(4))
    assert np.all(np.isfinite(np.asarray(grad)))


def test_exact_sign_gradient_is_zero(params):
    grad = jax.grad(lambda w: jnp.sum(friction.rolling_friction_moment(params, w, "exact")))(jnp.array([1.0, -1.0, 2.0, 0.0]))
    np.testing.assert_array_equal(grad, np.zeros(4))


def test_friction_gradient_wrt_f_and_g(params):
    """N f sgn = m_pc g f / 4 sgn: derivatives by f and g by hand at a positive speed."""

    def moment(f, g):
        return friction.rolling_friction_moment(params.replace(f=f, g=g), jnp.full(4, 30.0), "exact")[0]

    df, dg = jax.grad(moment, argnums=(0, 1))(0.002, 9.81)
    assert float(df) == pytest.approx(3.6 * 9.81 / 4, rel=1e-14)
    assert float(dg) == pytest.approx(3.6 * 0.002 / 4, rel=1e-14)
