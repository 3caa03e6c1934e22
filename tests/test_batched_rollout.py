"""mecjax.rollout on a batched pytree: the same result as jax.vmap of one-robot calls,
tiling, the carried rotation, the models' coefficient form, and batch-shape validation.
Sizes are tiny (a few robots, tens of steps) to keep the suite fast."""


import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mecjax
from core_helpers import standard_state, standard_torques
from mecjax import fixed_step, kinematics
from mecjax.benchmarks.ceiling import count_ops
from mecjax.models import paper, rigid

DT = 0.02
N = 20
# DT is beyond the friction's stability bound (16 ms for the paper's robot, docs/faq.md): these tests
# compare two evaluations of the same steps, which agree stable or not.
pytestmark = pytest.mark.filterwarnings("ignore::mecjax.fixed_step.StepSizeWarning")


def _robots(n, seed=0):
    """``n`` robots: the paper's parameters with masses, inertias and friction spread by +-20 %."""
    rng = np.random.default_rng(seed)
    base = mecjax.RobotParams.paper()
    values = {}
    for name in ("m_p", "m_k", "I_k", "I_pzp", "I_kzp", "f"):
        values[name] = jnp.asarray(float(getattr(base, name)) * (1 + 0.2 * rng.uniform(-1, 1, n)))
    return mecjax.params.broadcast(base, n).replace(**values)


def _states(params, n, seed=1):
    rng = np.random.default_rng(seed)
    v_body = jnp.asarray(rng.uniform(-0.5, 0.5, (n, 3)))
    pose = jnp.asarray(rng.uniform(-1, 1, (n, 3)))
    return jax.vmap(mecjax.State.from_body)(params, pose, v_body)


def _vmapped(params, state0, torques, **kw):
    return jax.vmap(lambda p, s: mecjax.rollout(p, s, torques, DT, **kw))(params, state0)


def _assert_same(a, b, rtol=1e-12):
    for field in a._fields:
        x, y = np.asarray(getattr(a, field)), np.asarray(getattr(b, field))
        assert x.shape == y.shape, (field, x.shape, y.shape)
        np.testing.assert_allclose(x, y, rtol=rtol, atol=1e-13 * max(1.0, np.abs(y).max()), err_msg=field)


@pytest.mark.parametrize("model", ["paper", "rigid"])
@pytest.mark.parametrize("method", ["rk4", "semi_implicit_euler", "euler"])
def test_batched_equals_vmap(model, method):
    params = _robots(5)
    state0 = _states(params, 5)
    torques = standard_torques(N)
    batched = mecjax.rollout(params, state0, torques, DT, model=model, method=method)
    _assert_same(batched, _vmapped(params, state0, torques, model=model, method=method))


def test_batched_per_robot_torques_linear_hold_and_shared_state():
    params = _robots(3)
    state0 = standard_state()  # one state shared by all robots
    torques = jnp.stack([standard_torques(N, seed=s) for s in range(3)])  # (3, N, 4): one history each
    batched = mecjax.rollout(params, state0, torques, DT, hold="linear", model="rigid")
    ref = jax.vmap(lambda p, u: mecjax.rollout(p, state0, u, DT, hold="linear", model="rigid"))(params, torques)
    _assert_same(batched, ref)
    assert batched.pose.shape == (3, N, 3) and batched.t.shape == (3, N)


def test_batched_torque_functions_shared_and_per_robot():
    params = _robots(4)
    state0 = _states(params, 4)
    gains = jnp.linspace(0.01, 0.04, 4)

    def shared(t):
        return 0.03 * jnp.stack([jnp.cos(t), jnp.sin(t), 1.0 + 0 * t, -jnp.sin(t)])

    def per_robot(t):
        return gains[:, None] * jnp.stack([jnp.cos(t), jnp.sin(t), 1.0 + 0 * t, -jnp.sin(t)])[None, :]

    a = mecjax.rollout(params, state0, shared, DT, n_steps=N)
    _assert_same(a, _vmapped(params, state0, shared, n_steps=N))
    b = mecjax.rollout(params, state0, per_robot, DT, n_steps=N)
    ref = jax.vmap(
        lambda p, s, g: mecjax.rollout(p, s, lambda t: g / 0.03 * shared(t), DT, n_steps=N)
    )(params, state0, gains)
    _assert_same(b, ref)


def test_two_dimensional_batch_and_scalar_fields():
    """A (2, 3) batch where only the mass varies (the other fields stay scalars)."""
    base = mecjax.RobotParams.paper()
    masses = jnp.array([[8.0, 9.0, 10.0], [11.0, 12.0, 13.0]])
    params = base.replace(m_p=masses)
    state0 = standard_state()
    torques = standard_torques(N)
    batched = mecjax.rollout(params, state0, torques, DT)
    assert batched.pose.shape == (2, 3, N + 1, 3)
    for i in range(2):
        for j in range(3):
            one = mecjax.rollout(base.replace(m_p=masses[i, j]), state0, torques, DT)
            np.testing.assert_allclose(batched.pose[i, j], one.pose, rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("save_every, checkpoint_every", [(1, None), (5, None), (1, 6), (5, 10)])
def test_tiles_identical_to_one_block(save_every, checkpoint_every):
    """7 robots in tiles of 3 (the last tile padded) give the untiled result exactly."""
    params = _robots(7)
    state0 = _states(params, 7)
    torques = standard_torques(N)
    kw = dict(save_every=save_every, checkpoint_every=checkpoint_every)
    whole = mecjax.rollout(params, state0, torques, DT, batch_tile=None, **kw)
    tiled = mecjax.rollout(params, state0, torques, DT, batch_tile=3, **kw)
    _assert_same(tiled, whole, rtol=1e-14)


def test_tiled_gradient_equals_untiled_gradient():
    params = _robots(5)
    state0 = _states(params, 5)
    torques = standard_torques(N)

    def loss(p, tile):
        return jnp.sum(mecjax.rollout(p, state0, torques, DT, model="rigid", batch_tile=tile).pose[..., -1, :] ** 2)

    g_whole = jax.grad(loss)(params, None)
    g_tiled = jax.grad(loss)(params, 2)
    for name in ("m_p", "I_k", "f"):
        a, b = getattr(g_tiled, name), getattr(g_whole, name)
        assert b.shape == (5,)
        np.testing.assert_allclose(a, b, rtol=1e-11, atol=1e-16)
        assert float(jnp.max(jnp.abs(b))) > 0


def test_rk4_calls_no_sin_or_cos_per_step():
    """The rotation is carried through RK4's stages: sin and cos run once per rollout (the
    initial heading), not 4 times per step; a one-stage method takes them once a step."""
    p = mecjax.RobotParams.paper()
    s = standard_state()
    u = standard_torques(N)
    for method, calls in (("rk4", 1), ("semi_implicit_euler", N), ("euler", N)):
        ops = count_ops(lambda p: mecjax.rollout(p, s, u, DT, method=method).pose, p)
        assert ops.get("sin", 0) == calls, (method, ops)
        assert ops.get("cos", 0) == calls, (method, ops)
        assert ops.get("tanh", 0) == (16 if method == "rk4" else 4) * N, (method, ops)  # the friction signs


def _primitives_in_loops(fn, *args) -> dict:
    """Number of equations of each primitive inside the scans of ``fn(*args)``'s jaxpr."""
    counts: dict = {}

    def visit(jaxpr, in_loop):
        for eqn in jaxpr.eqns:
            if in_loop:
                counts[eqn.primitive.name] = counts.get(eqn.primitive.name, 0) + 1
            for value in eqn.params.values():
                for sub in value if isinstance(value, (tuple, list)) else (value,):
                    if isinstance(sub, jax.extend.core.ClosedJaxpr):
                        visit(sub.jaxpr, in_loop or eqn.primitive.name == "scan")
                    elif isinstance(sub, jax.extend.core.Jaxpr):
                        visit(sub, in_loop or eqn.primitive.name == "scan")

    visit(jax.make_jaxpr(fn)(*args).jaxpr, False)
    return counts


@pytest.mark.parametrize("model", ["paper", "rigid"])
@pytest.mark.parametrize("method", ["rk4", "semi_implicit_euler", "euler"])
def test_reverse_mode_loop_has_no_pad(model, method):
    """Reverse mode turns each component index ``x[i]`` into a ``pad`` of the whole array and an
    ``add``, one small kernel each per component and stage: 50 of the 78 kernels of the paper
    model's backward RK4 step at 512 robots, 2.5x its cost. The step splits components with
    ``lax.split`` (``mecjax._components.unstack``), whose transpose is one ``concatenate``; the
    loops of a gradient must hold no ``pad``."""
    s = standard_state()
    u = standard_torques(N)

    def loss(p):
        return jnp.sum(mecjax.rollout(p, s, u, DT, model=model, method=method).pose ** 2)

    forward = _primitives_in_loops(loss, _robots(3))
    backward = _primitives_in_loops(jax.grad(loss), _robots(3))
    assert forward.get("tanh", 0) > 0 and backward.get("tanh", 0) > 0  # the walk does reach the loops
    assert backward.get("pad", 0) == 0, backward


def test_unstack_splits_like_indexing_and_transposes_to_a_concatenate():
    from mecjax._components import unstack

    x = jnp.arange(12.0).reshape(4, 3)
    parts = unstack(x)
    assert len(parts) == 4
    for i, part in enumerate(parts):
        np.testing.assert_array_equal(part, x[i])
    weights = jnp.arange(1.0, 5.0)

    def f(x):
        return sum(w * jnp.sum(p**2) for w, p in zip(weights, unstack(x)))

    np.testing.assert_allclose(jax.grad(f)(x), 2 * weights[:, None] * x)
    ops = jax.make_jaxpr(jax.grad(f))(x).jaxpr.eqns
    names = [e.primitive.name for e in ops]
    assert "pad" not in names and "concatenate" in names


def test_carried_rotation_tracks_the_heading_over_a_long_fast_spin():
    """A coasting spin at 3 rad/s for 20 s (60 rad of turning, no friction) on the rigid model.
    The body velocity turns in the body frame at (m_pc/m_e) beta_dot, so the world velocity, of
    constant magnitude |v|, turns at w = (1 - m_pc/m_e) beta_dot and the centre runs on a known
    circle. The error against that circle must be RK4's: small, and 16 times smaller when the
    step halves (fourth order with the rotation carried through the stages)."""
    p = mecjax.RobotParams.paper(f=0.0)
    s = mecjax.State.from_body(p, jnp.array([0.0, 0.0, 0.4]), jnp.array([0.2, -0.1, 3.0]))
    m_e = float(p.m_pc + 4 * p.I_k / p.rho**2)
    w = 3.0 * (1 - float(p.m_pc) / m_e)
    radius = np.hypot(0.2, -0.1) / w
    heading0 = 0.4 + np.arctan2(-0.1, 0.2)  # direction of the world velocity at t = 0
    centre = np.asarray(s.pose[:2]) + radius * np.array([-np.sin(heading0), np.cos(heading0)])
    errors = []
    for dt in (0.02, 0.01):
        traj = mecjax.rollout(p, s, jnp.zeros((int(round(20 / dt)), 4)), dt, model="rigid")
        np.testing.assert_allclose(traj.pose[:, 2], 0.4 + 3.0 * traj.t, rtol=1e-12)
        angle = heading0 + w * np.asarray(traj.t)
        expected = centre + radius * np.stack([np.sin(angle), -np.cos(angle)], 1)
        errors.append(np.abs(np.asarray(traj.pose[:, :2]) - expected).max())
    assert errors[1] < 2e-7  # 1.1e-7 measured at 10 ms steps
    assert 13 < errors[0] / errors[1] < 19, errors


@pytest.mark.parametrize("module", [paper, rigid])
def test_coefficient_form_batches_component_first(module):
    """wheel_acceleration on (4, batch) arrays with (batch,) coefficients equals the one-robot
    forward dynamics robot by robot (the matrices: tests of the models); the rigid kernel takes
    wheel speeds in range(J), which its forward dynamics projects onto."""
    params = _robots(6)
    rng = np.random.default_rng(3)
    w = jnp.asarray(rng.normal(size=(4, 6)))
    tau = jnp.asarray(rng.normal(size=(4, 6)) * 0.05)
    batched = module.wheel_acceleration(module.coefficients(params), rigid.project(w) if module is rigid else w, tau)
    one = jax.vmap(module.forward_dynamics)(params, w.T, tau.T)
    np.testing.assert_allclose(batched.T, one, rtol=1e-13)
    # and against the matrices directly (paper: M^-1 Q)
    if module is paper:
        Q = tau.T - jax.vmap(lambda p, x: mecjax.friction.rolling_friction_moment(p, x))(params, w.T)
        direct = np.einsum("bij,bj->bi", np.linalg.inv(np.asarray(jax.vmap(paper.mass_matrix)(params))), np.asarray(Q))
        np.testing.assert_allclose(batched.T, direct, rtol=1e-10)


def test_symmetric_wheel_speeds_give_exactly_zero_yaw_rate():
    p = mecjax.RobotParams.paper()
    w = jnp.array([0.1234567, 2.345678e-3, 2.345678e-3, 0.1234567])
    assert float(kinematics.forward(p, w)[2]) == 0.0


# ---------------------------------------------------------------------------
# Validation
def test_mismatched_batch_shapes_are_refused():
    params = _robots(3)
    u = standard_torques(N)
    with pytest.raises(ValueError, match=r"state0 has batch shape \(4,\), but the robots' batch shape is \(3,\)"):
        mecjax.rollout(params, _states(_robots(4), 4), u, DT)
    with pytest.raises(ValueError, match=r"torques must have shape \(N, 4\) or \(3, N, 4\).*got \(2, 20, 4\)"):
        mecjax.rollout(params, standard_state(), jnp.zeros((2, N, 4)), DT)
    with pytest.raises(ValueError, match=r"fields must all have one batch shape.*has shape \(2,\)"):
        mecjax.rollout(params.replace(f=jnp.array([1.0, 2.0])), standard_state(), u, DT)
    with pytest.raises(ValueError, match=r"state0\.phi must have shape \(3, 4\)"):
        s = _states(params, 3)
        mecjax.rollout(params, s._replace(phi=jnp.zeros(4)), u, DT)
    with pytest.raises(ValueError, match=r"torque function must return shape \(4,\) or \(3, 4\).*got \(2, 4\)"):
        mecjax.rollout(params, standard_state(), lambda t: jnp.zeros((2, 4)), DT, n_steps=3)
    with pytest.raises(ValueError, match=r"batch_tile must be a positive integer"):
        mecjax.rollout(params, standard_state(), u, DT, batch_tile=0)


def test_non_finite_per_robot_torque_names_robot_row_and_wheel():
    params = _robots(3)
    u = np.array(jnp.stack([standard_torques(N)] * 3))
    u[2, 7, 1] = np.nan
    with pytest.raises(ValueError, match=r"torques must be finite: torques\[2, 7, 1\] \(robot \(2,\), wheel 2\) is nan"):
        mecjax.rollout(params, standard_state(), u, DT)


def test_batched_float32_matches_float64():
    """float32 in, float32 out, for a batch, close to the float64 batch."""
    p64 = _robots(4)
    s64 = _states(p64, 4)
    u64 = standard_torques(N)
    p32, s32 = jax.tree_util.tree_map(lambda x: jnp.asarray(x, jnp.float32), (p64, s64))
    t32 = mecjax.rollout(p32, s32, u64.astype(jnp.float32), DT, batch_tile=3)
    t64 = mecjax.rollout(p64, s64, u64, DT)
    for field in t64._fields:
        a, b = getattr(t32, field), np.asarray(getattr(t64, field))
        assert a.dtype == jnp.float32, field
        np.testing.assert_allclose(np.asarray(a), b, rtol=1e-4, atol=1e-5 * np.abs(b).max(), err_msg=field)


@pytest.mark.parametrize("precompute", [True, False])
def test_torque_function_is_never_evaluated_past_the_last_step(monkeypatch, precompute):
    """A torque function is evaluated before the loop (short rollouts) or one step ahead inside
    it (long ones, forced here); past the end it must not be called at new times. A torque
    amp * sqrt(t_end - t) is NaN after t_end, and so is its derivative in amp: evaluated there,
    even unused, it would turn the gradient into NaN."""
    if not precompute:
        monkeypatch.setattr(fixed_step, "PRECOMPUTED_TORQUES_MAX", 0)
    p = mecjax.RobotParams.paper()
    s = standard_state()
    t_end = N * DT

    def loss(amp):
        fn = lambda t: amp * jnp.sqrt(t_end - t) * jnp.array([1.0, 0.5, 0.8, 0.2])
        return jnp.sum(mecjax.rollout(p, s, fn, DT, n_steps=N).pose[-1] ** 2)

    value, g = jax.value_and_grad(loss)(0.05)
    assert np.isfinite(value) and np.isfinite(g) and g != 0
    eps = 1e-6
    np.testing.assert_allclose(g, (loss(0.05 + eps) - loss(0.05 - eps)) / (2 * eps), rtol=1e-6)


@pytest.mark.parametrize("method", ["rk4", "euler"])
def test_torque_function_before_the_loop_equals_one_step_ahead(monkeypatch, method):
    """The two ways of evaluating a shared torque function give the same trajectory."""
    params = _robots(3)
    state0 = _states(params, 3)

    def run():
        fn = lambda t: 0.03 * jnp.stack([jnp.cos(3 * t), jnp.sin(t), 1.0 + 0 * t, -jnp.sin(2 * t)])
        return mecjax.rollout(params, state0, fn, DT, n_steps=N, method=method)

    before = run()
    monkeypatch.setattr(fixed_step, "PRECOMPUTED_TORQUES_MAX", 0)
    _assert_same(run(), before, rtol=1e-14)
