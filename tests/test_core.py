"""The public core: mecjax.core.vector_field under diffrax against mecjax.rollout,
and mecjax.core.step against rollout's steps."""

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mecjax
from mecjax import controls, core, excitation


def speed_servo(t, state, gains):
    ref = jnp.array([2.0, 1.0, 2.0, 1.0]) + 0.5 * jnp.sin(3.0 * t)
    return gains["kp"] * (ref - state.phi_dot) - gains["kb"] * state.pose[2] * jnp.array([1.0, -1.0, 1.0, -1.0])


GAINS = {"kp": jnp.asarray(0.01), "kb": jnp.asarray(0.002)}


def _diffrax(args, y0, t1):
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(core.vector_field), diffrax.Tsit5(), 0.0, t1, 1e-3, y0, args,
        stepsize_controller=diffrax.PIDController(rtol=1e-11, atol=1e-12), max_steps=100_000,
    )
    return jax.tree_util.tree_map(lambda x: x[-1], sol.ys)


@pytest.mark.parametrize("model", ["rigid", "paper"])
def test_diffrax_of_the_vector_field_matches_rollout(params, model):
    exc = excitation.default_excitation(2.0)
    tau = exc.torques(params, "rigid")
    y0 = exc.initial_state(params)
    n, dt = 8000, 2.5e-4  # RK4's error at 1e-3 s is 1e-8 rad in the paper model's wheel angles
    ref = mecjax.rollout(params, y0, tau, dt, n_steps=n, model=model, save_every=n)
    got = _diffrax(core.Args(params, tau, model=model), y0, n * dt)
    for a, b in zip(got, ref.state):
        np.testing.assert_allclose(a, b[-1], rtol=1e-9, atol=1e-9)
    assert np.abs(np.asarray(got.pose[:2] - y0.pose[:2])).max() > 0.01  # it moved


def test_diffrax_closed_loop_matches_rollout(params):
    y0 = mecjax.State.from_body(params, jnp.array([0.1, -0.2, 0.3]), jnp.array([0.3, 0.1, 0.4]))
    u = controls.Feedback(speed_servo, GAINS)
    n, dt = 1000, 1e-3
    ref = mecjax.rollout(params, y0, u, dt, n_steps=n, model="rigid", save_every=n)
    got = _diffrax((params, u), y0, n * dt)  # a tuple (params, control): the rigid model
    for a, b in zip(got, ref.state):
        np.testing.assert_allclose(a, b[-1], rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("method", ["rk4", "euler", "semi_implicit_euler"])
@pytest.mark.parametrize("kind", ["constant", "function", "stages", "step"])
def test_steps_reproduce_the_rollout(params, method, kind):
    y0 = mecjax.State.from_body(params, jnp.array([0.1, -0.2, 0.3]), jnp.array([0.3, 0.1, 0.4]))
    control = {
        "constant": jnp.array([0.02, -0.01, 0.03, 0.0]),
        "function": controls.TimeFunction(lambda t, a: a * jnp.array([1.0, 2.0, -1.0, 0.5]) * jnp.cos(4 * t),
                                          jnp.asarray(0.02)),
        "stages": controls.Feedback(speed_servo, GAINS),
        "step": controls.Feedback(speed_servo, GAINS, at="step"),
    }[kind]
    n, dt = 30, 1e-2
    rolled = control if kind != "constant" else jnp.tile(control, (n, 1))
    ref = mecjax.rollout(params, y0, rolled, dt, n_steps=None if kind == "constant" else n, model="rigid",
                         method=method)
    step = jax.jit(lambda s, t: core.step(params, s, control, t, dt, method=method))
    state = y0
    for k in range(n):
        state = step(state, k * dt)
    # one-stage methods: the same arithmetic; RK4: the rollout carries (cos, sin) of the heading
    # across steps, a step starts it from beta, a difference of RK4's local error
    tol = 1e-9 if method == "rk4" else 1e-12
    for a, b in zip(state, ref.state):
        np.testing.assert_allclose(a, b[-1], rtol=tol, atol=tol)


def test_one_robot_only(params):
    robots = mecjax.params.broadcast(params, 2)
    with pytest.raises(ValueError, match="one robot.*jax.vmap"):
        core.step(robots, mecjax.State.zeros(), jnp.zeros(4), 0.0, 1e-2)
    with pytest.raises(ValueError, match="one robot.*jax.vmap"):
        core.vector_field(0.0, mecjax.State.zeros(), (robots, jnp.zeros(4)))
    with pytest.raises(TypeError, match="step index"):
        core.vector_field(0.0, mecjax.State.zeros(), (params, controls.Samples(jnp.zeros((3, 4)))))
    with pytest.raises(ValueError, match=r"\(4,\)"):
        core.step(params, mecjax.State.zeros(), jnp.zeros(3), 0.0, 1e-2)
    # vmap gives the batch
    states = jax.vmap(lambda p: core.step(p, mecjax.State.zeros(), jnp.full(4, 0.05), 0.0, 1e-2))(
        robots.replace(m_p=jnp.array([2.0, 4.0])))
    assert states.phi_dot.shape == (2, 4) and states.phi_dot[0, 0] > states.phi_dot[1, 0] > 0
