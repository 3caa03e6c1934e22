"""The output-error fit's normal-equation blocks against an independent Jacobian.

``identification.output_error._blocks`` takes the forward-mode tangents of the
rollout only for the log-parameters and the state coordinates that enter the
dynamics, and sets the columns of the initial wheel angles and position from
the weights (the motion depends on them additively). Here each segment's
residuals are differentiated whole, by ``jax.jacfwd`` with respect to all of
``[theta, s]``, and ``J^T J``, ``J^T r`` and the end-state Jacobian are
compared with the blocks.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mecjax
from identification import output_error as oe
from mecjax.simulation import simulate_recording


def _recording(model):
    dt, n = 0.02, 40
    t = np.arange(n) * dt
    rng = np.random.default_rng(1)
    tau = sum(0.05 * rng.normal(size=(1, 4)) * np.sin(np.pi * k * t[:, None] + rng.uniform(0, 6, (1, 4)))
              for k in (1, 2, 3))
    state0 = mecjax.State(jnp.array([0.3, -0.2, 0.7]), jnp.zeros(4), jnp.zeros(4))
    return simulate_recording(mecjax.RobotParams.paper(), tau, dt, model=model, state0=state0)


@pytest.mark.parametrize("model,method", [("rigid", "rk4"), ("paper", "semi_implicit_euler")])
def test_blocks_match_the_full_forward_jacobian(model, method):
    p = mecjax.RobotParams.paper()
    r = oe._prepare(_recording(model), 0, model, 2, None, p, None, "zoh")
    z = jnp.log(jnp.array([4.0, 0.07, 6e-4, 0.008]))  # away from the truth: residuals are not small
    lin = (jnp.eye(4), jnp.zeros(4))
    S = jnp.asarray(r.S0) + 0.01
    A, g, cost, end, Je, res = (np.asarray(a) for a in oe._blocks(
        z, lin, S, r.tau, r.y, r.w, r.geometry, r.dt, 10.0, model=model, method=method, sign="smooth", hold="zoh"))
    nz = z.shape[0]

    def segment(x, tau, y, w):
        return oe._segment(x[:nz], x[nz:], tau, y, w, r.geometry, r.dt, 10.0, model, method, "smooth", lin, "zoh")

    x0 = jnp.concatenate([jnp.broadcast_to(z, (S.shape[0], nz)), S], axis=1)
    args = (x0, jnp.asarray(r.tau), jnp.asarray(r.y), jnp.asarray(r.w))
    rs, ends = jax.jit(jax.vmap(segment))(*args)
    Jrs, Jes = jax.jit(jax.vmap(jax.jacfwd(segment)))(*args)
    for k in range(S.shape[0]):
        Jr = np.asarray(Jrs[k]).reshape(-1, x0.shape[1])
        rk = np.asarray(rs[k]).reshape(-1)
        np.testing.assert_allclose(A[k], Jr.T @ Jr, rtol=0, atol=1e-10 * np.max(np.abs(Jr.T @ Jr)))
        np.testing.assert_allclose(g[k], Jr.T @ rk, rtol=0, atol=1e-10 * np.max(np.abs(Jr.T @ rk)))
        np.testing.assert_allclose(Je[k], np.asarray(Jes[k]), rtol=0, atol=1e-10 * np.max(np.abs(Jes[k])))
        np.testing.assert_allclose(end[k], np.asarray(ends[k]), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(res[k].reshape(-1), rk, rtol=0, atol=1e-10 * np.max(np.abs(rk)))
        assert cost[k] == pytest.approx(0.5 * float(rk @ rk), rel=1e-12)
