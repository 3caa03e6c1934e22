"""mecjax.rollout: hand-checkable motions, input holds, batching, float32, input validation
and checkpointing. Sizes are tiny (tens of steps) to keep the suite fast."""

import math
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mecjax
from core_helpers import N_STEPS, rollout_loss, standard_state, standard_torques
from mecjax import kinematics

M_E = 3.6 + 4 * 0.0005 / 0.05**2  # m_pc + 4 I_k / rho^2 of the paper's robot [kg] = 4.4
RHO = 0.05


_state = standard_state
_torques = standard_torques


# ---------------------------------------------------------------------------
# Hand values
@pytest.mark.parametrize("model", ["paper", "rigid"])
def test_constant_push_from_rest_hand_value(model):
    """Equal torques tau from rest, f = 0, heading beta0: uniform acceleration a = 4 tau / (rho m_e)
    along the heading; RK4 integrates the quadratic exactly."""
    p = mecjax.RobotParams.paper(f=0.0)
    tau, beta0, dt, n = 0.1, 0.7, 0.02, N_STEPS
    state0 = mecjax.State(jnp.array([1.0, 2.0, beta0]), jnp.zeros(4), jnp.zeros(4))
    traj = mecjax.rollout(p, state0, jnp.full((n, 4), tau), dt, model=model)
    t = np.arange(n + 1) * dt
    a = 4 * tau / RHO / M_E
    s = 0.5 * a * t**2
    np.testing.assert_allclose(traj.t, t, rtol=1e-14)
    np.testing.assert_allclose(traj.pose[:, 0], 1.0 + s * math.cos(beta0), rtol=1e-12)
    np.testing.assert_allclose(traj.pose[:, 1], 2.0 + s * math.sin(beta0), rtol=1e-12)
    np.testing.assert_allclose(traj.pose[:, 2], beta0, rtol=1e-14)
    np.testing.assert_allclose(traj.phi_dot, np.repeat((a * t / RHO)[:, None], 4, 1), rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(traj.phi, np.repeat((s / RHO)[:, None], 4, 1), rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(traj.v_body, np.stack([a * t, 0 * t, 0 * t], 1), rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(traj.v_world()[:, :2], np.stack([a * t * math.cos(beta0), a * t * math.sin(beta0)], 1), atol=1e-13)


def test_holds_hand_value():
    """ZOH applies tau_k over [t_k, t_k+1); linear hold ramps from tau_k to tau_k+1."""
    p = mecjax.RobotParams.paper(f=0.0)
    dt = 0.1
    state0 = mecjax.State.zeros()
    tau = jnp.array([[0.0] * 4, [0.1] * 4, [0.2] * 4])
    zoh = mecjax.rollout(p, state0, tau, dt, hold="zoh")
    lin = mecjax.rollout(p, state0, tau, dt, hold="linear")
    assert zoh.t.shape == (4,) and lin.t.shape == (3,)
    k = 4 / RHO / M_E / RHO  # wheel acceleration per N m of equal torques [rad/s^2 / N m]
    # ZOH: speed increments 0, 0.1 k dt, 0.2 k dt.
    np.testing.assert_allclose(zoh.phi_dot[:, 0], [0.0, 0.0, 0.1 * k * dt, 0.3 * k * dt], rtol=1e-12, atol=1e-15)
    # Linear: each step adds the mean torque, 0.05 and 0.15.
    np.testing.assert_allclose(lin.phi_dot[:, 0], [0.0, 0.05 * k * dt, 0.2 * k * dt], rtol=1e-12, atol=1e-15)
    # Linear hold's position: int_0^dt (0.1 k t^2 / (2 dt)) dt = 0.1 k dt^2 / 6 in wheel angle.
    assert float(lin.phi[1, 0]) == pytest.approx(0.1 * k * dt**2 / 6, rel=1e-12)


def test_torque_function_with_t0():
    """A torque function is evaluated at absolute time t0 + stage time."""
    p = mecjax.RobotParams.paper()
    state0 = _state(p)

    def tau(t):
        return 0.02 * jnp.stack([jnp.sin(t), jnp.cos(t), 1.0 + 0 * t, t])

    def tau_shifted(t):
        return tau(t + 1.5)

    a = mecjax.rollout(p, state0, tau, 0.05, n_steps=10, t0=1.5)
    b = mecjax.rollout(p, state0, tau_shifted, 0.05, n_steps=10)
    np.testing.assert_allclose(a.t, 1.5 + np.arange(11) * 0.05, rtol=1e-14)
    np.testing.assert_allclose(a.pose, b.pose, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(a.phi_dot, b.phi_dot, rtol=1e-12, atol=1e-14)
    # Initial state first, v_body = J_od phi_dot.
    np.testing.assert_array_equal(a.pose[0], state0.pose)
    np.testing.assert_array_equal(a.phi_dot[0], state0.phi_dot)
    np.testing.assert_allclose(a.v_body, a.phi_dot @ np.asarray(kinematics.J_od(p)).T, rtol=1e-12, atol=1e-15)
    assert isinstance(a.state, mecjax.State) and a.state.phi.shape == (11, 4)


# ---------------------------------------------------------------------------
# Batching
def _robots():
    ps = [
        mecjax.RobotParams.paper(),
        mecjax.RobotParams.paper(m_p=3.0, s_x=0.12, f=0.004),
        mecjax.RobotParams.paper(R=0.05, I_k=0.001, I_pzp=0.03),
    ]
    batch = jax.tree_util.tree_map(lambda *xs: jnp.stack([jnp.asarray(x) for x in xs]), *ps)
    return ps, batch


@pytest.mark.parametrize("model", ["paper", "rigid"])
def test_vmap_over_robots_states_and_torques_equals_loop(model):
    ps, batch = _robots()
    states = [_state(p, v) for p, v in zip(ps, [(0.3, 0.1, 0.4), (0.0, -0.2, 1.0), (0.5, 0.0, 0.0)])]
    states_b = jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *states)
    torques = jnp.stack([_torques(N_STEPS, s) for s in range(3)])

    def run(p, s, u):
        return mecjax.rollout(p, s, u, 0.02, model=model)

    batched = jax.vmap(run)(batch, states_b, torques)
    finals = []
    for i in range(3):
        one = run(ps[i], states[i], torques[i])
        for field in ("pose", "phi", "phi_dot", "v_body"):
            np.testing.assert_allclose(getattr(batched, field)[i], getattr(one, field), rtol=1e-12, atol=1e-14)
        finals.append(np.asarray(one.pose[-1]))
    # The three runs really differ.
    assert np.min(np.ptp(np.stack(finals), axis=0)) > 1e-3


def test_jit_of_rollout():
    p = mecjax.RobotParams.paper()
    u = _torques()
    f = jax.jit(lambda p, s, u: mecjax.rollout(p, s, u, 0.02).pose[-1])
    np.testing.assert_allclose(f(p, _state(p), u), mecjax.rollout(p, _state(p), u, 0.02).pose[-1], rtol=1e-13)


# ---------------------------------------------------------------------------
# float32
def test_float32_rollout_close_to_float64():
    p64 = mecjax.RobotParams.paper()
    p32 = p64.astype(jnp.float32)
    s64 = _state(p64)
    s32 = jax.tree_util.tree_map(lambda x: jnp.asarray(x, jnp.float32), s64)
    u64 = _torques()
    t32 = mecjax.rollout(p32, s32, u64.astype(jnp.float32), 0.02)
    t64 = mecjax.rollout(p64, s64, u64, 0.02)
    for field in t32._fields:
        assert getattr(t32, field).dtype == jnp.float32, field
        assert getattr(t64, field).dtype == jnp.float64, field
    for field in ("pose", "phi", "phi_dot", "v_body"):
        a, b = np.asarray(getattr(t32, field)), np.asarray(getattr(t64, field))
        assert np.all(np.isfinite(a))
        np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-5 * np.abs(b).max())


# ---------------------------------------------------------------------------
# Input validation
@pytest.fixture
def setup():
    p = mecjax.RobotParams.paper()
    return p, _state(p), _torques()


@pytest.mark.parametrize("shape", [(5, 3), (5,), (2, 5, 4), (4, 5)])
def test_bad_torque_shape(setup, shape):
    p, s, _ = setup
    with pytest.raises(ValueError, match=r"torques must have shape \(N, 4\).*got " + re.escape(str(shape))):
        mecjax.rollout(p, s, jnp.zeros(shape), 0.01)


def test_too_few_samples(setup):
    p, s, _ = setup
    with pytest.raises(ValueError, match=r"at least 2 row.*linear.*got 1"):
        mecjax.rollout(p, s, jnp.zeros((1, 4)), 0.01, hold="linear")
    with pytest.raises(ValueError, match=r"at least 1 row.*got 0"):
        mecjax.rollout(p, s, jnp.zeros((0, 4)), 0.01)


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_torque_names_row(setup, bad):
    p, s, u = setup
    u = np.array(u)
    u[3, 2] = bad
    with pytest.raises(ValueError, match=r"torques must be finite: row 3, wheel 3"):
        mecjax.rollout(p, s, u, 0.01)


@pytest.mark.parametrize("dt", [0.0, -0.01, np.nan, np.inf, np.array([0.01, 0.02])])
def test_bad_dt(setup, dt):
    p, s, u = setup
    with pytest.raises(ValueError, match=r"dt must be a positive finite number"):
        mecjax.rollout(p, s, u, dt)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(model="Paper"), r"model must be one of .*'paper'.*'rigid'.*got 'Paper'"),
        (dict(method="rk45"), r"method must be one of .*'rk4'.*got 'rk45'"),
        (dict(hold="cubic"), r"hold must be one of .*'zoh'.*'linear'.*got 'cubic'"),
        (dict(sign="sgn"), r"sign must be one of .*'smooth'.*'exact'.*got 'sgn'"),
        (dict(checkpoint_every=0), r"checkpoint_every must be a positive integer"),
        (dict(checkpoint_every=2.5), r"checkpoint_every must be a positive integer"),
    ],
)
def test_bad_names(setup, kwargs, match):
    p, s, u = setup
    with pytest.raises(ValueError, match=match):
        mecjax.rollout(p, s, u, 0.01, **kwargs)


def test_bad_function_input_and_state(setup):
    p, s, u = setup
    with pytest.raises(ValueError, match=r"n_steps"):
        mecjax.rollout(p, s, lambda t: jnp.zeros(4), 0.01)
    with pytest.raises(ValueError, match=r"n_steps"):
        mecjax.rollout(p, s, lambda t: jnp.zeros(4), 0.01, n_steps=0)
    with pytest.raises(ValueError, match=r"state0\.pose must have shape \(3,\)"):
        mecjax.rollout(p, mecjax.State(jnp.zeros(2), jnp.zeros(4), jnp.zeros(4)), u, 0.01)
    with pytest.raises(ValueError, match=r"state0\.phi_dot must have shape \(4,\)"):
        mecjax.rollout(p, mecjax.State(jnp.zeros(3), jnp.zeros(4), jnp.zeros((2, 4))), u, 0.01)
    with pytest.raises(TypeError, match=r"state0 must be a mecjax\.State"):
        mecjax.rollout(p, (jnp.zeros(3), jnp.zeros(4), jnp.zeros(4)), u, 0.01)


# ---------------------------------------------------------------------------
# Checkpointing
def test_checkpoint_every_identical_trajectory():
    """Chunks of 7 over 50 steps (a remainder chunk of 1), and a chunk longer than the rollout."""
    p = mecjax.RobotParams.paper()
    s, u = _state(p), _torques()
    t0 = mecjax.rollout(p, s, u, 0.01)
    for ce in (7, 80):
        t1 = mecjax.rollout(p, s, u, 0.01, checkpoint_every=ce)
        for field in t0._fields:
            np.testing.assert_allclose(getattr(t1, field), getattr(t0, field), rtol=1e-14, atol=1e-15)


@pytest.mark.slow
def test_checkpoint_every_identical_gradient():
    """The gradient with respect to every parameter through 50 steps: every intermediate stored
    (``None``), every step rematerialised (``1``, the default) and chunks of 7 (remainder 1)."""
    x0 = jnp.ones(11)
    g0 = jax.grad(rollout_loss)(x0)
    for ce in (1, 7):
        g1 = jax.grad(lambda x: rollout_loss(x, checkpoint_every=ce))(x0)
        np.testing.assert_allclose(g1, g0, rtol=1e-12, atol=1e-16)
    assert float(jnp.min(jnp.abs(g0))) > 0


def test_default_gradient_keeps_states_not_intermediates():
    """By default reverse mode keeps one state a step and recomputes the step: XLA's buffer
    assignment for a 2,000-step gradient needs under half the memory of storing everything."""
    from mecjax.benchmarks.timing import memory

    p = mecjax.RobotParams.paper()
    s, u = _state(p), jnp.full((2000, 4), 0.05)

    def peak(**kw):
        loss = lambda p: jnp.sum(mecjax.rollout(p, s, u, 1e-3, **kw).pose ** 2)
        return memory(jax.jit(jax.grad(loss)).lower(p).compile())["peak_bytes"]

    default, stored = peak(), peak(checkpoint_every=None)
    assert default < 0.5 * stored, (default, stored)
