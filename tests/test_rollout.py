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
# dt beyond the friction's stability bound (a few large steps keep the test fast): the test compares
# two evaluations of the same steps, which agree stable or not.
_LARGE_STEPS = pytest.mark.filterwarnings("ignore::mecjax.fixed_step.StepSizeWarning")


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


@_LARGE_STEPS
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


@_LARGE_STEPS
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


@_LARGE_STEPS
def test_jit_of_rollout():
    p = mecjax.RobotParams.paper()
    u = _torques()
    f = jax.jit(lambda p, s, u: mecjax.rollout(p, s, u, 0.02).pose[-1])
    np.testing.assert_allclose(f(p, _state(p), u), mecjax.rollout(p, _state(p), u, 0.02).pose[-1], rtol=1e-13)


# ---------------------------------------------------------------------------
# float32
@_LARGE_STEPS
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
    with pytest.raises(ValueError, match=r"^torques must be finite: torques\[3, 2\] \(wheel 3\) is " + str(bad)):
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


@pytest.mark.parametrize("dt", ["0.001", True, None, b"1e-3", 1e-3 + 0j])
def test_dt_that_is_not_a_number_is_a_type_error_naming_dt(setup, dt):
    p, s, u = setup
    with pytest.raises(TypeError, match=r"^dt must be a positive finite number of seconds, got "):
        mecjax.rollout(p, s, u, dt)


def test_dt_in_messages_is_a_plain_number(setup):
    p, s, u = setup
    with pytest.raises(ValueError, match=r"got -0\.2$"):
        mecjax.rollout(p, s, u, np.float64(-0.2))


def test_params_that_are_not_robot_params_is_a_type_error_saying_how_to_build_one(setup):
    p, s, u = setup
    for params in (p.to_dict(), list(p.to_dict().values()), None):
        with pytest.raises(TypeError, match=r"params must be a mecjax\.RobotParams, got .*RobotParams\.paper\(\)"):
            mecjax.rollout(params, s, u, 0.01)
    # what the message suggests works: a dict of all fields
    traj = mecjax.rollout(mecjax.RobotParams(**p.to_dict()), s, u, 0.01)
    np.testing.assert_array_equal(traj.pose, mecjax.rollout(p, s, u, 0.01).pose)


@pytest.mark.parametrize(
    "field, index, name", [("pose", 2, "beta"), ("phi", 0, "phi1"), ("phi_dot", 3, "phi_dot4")]
)
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_state0_is_refused_like_non_finite_torques(setup, field, index, name, bad):
    p, s, u = setup
    arr = np.array(getattr(s, field))
    arr[index] = bad
    with pytest.raises(ValueError, match=rf"^state0\.{field} must be finite: state0\.{field}\[{index}\] \({name}\) is "):
        mecjax.rollout(p, s._replace(**{field: arr}), u, 0.01)
    batch = mecjax.State(*(np.stack([np.asarray(x)] * 3) for x in s))
    arr = np.array(batch.phi_dot)
    arr[1, 2] = bad
    with pytest.raises(ValueError, match=r"state0\.phi_dot\[1, 2\] \(robot \(1,\), phi_dot3\) is "):
        mecjax.rollout(p, batch._replace(phi_dot=arr), u, 0.01)


def test_state0_of_text_is_a_type_error(setup):
    p, s, u = setup
    with pytest.raises(TypeError, match=r"state0\.pose must hold real numbers, got dtype <U"):
        mecjax.rollout(p, s._replace(pose=np.array(["0", "0", "0"])), u, 0.01)


def test_checks_leave_traced_values_alone():
    """Under jit/vmap/grad dt, state0 and params are tracers: nothing is checked, nothing warns."""
    import warnings

    p = mecjax.RobotParams.paper()
    s = _state(p)
    u = _torques(10)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        a = jax.jit(lambda dt, s0: mecjax.rollout(p, s0, u, dt).pose[-1])(0.5, s)  # dt far beyond the bound
        g = jax.grad(lambda m: mecjax.rollout(p.replace(m_p=m), s, u, 1e-3).pose[-1, 0])(2.0)
        b = jax.vmap(lambda x: mecjax.rollout(p, s._replace(pose=s.pose.at[0].set(x)), u, 1e-3).pose[-1, 0])(
            jnp.array([0.0, np.nan]))
    assert np.all(np.isfinite(a)) and np.isfinite(g)
    assert np.isfinite(b[0]) and np.isnan(b[1])  # a NaN inside a traced batch is the caller's to see


# ---------------------------------------------------------------------------
# Stability bound of the smooth friction (docs/faq.md, "Choosing the sign-function slope")
def _growth(model, method, dt, n=40):
    """|phi_dot| after n unforced steps over |phi_dot| at the start, from a tiny speed (tanh linear)
    along the fastest friction mode: the counter-rotation n = [1, 1, -1, -1] (paper), the yaw (rigid)."""
    p = mecjax.RobotParams.paper()
    if model == "paper":
        s0 = mecjax.State(jnp.zeros(3), jnp.zeros(4), 1e-6 * jnp.array([1.0, 1.0, -1.0, -1.0]))
    else:
        s0 = mecjax.State.from_body(p, jnp.zeros(3), jnp.array([0.0, 0.0, 1e-6]))
    traj = mecjax.rollout(p, s0, jnp.zeros((n, 4)), dt, model=model, method=method)
    return float(jnp.linalg.norm(traj.phi_dot[-1]) / jnp.linalg.norm(traj.phi_dot[0]))


# The FAQ's table for the paper's robot, slope 10 s/rad [s]
FAQ_BOUNDS = {("paper", "euler"): 0.011, ("paper", "rk4"): 0.016, ("rigid", "euler"): 0.028, ("rigid", "rk4"): 0.038}


@pytest.mark.parametrize("model, method", list(FAQ_BOUNDS))
def test_stable_dt_is_where_the_step_becomes_unstable(model, method):
    import warnings

    from mecjax.fixed_step import StepSizeWarning, stable_dt

    bound = stable_dt(mecjax.RobotParams.paper(), model, method)
    assert bound == pytest.approx(FAQ_BOUNDS[model, method], rel=0.05)  # the FAQ's table, to its 2 digits
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert _growth(model, method, 0.9 * bound) < 1.0  # decays just inside the bound, without a warning
    with pytest.warns(StepSizeWarning, match=rf"dt = {1.1 * bound:g} s is above the stability bound {bound:.3g} s"):
        assert _growth(model, method, 1.1 * bound) > 10.0  # grows just outside it


def test_stable_dt_scales_with_the_slope_and_ignores_the_exact_sign():
    import warnings

    from mecjax.fixed_step import stable_dt

    p = mecjax.RobotParams.paper()
    assert stable_dt(p, "paper", "euler", slope=100.0) == pytest.approx(stable_dt(p, "paper", "euler") / 10)
    assert stable_dt(p.replace(f=0.0), "rigid", "rk4") == math.inf
    batch = mecjax.params.broadcast(p, 3).replace(I_k=jnp.array([5e-4, 2.5e-4, 1e-3]))
    assert stable_dt(batch, "paper", "rk4") == pytest.approx(stable_dt(p.replace(I_k=2.5e-4), "paper", "rk4"))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the exact sign has no smooth damper: no bound, no warning
        mecjax.rollout(p, mecjax.State.zeros(), jnp.zeros((3, 4)), 0.5, sign="exact")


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
