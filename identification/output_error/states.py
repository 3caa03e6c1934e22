"""The native state vector of a segment and the output channels.

A segment's initial state is ``[phi (4), v, pose (3)]`` with ``v`` the body
velocity (3, rigid model) or the wheel speeds (4, paper model); the outputs
are ``phi (4), phi_dot (4), pose (3)``, the body-frame ``twist`` (3: ``v_x, v_y,
beta_dot``, what odometry logs) and the gyro's ``yaw_rate`` (1), in this order
(:data:`_GROUPS`).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from mecjax import kinematics

# Output channels, in this order: phi (4), phi_dot (4), pose (3), twist (3: v_x, v_y, beta_dot), yaw_rate (1).
_GROUPS = {"phi": slice(0, 4), "phi_dot": slice(4, 8), "pose": slice(8, 11), "twist": slice(11, 14),
           "yaw_rate": slice(14, 15)}


_N_OUT = 15


def _n_state(model: str) -> int:
    """Size of the native initial-state vector: ``[phi (4), v (3 rigid: v_body; 4 paper: phi_dot), pose (3)]``."""
    return 10 if model == "rigid" else 11


def _state_slices(model: str):
    nv = 3 if model == "rigid" else 4
    return slice(0, 4), slice(4, 4 + nv), slice(4 + nv, 7 + nv)


def _state_from_native(params, model, s):
    from mecjax.state import State

    sp, sv, sq = _state_slices(model)
    v = s[sv]
    phi_dot = kinematics.inverse(params, v) if model == "rigid" else v
    return State(s[sq], s[sp], phi_dot)


def _native_from(params, model, phi, phi_dot, pose):
    v = kinematics.J_od(params) @ phi_dot if model == "rigid" else phi_dot
    return jnp.concatenate([phi, v, pose])


def _additive(model):
    """The native state coordinates that enter the motion additively, and their output
    channels: the wheel angles ``phi`` and the position ``x, y``. Neither model's
    dynamics depends on them (nor does any integrator's step), so a segment's
    simulated ``phi`` and ``x, y`` move one-for-one with their initial values and
    nothing else does: their Jacobian columns are the residual weights, exactly."""
    sp, _, sq = _state_slices(model)
    return np.r_[sp.start:sp.stop, sq.start, sq.start + 1], np.r_[_GROUPS["phi"], 8, 9]
