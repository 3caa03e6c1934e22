"""Controls are pytrees passed to jit as data: compilation counts, closed loops
(convergence order against SciPy, gradients against central differences),
and the spline against SciPy's."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.flatten_util import ravel_pytree
from scipy.integrate import solve_ivp
from scipy.interpolate import CubicSpline as ScipySpline

import mecjax
from mecjax import controls, dynamics, excitation, fixed_step, kinematics
from mecjax.trajectories import StraightLine, set_torques

DT = 1e-2
N = 20


def speed_servo(t, state, gains):
    """Wheel-speed servo to a turning reference, with a heading term (uses the whole state)."""
    ref = jnp.array([2.0, 1.0, 2.0, 1.0]) + 0.5 * jnp.sin(3.0 * t)
    return gains["kp"] * (ref - state.phi_dot) - gains["kb"] * state.pose[2] * jnp.array([1.0, -1.0, 1.0, -1.0])


GAINS = {"kp": jnp.asarray(0.01), "kb": jnp.asarray(0.002)}  # loop time constant ~0.1 s


def moving_state(p):
    return mecjax.State.from_body(p, jnp.array([0.1, -0.2, 0.3]), jnp.array([0.3, 0.1, 0.4]))


def test_new_values_never_recompile(params):
    s0 = mecjax.State.zeros()
    robots = [params, params.replace(m_p=jnp.asarray(11.0)), params.replace(f=jnp.asarray(0.002))]

    # feedback: new gains, new robots, new initial states
    mecjax.rollout(params, s0, controls.Feedback(speed_servo, GAINS), DT, n_steps=N)
    before = fixed_step._rollout_feedback._cache_size()
    for i, p in enumerate(robots):
        gains = {"kp": jnp.asarray(0.01 + 0.005 * i), "kb": jnp.asarray(0.001 * i)}
        mecjax.rollout(p, moving_state(p), controls.Feedback(speed_servo, gains), DT, n_steps=N)
    assert fixed_step._rollout_feedback._cache_size() == before

    # torque samples of the same shape
    rng = np.random.default_rng(0)
    mecjax.rollout(params, s0, jnp.asarray(rng.normal(size=(N, 4))), DT)
    before = fixed_step._rollout_samples._cache_size()
    for p in robots:
        mecjax.rollout(p, s0, jnp.asarray(rng.normal(size=(N, 4))), DT)
        mecjax.rollout(p, s0, controls.Samples(jnp.asarray(rng.normal(size=(N, 4)))), DT)
    assert fixed_step._rollout_samples._cache_size() == before

    # functions of time with their own parameters: Fourier excitations, set trajectories, splines
    exc = excitation.default_excitation(1.0)
    line = StraightLine()
    mecjax.rollout(params, s0, exc.torques(params, "rigid"), DT, n_steps=N)
    mecjax.rollout(params, s0, set_torques(params, line.pose), DT, n_steps=N)
    mecjax.rollout(params, s0, controls.CubicSpline(rng.normal(size=(5, 4)), 0.05), DT, n_steps=N)
    before = fixed_step._rollout_function._cache_size()
    for p in robots:
        other = excitation.FourierExcitation(a=1.1 * exc.a, b=0.9 * exc.b, offset=exc.offset, pose0=exc.pose0,
                                             period=exc.period, duration=exc.duration, boundary=exc.boundary)
        mecjax.rollout(p, s0, other.torques(p, "rigid"), DT, n_steps=N)
        mecjax.rollout(p, s0, set_torques(p, StraightLine().pose), DT, n_steps=N)
        mecjax.rollout(p, s0, controls.CubicSpline(rng.normal(size=(5, 4)), 0.05), DT, n_steps=N)
    assert fixed_step._rollout_function._cache_size() == before


def test_a_new_policy_class_compiles_once(params):
    class Brake(controls.AbstractFeedback):
        c: jax.Array

        def __call__(self, t, state):
            return -self.c * state.phi_dot

    s0 = moving_state(params)
    before = fixed_step._rollout_feedback._cache_size()
    finals = [mecjax.rollout(params, s0, Brake(jnp.asarray(c)), DT, n_steps=N).phi_dot[-1] for c in (0.005, 0.01, 0.02)]
    assert fixed_step._rollout_feedback._cache_size() == before + 1
    # stronger braking, slower wheels: the gain reached the compiled loop as data
    assert np.all(np.abs(finals[0]) > np.abs(finals[1])) and np.all(np.abs(finals[1]) > np.abs(finals[2]))


def _scipy_closed_loop(p, s0, policy, t1, model):
    """The closed loop integrated by SciPy (DOP853) from the public dynamics and kinematics."""

    def rhs(t, y):
        pose, phi_dot = jnp.asarray(y[:3]), jnp.asarray(y[7:])
        state = mecjax.State(pose, jnp.asarray(y[3:7]), phi_dot)
        tau = policy(t, state)
        v_body = kinematics.forward(p, phi_dot)
        acc = dynamics.forward_dynamics(p, phi_dot, tau, model=model)
        return jnp.concatenate([kinematics.body_to_world(pose[2], v_body), phi_dot, acc])

    rhs = jax.jit(rhs)
    y0 = np.concatenate([np.asarray(x) for x in s0])
    return solve_ivp(lambda t, y: np.asarray(rhs(t, y)), (0.0, t1), y0, method="DOP853", rtol=1e-12,
                     atol=1e-12).y[:, -1]


@pytest.mark.parametrize("at, method, order", [("stages", "rk4", 4), ("step", "rk4", 1), ("stages", "euler", 1)])
def test_closed_loop_convergence_order(params, at, method, order):
    t1 = 0.8
    s0 = moving_state(params)
    policy = controls.Feedback(speed_servo, GAINS, at=at)
    ref = _scipy_closed_loop(params, s0, policy, t1, "rigid")
    errors = []
    for n in (40, 80, 160):
        tr = mecjax.rollout(params, s0, policy, t1 / n, n_steps=n, model="rigid", method=method, save_every=n)
        final = np.concatenate([np.asarray(tr.pose[-1]), np.asarray(tr.phi[-1]), np.asarray(tr.phi_dot[-1])])
        errors.append(np.abs(final - ref).max())
    rates = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(np.abs(rates - order) < 0.3), (errors, rates)


def test_closed_loop_gradients_match_central_differences(params):
    s0 = moving_state(params)

    def loss(gains, m_p, pose0):
        p = params.replace(m_p=m_p)
        state = s0._replace(pose=pose0)
        tr = mecjax.rollout(p, state, controls.Feedback(speed_servo, gains), DT, n_steps=50, model="rigid")
        return jnp.sum(tr.pose[-1] ** 2) + 1e-2 * jnp.sum((tr.phi_dot[-1] - 2.0) ** 2)

    args = (GAINS, jnp.asarray(params.m_p, float), s0.pose)
    grads = jax.grad(loss, argnums=(0, 1, 2))(*args)
    flat, unravel = ravel_pytree(args)
    g_flat, _ = ravel_pytree(grads)
    h = 1e-6
    for i in range(flat.size):
        e = jnp.zeros_like(flat).at[i].set(h * max(1.0, abs(float(flat[i]))))
        fd = (loss(*unravel(flat + e)) - loss(*unravel(flat - e))) / (2 * e[i])
        np.testing.assert_allclose(g_flat[i], fd, rtol=1e-6, atol=1e-9)
    assert np.abs(np.asarray(grads[0]["kp"])) > 1e-4  # the gain matters


def test_batched_feedback_is_each_robot_alone(params):
    masses = jnp.array([8.0, 10.0, 12.0])
    robots = mecjax.params.broadcast(params, 3).replace(m_p=masses)
    s0 = moving_state(params)
    u = controls.Feedback(speed_servo, GAINS)
    batched = mecjax.rollout(robots, s0, u, DT, n_steps=N, batch_tile=2)
    for i, m in enumerate(masses):
        alone = mecjax.rollout(params.replace(m_p=m), s0, u, DT, n_steps=N)
        np.testing.assert_allclose(batched.pose[i], alone.pose, rtol=1e-12, atol=1e-14)


def test_step_held_feedback_holds_the_step_start_value(params):
    # A policy of time only, held per step, is a zero-order hold of its samples.
    fn = lambda t, state, a: a * jnp.cos(5.0 * t) * jnp.ones(4)  # noqa: E731
    held = mecjax.rollout(params, mecjax.State.zeros(), controls.Feedback(fn, jnp.asarray(0.1), at="step"), DT,
                          n_steps=N)
    samples = 0.1 * jnp.cos(5.0 * DT * jnp.arange(N))[:, None] * jnp.ones(4)
    zoh = mecjax.rollout(params, mecjax.State.zeros(), samples, DT, hold="zoh")
    np.testing.assert_allclose(held.phi_dot, zoh.phi_dot, rtol=1e-12, atol=1e-14)


def test_feedback_needs_its_wrapper_and_one_robot_output(params):
    with pytest.raises(TypeError, match="controls.Feedback"):
        mecjax.rollout(params, mecjax.State.zeros(), lambda t, state: jnp.zeros(4), DT, n_steps=N)
    with pytest.raises(ValueError, match=r"shape \(4,\)"):
        mecjax.rollout(params, mecjax.State.zeros(), controls.Feedback(lambda t, s, p: jnp.zeros(3)), DT, n_steps=N)
    with pytest.raises(ValueError, match="at must be one of"):
        controls.Feedback(speed_servo, GAINS, at="stage")
    with pytest.raises(ValueError, match="n_steps"):
        mecjax.rollout(params, mecjax.State.zeros(), controls.Feedback(speed_servo, GAINS), DT)


def test_cubic_spline_matches_scipy():
    rng = np.random.default_rng(1)
    knots = rng.normal(size=(7, 4))
    h, t0 = 0.25, 0.5
    spline = controls.CubicSpline(knots, h, t0)
    ref = ScipySpline(t0 + h * np.arange(7), knots, bc_type="natural")
    t = np.linspace(t0, t0 + 6 * h, 53)
    np.testing.assert_allclose(jax.vmap(spline)(jnp.asarray(t)), ref(t), rtol=1e-12, atol=1e-12)
    # held at the end knots outside
    np.testing.assert_allclose(spline(t0 - 1.0), knots[0], rtol=1e-12)
    np.testing.assert_allclose(spline(t0 + 9.0), knots[-1], rtol=1e-12)
    # differentiable with respect to the knots: d tau(t) / d knots is the spline's basis
    g = jax.grad(lambda k: controls.CubicSpline(k, h, t0)(0.9)[2])(jnp.asarray(knots))
    basis = ScipySpline(t0 + h * np.arange(7), np.eye(7), bc_type="natural")(0.9)
    np.testing.assert_allclose(g[:, 2], basis, rtol=1e-10, atol=1e-12)


def test_controls_are_pytrees_with_data_leaves():
    u = controls.Feedback(speed_servo, GAINS, at="step")
    leaves = jax.tree_util.tree_leaves(u)
    assert len(leaves) == 2  # the two gains; the function and `at` are static
    doubled = jax.tree_util.tree_map(lambda x: 2 * x, u)
    assert doubled.at == "step" and float(doubled.params["kp"]) == pytest.approx(2 * float(GAINS["kp"]))
    assert isinstance(u, eqx.Module)
