"""mecjax.adaptive.solve: Dormand-Prince 5(4) with error control, to a final time.

Checked against a closed form (a coasting spin on the rigid model, whose centre runs on a
known circle), against fixed-step RK4 at a fine step with friction and torques, for its
controller's behaviour (the tolerance buys accuracy, the end time is hit exactly, running
out of steps is reported), under jax.vmap, in forward mode and in float32."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mecjax
from mecjax import adaptive


def _spin():
    """A coasting spin at 3 rad/s, no friction, rigid model: the world velocity keeps its
    magnitude and turns at w = (1 - m_pc/m_e) beta_dot, so the centre runs on a circle."""
    p = mecjax.RobotParams.paper(f=0.0)
    s = mecjax.State.from_body(p, jnp.array([0.0, 0.0, 0.4]), jnp.array([0.2, -0.1, 3.0]))
    m_e = float(p.m_pc + 4 * p.I_k / p.rho**2)
    w = 3.0 * (1 - float(p.m_pc) / m_e)
    radius = np.hypot(0.2, -0.1) / w
    heading0 = 0.4 + np.arctan2(-0.1, 0.2)
    centre = np.asarray(s.pose[:2]) + radius * np.array([-np.sin(heading0), np.cos(heading0)])

    def position(t):
        angle = heading0 + w * t
        return centre + radius * np.array([np.sin(angle), -np.cos(angle)])

    return p, s, position


def _zero_torque(t):
    return jnp.zeros(4)


def _torque(t):
    return 0.03 * jnp.array([jnp.sin(2 * t), jnp.cos(3 * t), -jnp.sin(2 * t), 0.5 * jnp.cos(t)])


def test_coasting_spin_matches_the_closed_form_and_tightens_with_rtol():
    p, s, position = _spin()
    errors, steps = [], []
    for rtol in (1e-5, 1e-8, 1e-11):
        sol = adaptive.solve(p, s, _zero_torque, 5.0, model="rigid", rtol=rtol, atol=rtol * 1e-2)
        assert bool(sol.success) and float(sol.t) == 5.0
        np.testing.assert_allclose(float(sol.state.pose[2]), 0.4 + 3.0 * 5.0, rtol=1e-12)
        errors.append(np.abs(np.asarray(sol.state.pose[:2]) - position(5.0)).max())
        steps.append(int(sol.n_steps))
    assert errors[2] < 1e-9, errors
    assert errors[0] > 10 * errors[1] > 100 * errors[2], errors  # accuracy follows the tolerance
    assert steps[0] < steps[1] < steps[2], steps


@pytest.mark.parametrize("model", ["paper", "rigid"])
def test_agrees_with_fine_fixed_step_rk4_under_friction_and_torques(model):
    """2 s of a turning robot with friction: RK4 at 0.1 ms (error ~1e-10 here) as the reference."""
    p = mecjax.RobotParams.paper()
    s = mecjax.State.from_body(p, jnp.array([0.1, -0.2, 0.3]), jnp.array([0.3, 0.1, 0.4]))
    ref = mecjax.rollout(p, s, _torque, 1e-4, n_steps=20000, model=model, save_every=20000)
    ref_state = np.concatenate([np.asarray(ref.pose[-1]), np.asarray(ref.phi[-1]), np.asarray(ref.phi_dot[-1])])
    sol = adaptive.solve(p, s, _torque, 2.0, model=model, rtol=1e-10, atol=1e-12)
    got = np.concatenate([np.asarray(sol.state.pose), np.asarray(sol.state.phi), np.asarray(sol.state.phi_dot)])
    assert bool(sol.success)
    np.testing.assert_allclose(got, ref_state, rtol=0, atol=1e-7)
    loose = adaptive.solve(p, s, _torque, 2.0, model=model, rtol=1e-4, atol=1e-6)
    assert int(loose.n_steps) < int(sol.n_steps)


def test_reports_running_out_of_steps():
    p = mecjax.RobotParams.paper()
    sol = adaptive.solve(p, mecjax.State.zeros(), _torque, 5.0, rtol=1e-10, atol=1e-12, max_steps=20)
    assert not bool(sol.success)
    assert float(sol.t) < 5.0
    assert int(sol.n_steps) + int(sol.n_rejected) == 20


def test_vmap_over_robots_equals_one_by_one():
    base = mecjax.RobotParams.paper()
    robots = mecjax.params.broadcast(base, 3).replace(m_p=jnp.array([8.0, 10.0, 12.0]), f=jnp.array([0.001, 0.002, 0.004]))
    s = mecjax.State.zeros()
    batched = jax.vmap(lambda p: adaptive.solve(p, s, _torque, 1.0, rtol=1e-8, atol=1e-10))(robots)
    for i in range(3):
        one = adaptive.solve(jax.tree_util.tree_map(lambda x: x[i], robots), s, _torque, 1.0, rtol=1e-8, atol=1e-10)
        np.testing.assert_allclose(batched.state.pose[i], one.state.pose, rtol=1e-12, atol=1e-14)
        assert int(batched.n_steps[i]) == int(one.n_steps)


def test_forward_mode_derivative_matches_finite_differences():
    """d(final x)/d(m_p) by jax.jvp through the while loop, against a central difference."""
    s = mecjax.State.zeros()

    def final_x(m_p):
        return adaptive.solve(mecjax.RobotParams.paper(m_p=m_p), s, _torque, 1.0, rtol=1e-12, atol=1e-14).state.pose[0]

    _, d = jax.jvp(final_x, (10.0,), (1.0,))
    h = 1e-4
    fd = (final_x(10.0 + h) - final_x(10.0 - h)) / (2 * h)
    assert abs(float(d)) > 1e-6
    np.testing.assert_allclose(float(d), float(fd), rtol=1e-5)


def test_float32_runs_and_agrees_with_float64():
    p64 = mecjax.RobotParams.paper()
    p32 = jax.tree_util.tree_map(lambda x: jnp.asarray(x, jnp.float32), p64)
    s32 = jax.tree_util.tree_map(lambda x: jnp.asarray(x, jnp.float32), mecjax.State.zeros())
    sol32 = adaptive.solve(p32, s32, lambda t: _torque(t).astype(jnp.float32), 1.0, rtol=1e-4, atol=1e-6)
    sol64 = adaptive.solve(p64, mecjax.State.zeros(), _torque, 1.0, rtol=1e-10, atol=1e-12)
    assert sol32.state.pose.dtype == jnp.float32 and bool(sol32.success)
    np.testing.assert_allclose(np.asarray(sol32.state.pose), np.asarray(sol64.state.pose), atol=1e-4)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(rtol=0.0), "rtol must be a positive number"),
        (dict(atol=-1e-9), "atol must be a positive number"),
        (dict(dt0=float("nan")), "dt0 must be a positive number"),
        (dict(t1=0.0), "t1 must be after t0"),
        (dict(max_steps=0), "max_steps must be a positive integer"),
        (dict(torque=np.zeros(4)), "torque must be a function"),
        (dict(sign="round"), "sign must be one of"),
    ],
)
def test_bad_arguments_are_named(kwargs, message):
    args = dict(params=mecjax.RobotParams.paper(), state0=mecjax.State.zeros(), torque=_torque, t1=1.0)
    args.update(kwargs)
    with pytest.raises((ValueError, TypeError), match=message):
        adaptive.solve(args.pop("params"), args.pop("state0"), args.pop("torque"), args.pop("t1"), **args)


def test_a_batched_state_is_refused():
    s = jax.tree_util.tree_map(lambda x: jnp.stack([x, x]), mecjax.State.zeros())
    with pytest.raises(ValueError, match="one robot"):
        adaptive.solve(mecjax.RobotParams.paper(), s, _torque, 1.0)
