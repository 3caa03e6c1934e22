"""The standard benchmark workload: a batch of robots under one smooth torque history.

Each robot has the paper's parameters perturbed by up to +-10 % (a Monte
Carlo study over uncertain parameters) and starts at rest at the origin.
All robots receive the same torques
``tau(t) = A [[1, -1, -1], [1, 1, 1], [1, 1, -1], [1, -1, 1]] [cos wt, sin wt, sin 2wt / 2]``
(the rows of ``rho J`` (2.11) with ``L = 1``: a body force turning at
``w = 2 pi f`` and a yaw moment, with no component along the null-space
direction ``n = [1, 1, -1, -1]``), evaluated at the integrators' stage times,
so every implementation (mecjax, NumPy, SciPy, diffrax) does exactly the
same work and RK4 keeps its fourth order. The platform drives loops while
turning, so the rigid model's velocity-product term is exercised.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..params import FIELDS, RobotParams
from ..state import State

DT = 1e-3
"""Step [s]."""
N_STEPS = 10_000
"""Steps of a rollout (10 s at 1 ms)."""
AMPLITUDE = 0.2
"""Torque amplitude [N m]."""
FREQUENCY = 0.5
"""Torque frequency [Hz]."""
SPREAD = 0.1
"""Relative spread of the perturbed parameters."""
PERTURBED = ("m_p", "m_k", "I_k", "I_pzp", "I_kzp", "f")
"""Fields perturbed per robot (the geometry is kept)."""


def torque(t, xp=jnp):
    """Wheel torques (4,) [N m] at time ``t`` [s] (``xp``: ``jax.numpy`` or ``numpy``)."""
    w = 2 * np.pi * FREQUENCY * t
    c, s, m = xp.cos(w), xp.sin(w), 0.5 * xp.sin(2 * w)
    return AMPLITUDE * xp.stack([c - s - m, c + s + m, c + s - m, c - s + m])


def params_values(batch: int, seed: int = 0) -> dict:
    """Field -> (batch,) float64 NumPy array of perturbed paper parameters."""
    rng = np.random.default_rng(seed)
    base = RobotParams.paper()
    out = {}
    for name in FIELDS:
        value = float(getattr(base, name))
        if name in PERTURBED:
            out[name] = value * (1.0 + SPREAD * rng.uniform(-1.0, 1.0, batch))
        else:
            out[name] = np.full(batch, value)
    return out


def batch_params(batch: int, dtype=jnp.float64, seed: int = 0) -> RobotParams:
    """A :class:`~mecjax.RobotParams` with a leading batch axis on every field."""
    values = params_values(batch, seed)
    # Values are positive by construction: rebuild the pytree directly rather
    # than validating 11 x batch numbers one by one in Python.
    treedef = jax.tree_util.tree_structure(RobotParams.paper())
    ideal = jnp.ones(batch, dtype)  # lateral_gain: the paper's ideal wheel (its leaf follows the paper's eleven)
    return jax.tree_util.tree_unflatten(treedef, [jnp.asarray(values[k], dtype) for k in FIELDS] + [ideal])


def batch_state(batch: int, dtype=jnp.float64) -> State:
    """``batch`` robots at rest at the origin (leading batch axis)."""
    return jax.tree_util.tree_map(lambda x: jnp.zeros((batch,) + x.shape, dtype), State.zeros(dtype))
