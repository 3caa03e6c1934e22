"""Shared set-up for the rollout and gradient tests (not a fixture file).

Tests that use the same rollout configuration (torque array shape, model, method, hold,
checkpointing and which inputs are differentiated) share one XLA compilation of
mecjax.rollout's jitted core, which is what keeps these tests fast on 2 cores.
"""

import jax.numpy as jnp
import numpy as np

import mecjax
from mecjax.params import FIELDS

N_STEPS = 50  # rows of the standard torque array (ZOH: 50 steps)
DT = 1e-2  # [s]


def paper_values() -> jnp.ndarray:
    """(11,) the paper's parameter values in FIELDS order."""
    p = mecjax.RobotParams.paper()
    return jnp.array([float(getattr(p, n)) for n in FIELDS])


def scaled_params(x) -> mecjax.RobotParams:
    """RobotParams with every field = its paper value times x[i] (x: (11,), ones = the paper)."""
    return mecjax.RobotParams(*(paper_values() * x))


def standard_state(params=None, v_body=(0.3, 0.1, 0.4)) -> mecjax.State:
    """A moving, turning robot away from the origin (wheel speeds from the paper's geometry
    unless params is given)."""
    p = mecjax.RobotParams.paper() if params is None else params
    return mecjax.State.from_body(p, jnp.array([0.1, -0.2, 0.3]), jnp.asarray(v_body))


def standard_torques(n=N_STEPS, seed=0) -> jnp.ndarray:
    """(n, 4) torque samples [N m], about 0.02 +- 0.01 (reproducible)."""
    rng = np.random.default_rng(seed)
    return jnp.asarray(0.02 + 0.01 * rng.standard_normal((n, 4)))


def rollout_loss(x, model="paper", checkpoint_every=None, torques=None, state0=None):
    """Final pose squared plus (scaled) final wheel speeds squared of a 50-step RK4 rollout,
    as a function of the parameter scale factors x (11,)."""
    torques = standard_torques() if torques is None else torques
    state0 = standard_state() if state0 is None else state0
    traj = mecjax.rollout(scaled_params(x), state0, torques, DT, model=model, checkpoint_every=checkpoint_every)
    return jnp.sum(traj.pose[-1] ** 2) + 1e-3 * jnp.sum(traj.phi_dot[-1] ** 2)
