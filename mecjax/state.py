"""The simulation state, shared by both models."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from . import kinematics
from .params import RobotParams


class State(NamedTuple):
    """State of one robot (a pytree; batch with a leading axis).

    Attributes:
        pose: (3,) ``[x, y, beta]`` of the centre S in the world frame [m, m, rad].
        phi: (4,) wheel angles [rad].
        phi_dot: (4,) wheel speeds [rad/s]. For the rigid-body model the body
            velocity is ``V = J_od phi_dot`` and ``phi_dot`` stays in the
            range of ``J`` (no slip); for the paper's model it may also move
            along ``n = [1, 1, -1, -1]``.
    """

    pose: jax.Array
    phi: jax.Array
    phi_dot: jax.Array

    @classmethod
    def zeros(cls, dtype=None) -> "State":
        """The robot at rest at the origin, heading 0."""
        return cls(jnp.zeros(3, dtype), jnp.zeros(4, dtype), jnp.zeros(4, dtype))

    @classmethod
    def from_body(cls, params: RobotParams, pose, v_body, phi=None) -> "State":
        """A state from the pose (3,) and the body velocity ``[v_x, v_y, beta_dot]`` (3,)
        (wheel speeds from (2.5)-(2.8)); ``phi`` (4,) defaults to zeros.

        For a batch (``params`` fields of shape ``batch``, or arguments with
        leading ``batch`` axes) every field gets the leading shape ``batch``,
        as ``jax.vmap`` of the one-robot call gives.
        """
        pose = jnp.asarray(pose)
        v_body = jnp.asarray(v_body, dtype=pose.dtype)
        phi = jnp.zeros(4, pose.dtype) if phi is None else jnp.asarray(phi, pose.dtype)
        phi_dot = kinematics.inverse(params, v_body)
        batch = jnp.broadcast_shapes(pose.shape[:-1], phi.shape[:-1], phi_dot.shape[:-1])
        return cls(jnp.broadcast_to(pose, batch + (3,)), jnp.broadcast_to(phi, batch + (4,)),
                   jnp.broadcast_to(phi_dot, batch + (4,)))

    @classmethod
    def from_world(cls, params: RobotParams, pose, v_world, phi=None) -> "State":
        """A state from the pose and the world velocity ``[x_dot, y_dot, beta_dot]``."""
        pose = jnp.asarray(pose)
        v_world = jnp.asarray(v_world, dtype=pose.dtype)
        v_body = jnp.moveaxis(kinematics.world_to_body(pose[..., 2], jnp.moveaxis(v_world, -1, 0)), 0, -1)
        return cls.from_body(params, pose, v_body, phi)


class Trajectory(NamedTuple):
    """A rollout's result: each field has a leading time axis of length ``n + 1``
    (the initial state and the state after each of the ``n`` steps).

    Attributes:
        t: (n+1,) times [s].
        pose: (n+1, 3) ``[x, y, beta]`` [m, m, rad].
        phi: (n+1, 4) wheel angles [rad].
        phi_dot: (n+1, 4) wheel speeds [rad/s].
        v_body: (n+1, 3) body velocity ``J_od phi_dot`` [m/s, m/s, rad/s].
    """

    t: jax.Array
    pose: jax.Array
    phi: jax.Array
    phi_dot: jax.Array
    v_body: jax.Array

    @property
    def state(self) -> State:
        """The states as a batched :class:`State` (leading time axis)."""
        return State(self.pose, self.phi, self.phi_dot)

    def v_world(self) -> jax.Array:
        """(n+1, 3) world velocity ``[x_dot, y_dot, beta_dot]``."""
        return jax.vmap(kinematics.body_to_world)(self.pose[:, 2], self.v_body)
