"""Gradients of a rollout loss with respect to every physical parameter, in float64:
forward and reverse mode against central finite differences (jax.test_util.check_grads and a
per-field check), forward mode equals reverse mode, and gradients commute with vmap.

The loss (core_helpers.rollout_loss) is the final pose squared plus the final wheel speeds
squared after 50 RK4 steps of 10 ms from a moving, turning state under random torques, as a
function of scale factors x (11,) of the paper's parameter values (x = 1 is the paper), so a
finite-difference step is relative to each parameter's size.
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

from core_helpers import rollout_loss
from mecjax.params import FIELDS

X0 = jnp.ones(len(FIELDS))


@pytest.mark.parametrize("model", ["paper", "rigid"])
def test_gradient_every_parameter(model):
    f = functools.partial(rollout_loss, model=model)
    basis = jnp.eye(len(FIELDS))
    # Both modes in a random direction of all parameters at once (central differences, eps = 1e-4).
    check_grads(f, (X0,), order=1, modes=("fwd", "rev"))
    # And along each field alone.
    for i, name in enumerate(FIELDS):
        e = basis[i]
        try:
            check_grads(lambda s: f(X0 + s * e), (jnp.asarray(0.0),), order=1, modes=("fwd", "rev"))
        except AssertionError as err:
            raise AssertionError(f"gradient with respect to {name} ({model}): {err}") from None
    # Forward mode (the columns of jacfwd) equals reverse mode (jacrev of a scalar is grad),
    # and both equal central differences (relative step 1e-5) to 1e-6 for every field.
    g_rev = np.asarray(jax.grad(f)(X0))
    g_fwd = np.array([float(jax.jvp(f, (X0,), (e,))[1]) for e in basis])
    np.testing.assert_allclose(g_fwd, g_rev, rtol=1e-10, atol=1e-14)
    value = float(f(X0))
    h = 1e-5
    for i, name in enumerate(FIELDS):
        fd = (float(f(X0 + h * basis[i])) - float(f(X0 - h * basis[i]))) / (2 * h)
        assert g_rev[i] == pytest.approx(fd, rel=1e-6, abs=1e-12 * value), name
        # Every parameter matters to this loss: the check is not of a zero.
        assert abs(g_rev[i]) > 1e-6 * value, name


@pytest.mark.slow
def test_grad_of_vmap_equals_vmap_of_grad():
    f = rollout_loss
    X = jnp.asarray(1.0 + 0.1 * np.random.default_rng(1).uniform(-1, 1, (2, len(FIELDS))))
    g_of_vmap = jax.grad(lambda X: jnp.sum(jax.vmap(f)(X)))(X)
    vmap_of_g = jax.vmap(jax.grad(f))(X)
    loop = jnp.stack([jax.grad(f)(x) for x in X])
    np.testing.assert_allclose(g_of_vmap, vmap_of_g, rtol=1e-11, atol=1e-15)
    np.testing.assert_allclose(vmap_of_g, loop, rtol=1e-11, atol=1e-15)
    assert float(jnp.max(jnp.abs(loop[0] - loop[1]))) > 0  # different robots, different gradients
