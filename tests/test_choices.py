"""Choices as objects (integrators, friction sign laws, models), the strings kept as aliases;
a user adds an integrator or a sign law without editing mecjax."""

from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import mecjax
from mecjax import controls, core, friction, integrators, models

TAU = controls.TimeFunction(lambda t, a: a * jnp.array([1.0, 0.6, -0.4, 0.8]) * jnp.cos(3.0 * t) + 0.02,
                            jnp.asarray(0.03))


def moving(p):
    return mecjax.State.from_body(p, jnp.array([0.1, -0.2, 0.3]), jnp.array([0.3, 0.1, 0.4]))


class Heun(integrators.AbstractIntegrator):
    """Heun's method (explicit trapezoid), order 2: written here, outside mecjax."""

    name: ClassVar[str] = "heun"
    order: ClassVar[int] = 2
    stages: ClassVar[int] = 2
    nodes: ClassVar[tuple] = (0.0, 1.0)

    def step(self, system, t, q, v, dt, u):
        dq1, dv1 = system.qdot(q, v), system.vdot(t, q, v, u(0.0))
        q1 = jax.tree_util.tree_map(lambda a, b: a + dt * b, q, dq1)
        v1 = v + dt * dv1
        dq2, dv2 = system.qdot(q1, v1), system.vdot(t + dt, q1, v1, u(1.0))
        q2 = jax.tree_util.tree_map(lambda a, b, c: a + 0.5 * dt * (b + c), q, dq1, dq2)
        return q2, v + 0.5 * dt * (dv1 + dv2)


def _reference(p, s0, t1):
    """SciPy DOP853 on the public vector field."""
    f = jax.jit(lambda t, y: jnp.concatenate(core.vector_field(
        t, mecjax.State(y[:3], y[3:7], y[7:]), (p, TAU))))
    y0 = np.concatenate([np.asarray(x) for x in s0])
    return solve_ivp(lambda t, y: np.asarray(f(t, y)), (0, t1), y0, method="DOP853", rtol=1e-12, atol=1e-12).y[:, -1]


def test_a_users_integrator_runs_at_its_order(params):
    s0, t1 = moving(params), 0.8
    ref = _reference(params, s0, t1)
    errors = []
    for n in (40, 80, 160):
        tr = mecjax.rollout(params, s0, TAU, t1 / n, n_steps=n, method=Heun(), save_every=n)
        errors.append(np.abs(np.concatenate([tr.pose[-1], tr.phi[-1], tr.phi_dot[-1]]) - ref).max())
    rates = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(np.abs(rates - 2) < 0.2), (errors, rates)


@pytest.mark.parametrize("obj, name", [(integrators.RK4(), "rk4"), (integrators.Euler(), "euler"),
                                       (integrators.SemiImplicitEuler(), "semi_implicit_euler")])
def test_integrator_objects_are_their_aliases(params, obj, name):
    assert integrators.get(name) == obj and obj.name == name
    a = mecjax.rollout(params, moving(params), TAU, 1e-2, n_steps=20, method=obj)
    b = mecjax.rollout(params, moving(params), TAU, 1e-2, n_steps=20, method=name)
    np.testing.assert_array_equal(a.pose, b.pose)


def test_sign_objects_and_a_users_law(params):
    s0 = moving(params)
    run = lambda **kw: mecjax.rollout(params, s0, TAU, 1e-2, n_steps=30, **kw).phi_dot  # noqa: E731
    np.testing.assert_array_equal(run(sign=friction.SmoothSign(20.0)), run(sign="smooth", slope=20.0))
    np.testing.assert_array_equal(run(sign=friction.ExactSign()), run(sign="exact"))

    class Logistic(friction.AbstractSign):
        """2 / (1 + exp(-s x)) - 1 written out, s = 6 s/rad: (4.2) itself."""

        def __call__(self, x):
            return 2.0 / (1.0 + jnp.exp(-6.0 * x)) - 1.0

    np.testing.assert_allclose(run(sign=Logistic()), run(sign="smooth", slope=6.0), rtol=1e-12, atol=1e-13)
    with pytest.raises(ValueError, match="sign must be one of"):
        run(sign="tanh")


def test_model_objects_and_the_rigid_default(params):
    s0 = moving(params)  # turning: the models differ
    run = lambda **kw: mecjax.rollout(params, s0, TAU, 1e-2, n_steps=30, **kw).pose  # noqa: E731
    default, rigid, paper = run(), run(model=models.Rigid()), run(model=models.Paper())
    np.testing.assert_array_equal(default, run(model="rigid"))
    np.testing.assert_array_equal(rigid, default)
    np.testing.assert_array_equal(paper, run(model="paper"))
    assert np.abs(paper - rigid).max() > 1e-6
    w, tau = s0.phi_dot, jnp.full(4, 0.05)
    np.testing.assert_array_equal(mecjax.dynamics.forward_dynamics(params, w, tau),
                                  mecjax.dynamics.forward_dynamics(params, w, tau, model="rigid"))
