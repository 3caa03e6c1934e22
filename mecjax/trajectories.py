"""Set trajectories: the velocity profile (4.1) and the paper's scenario (Section 5).

The paper prints neither the profile's constants nor the duration; the
defaults here (``v_ust = 0.5 m/s, c = 5 1/s, t_r = 2 s, t_h = 8 s, T = 10 s``)
are ours. Derivatives of a set trajectory come from forward-mode
differentiation (``jax.jvp``) of the analytic position, never from finite
differences.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable

import equinox as eqx
import jax
import jax.numpy as jnp

from . import dynamics, kinematics
from .controls import AbstractTimeControl
from .friction import DEFAULT_SLOPE
from .friction import resolve as resolve_sign
from .params import RobotParams


def velocity_profile(t, v_ust=0.5, c=5.0, t_r=2.0, t_h=8.0):
    """Speed of the centre S along the path [m/s], eq. (4.1):
    ``v_ust (1/(1 + exp(-c (t - t_r))) - 1/(1 + exp(-c (t - t_h))))``.

    Args:
        t: time(s) [s].
        v_ust: steady-state set speed [m/s].
        c: rate of acceleration and braking [1/s].
        t_r, t_h: mid-times of acceleration and braking [s].

    Returns:
        Speed(s) [m/s], the shape of ``t``.
    """
    return v_ust * (jax.nn.sigmoid(c * (t - t_r)) - jax.nn.sigmoid(c * (t - t_h)))


def distance_profile(t, v_ust=0.5, c=5.0, t_r=2.0, t_h=8.0):
    """Distance travelled along the path since ``t = 0`` [m]: the integral of (4.1),
    ``v_ust/c [softplus(c (t - t_r)) - softplus(c (t - t_h))]`` minus its value at 0.

    Args:
        t: time(s) [s].
        v_ust, c, t_r, t_h: as in :func:`velocity_profile`.

    Returns:
        Distance(s) [m], the shape of ``t``.
    """

    def antiderivative(s):
        return v_ust / c * (jax.nn.softplus(c * (s - t_r)) - jax.nn.softplus(c * (s - t_h)))

    return antiderivative(t) - antiderivative(jnp.zeros_like(t))


@dataclasses.dataclass(frozen=True)
class StraightLine:
    """The paper's Section 5 scenario: S moves on a straight line at angle ``alpha``
    to the world x axis with speed (4.1), the heading held at ``beta0``.

    Starts at the origin (5.1); since (4.1) is not exactly zero at ``t = 0``,
    the initial velocity is the profile's own (about 2.3e-5 m/s by default).

    Attributes:
        alpha: direction of the path [rad] (paper: pi/6).
        beta0: constant heading [rad] (paper: -pi/4).
        v_ust, c, t_r, t_h: profile (4.1) [m/s, 1/s, s, s].
        T: duration [s].
    """

    alpha: float = math.pi / 6
    beta0: float = -math.pi / 4
    v_ust: float = 0.5
    c: float = 5.0
    t_r: float = 2.0
    t_h: float = 8.0
    T: float = 10.0

    def pose(self, t):
        """Set pose ``[x, y, beta]`` (3,) at time ``t`` [s]."""
        s = distance_profile(t, self.v_ust, self.c, self.t_r, self.t_h)
        return jnp.stack(
            [s * math.cos(self.alpha), s * math.sin(self.alpha), jnp.full_like(s, self.beta0)]
        )


def pose_derivatives(pose_fn: Callable, t):
    """``(pose, pose_dot, pose_ddot)`` (each (3,)) of a set trajectory at time ``t``,
    by nested ``jax.jvp``.

    Args:
        pose_fn: ``pose(t) -> (3,)`` ``[x, y, beta]`` [m, m, rad] of a scalar time.
        t: scalar time [s].

    Returns:
        The pose [m, m, rad], its velocity [m/s, m/s, rad/s] and its
        acceleration [m/s^2, m/s^2, rad/s^2] in the world frame.
    """
    t = jnp.asarray(t)
    one = jnp.ones_like(t)

    def vel(s):
        return jax.jvp(pose_fn, (s,), (one,))

    (pose, pose_dot), (_, pose_ddot) = jax.jvp(vel, (t,), (one,))
    return pose, pose_dot, pose_ddot


def wheel_motion(params: RobotParams, pose_fn: Callable, t):
    """Inverse kinematics along a set trajectory at time ``t``.

    Args:
        params: robot parameters.
        pose_fn: ``pose(t) -> (3,)`` set ``[x, y, beta]`` [m, m, rad].
        t: scalar time [s].

    Returns:
        ``(phi_dot, phi_ddot)`` (each (4,)) [rad/s, rad/s^2]: wheel speeds from
        (3.31)-(3.32) and (2.5)-(2.8), and their time derivative (by ``jvp``).
    """

    def phi_dot_at(s):
        _, pose_dot = jax.jvp(pose_fn, (s,), (jnp.ones_like(s),))
        pose = pose_fn(s)
        return kinematics.inverse(params, kinematics.world_to_body(pose[2], pose_dot))

    t = jnp.asarray(t)
    return jax.jvp(phi_dot_at, (t,), (jnp.ones_like(t),))


def _function_key(fn):
    """``fn`` itself, or for a bound method of a hashable object (e.g.
    ``StraightLine().pose``) the pair (object, function), which compares by the
    object's value rather than its identity."""
    owner = getattr(fn, "__self__", None)
    if owner is not None:
        try:
            hash(owner)
        except TypeError:
            return fn
        return owner, fn.__func__
    return fn


class _PoseFunction:
    """A set trajectory's ``pose(t)``, compared by :func:`_function_key` (by the owner's value for a
    bound method of a frozen dataclass): the static part of :class:`SetTorques`."""

    def __init__(self, fn):
        self.fn = fn
        self._key = _function_key(fn)

    def __call__(self, t):
        return self.fn(t)

    def __eq__(self, other):
        return isinstance(other, _PoseFunction) and self._key == other._key

    def __hash__(self):
        return hash(self._key)


class SetTorques(AbstractTimeControl):
    """The torque history ``tau(t) -> (4,)`` [N m] that drives a set trajectory
    (see :func:`set_torques`): a pytree control whose robot parameters and slope
    are traced data, so new parameter values reuse :func:`mecjax.rollout`'s
    compilation (the set trajectory, model and sign are static).

    Attributes:
        params, pose_fn, model, sign, slope: as given to :func:`set_torques`.
    """

    params: RobotParams
    pose: _PoseFunction = eqx.field(static=True)
    model: str = eqx.field(static=True, default="rigid")
    sign: str = eqx.field(static=True, default="smooth")
    slope: Any = DEFAULT_SLOPE

    def __init__(self, params: RobotParams, pose_fn: Callable, model="rigid", sign="smooth", slope=DEFAULT_SLOPE):
        self.params = params
        self.pose = pose_fn if isinstance(pose_fn, _PoseFunction) else _PoseFunction(pose_fn)
        self.model = model
        # a sign law's own slope becomes traced data, the law its static alias
        self.sign, self.slope = resolve_sign(sign, slope)

    @property
    def pose_fn(self) -> Callable:
        """The set trajectory ``pose(t) -> (3,)`` [m, m, rad] as given."""
        return self.pose.fn

    def __call__(self, t):
        phi_dot, phi_ddot = wheel_motion(self.params, self.pose.fn, t)
        return dynamics.inverse_dynamics(
            self.params, phi_dot, phi_ddot, model=self.model, sign=self.sign, slope=self.slope
        )


def set_torques(params: RobotParams, pose_fn: Callable, model="rigid", sign="smooth", slope=DEFAULT_SLOPE):
    """The torque history ``tau(t) -> (4,)`` [N m] that drives the set trajectory:
    inverse kinematics then inverse dynamics (3.28) (or the rigid model's).

    Args:
        params: robot parameters.
        pose_fn: ``pose(t) -> (3,)`` set ``[x, y, beta]`` [m, m, rad] (a
            hashable callable, e.g. ``StraightLine().pose``).
        model: ``"rigid"`` (minimum-norm torques, the default) or ``"paper"``.
        sign, slope: the sign function of the rolling friction: ``"smooth"``
            or ``"exact"``, or a sign law (``friction.SmoothSign(slope)``,
            ``friction.ExactSign()``, your own :class:`~mecjax.friction.AbstractSign`),
            and the smooth sign's slope [s/rad].

    Returns:
        A :class:`SetTorques`: a function of a scalar time [s] returning (4,)
        torques [N m]; pass it to :func:`mecjax.rollout` with ``n_steps``.
        The parameters are traced data: robots of the same shapes, on the same
        set trajectory, share one compilation of the rollout.
    """
    return SetTorques(params, pose_fn, model, sign, slope)
