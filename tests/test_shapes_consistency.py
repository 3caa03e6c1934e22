"""One-robot functions with batched parameters give what jax.vmap gives, and the rigid model's
forward and inverse dynamics agree for every state, wheel speeds off range(J) included."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mecjax
import mecjax.core
from mecjax import dynamics, kinematics

N_VEC = np.array([1.0, 1.0, -1.0, -1.0])


def robots(params, b=3):
    return mecjax.params.broadcast(params, b).replace(s_x=jnp.linspace(0.08, 0.12, b), r=jnp.linspace(0.01, 0.02, b))


def test_kinematics_with_batched_parameters_is_vmap(params):
    ps = robots(params)
    v = jnp.array([0.3, -0.1, 0.5])
    got = kinematics.inverse(ps, v)
    assert got.shape == (3, 4)
    np.testing.assert_allclose(got, jax.vmap(kinematics.inverse, in_axes=(0, None))(ps, v), rtol=1e-14)
    vs = jnp.arange(9.0).reshape(3, 3) / 10
    np.testing.assert_allclose(kinematics.inverse(ps, vs), jax.vmap(kinematics.inverse)(ps, vs), rtol=1e-14)
    w = kinematics.inverse(ps, vs)
    np.testing.assert_allclose(kinematics.forward(ps, w), vs, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(kinematics.forward(ps, w), jax.vmap(kinematics.forward)(ps, w), rtol=1e-14)


def test_state_from_body_with_batched_parameters_is_vmap(params):
    ps = robots(params)
    pose, v = jnp.array([0.1, 0.2, 0.3]), jnp.array([0.3, -0.1, 0.5])
    s = mecjax.State.from_body(ps, pose, v)
    assert (s.pose.shape, s.phi.shape, s.phi_dot.shape) == ((3, 3), (3, 4), (3, 4))
    ref = jax.vmap(mecjax.State.from_body, in_axes=(0, None, None))(ps, pose, v)
    for a, b in zip(s, ref):
        np.testing.assert_allclose(a, b, rtol=1e-14)
    w = mecjax.State.from_world(ps, jnp.tile(pose, (3, 1)), jnp.tile(v, (3, 1)))
    ref = jax.vmap(mecjax.State.from_world)(ps, jnp.tile(pose, (3, 1)), jnp.tile(v, (3, 1)))
    for a, b in zip(w, ref):
        np.testing.assert_allclose(a, b, rtol=1e-14)
    # the batched state runs as a batch
    assert mecjax.rollout(ps, s, jnp.zeros((5, 4)), 1e-2).pose.shape == (3, 6, 3)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_rigid_inverse_inverts_forward_off_range(params, seed):
    rng = np.random.default_rng(seed)
    phi_dot = jnp.asarray(rng.normal(size=4) * 3.0 + 2.0 * N_VEC)  # far off range(J)
    tau = jnp.asarray(rng.normal(size=4) * 0.1)
    acc = dynamics.forward_dynamics(params, phi_dot, tau, model="rigid")
    back = dynamics.inverse_dynamics(params, phi_dot, acc, model="rigid")
    # torques along n move nothing: the inverse returns tau without its n-component
    np.testing.assert_allclose(back, tau - N_VEC * (N_VEC @ np.asarray(tau)) / 4, rtol=1e-10, atol=1e-12)
    # and forward of the inverse gives the accelerations projected onto range(J) (J pinv(J), by NumPy)
    J = np.asarray(kinematics.J(params))
    phi_ddot = jnp.asarray(rng.normal(size=4))
    tau2 = dynamics.inverse_dynamics(params, phi_dot, phi_ddot, model="rigid")
    np.testing.assert_allclose(dynamics.forward_dynamics(params, phi_dot, tau2, model="rigid"),
                               J @ np.linalg.pinv(J) @ np.asarray(phi_ddot), rtol=1e-10, atol=1e-12)


def test_rigid_rollout_reads_the_state_through_v(params):
    # A state off range(J) moves like its projection (the same V): the same pose trajectory; its
    # component along n stays in phi_dot and turns the wheels at that constant rate.
    s = mecjax.State.from_body(params, jnp.array([0.1, -0.2, 0.3]), jnp.array([0.3, 0.1, 0.4]))
    off = s._replace(phi_dot=s.phi_dot + 1.5 * N_VEC)
    tau = jnp.full((30, 4), 0.02)
    a = mecjax.rollout(params, s, tau, 1e-2, model="rigid")
    b = mecjax.rollout(params, off, tau, 1e-2, model="rigid")
    np.testing.assert_allclose(b.pose, a.pose, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(b.phi_dot - a.phi_dot, np.broadcast_to(1.5 * N_VEC, a.phi_dot.shape), atol=1e-12)
    np.testing.assert_allclose(b.phi - a.phi, np.asarray(a.t)[:, None] * 1.5 * N_VEC, atol=1e-12)
    # forward dynamics agrees with the rollout's first step (an RK4 step of the same accelerations)
    step = mecjax.core.step(params, off, tau[0], 0.0, 1e-2)
    np.testing.assert_allclose(step.pose, b.pose[1], rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(step.phi_dot, b.phi_dot[1], rtol=1e-12, atol=1e-13)
