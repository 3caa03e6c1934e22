"""Time integration of either model over ``jax.lax.scan``."""

from __future__ import annotations

import functools
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import dynamics, integrators, kinematics
from .friction import DEFAULT_SLOPE, SIGNS
from .params import RobotParams, check_for_model
from .state import State, Trajectory

HOLDS = ("zoh", "linear")


class _System(NamedTuple):
    """Both models as a second-order system: ``q = (pose, phi)``, ``v = phi_dot``."""

    params: RobotParams
    model: str
    sign: str
    slope: object

    def qdot(self, q, v):
        pose, _ = q
        v_body = kinematics.forward(self.params, v)
        return kinematics.body_to_world(pose[2], v_body), v

    def vdot(self, t, q, v, tau):
        return dynamics.forward_dynamics(self.params, v, tau, self.model, self.sign, self.slope)


def _check_array_input(torques, hold):
    shape = np.shape(torques)
    if len(shape) != 2 or shape[1] != 4:
        raise ValueError(f"torques must have shape (N, 4) [N m], got {shape}")
    need = 2 if hold == "linear" else 1
    if shape[0] < need:
        raise ValueError(f"torques needs at least {need} row(s) for hold={hold!r}, got {shape[0]}")
    if not isinstance(torques, jax.core.Tracer):
        arr = np.asarray(torques)
        bad = ~np.isfinite(arr)
        if bad.any():
            row, col = np.argwhere(bad)[0]
            raise ValueError(
                f"torques must be finite: row {row}, wheel {col + 1} is {arr[row, col]}"
            )


def _check_state(state0):
    if not isinstance(state0, State):
        raise TypeError(f"state0 must be a mecjax.State, got {type(state0).__name__}")
    for name, n in (("pose", 3), ("phi", 4), ("phi_dot", 4)):
        shape = np.shape(getattr(state0, name))
        if shape != (n,):
            raise ValueError(
                f"state0.{name} must have shape ({n},) for one robot (vmap for a batch), got {shape}"
            )


def _check_dt(dt):
    if isinstance(dt, jax.core.Tracer):
        return
    if np.ndim(dt) != 0 or not np.isfinite(dt) or dt <= 0:
        raise ValueError(f"dt must be a positive finite number of seconds, got {dt!r}")


def rollout(
    params: RobotParams,
    state0: State,
    torques,
    dt,
    *,
    model: str = "paper",
    method: str = "rk4",
    hold: str = "zoh",
    t0=0.0,
    n_steps: int | None = None,
    sign: str = "smooth",
    slope=DEFAULT_SLOPE,
    checkpoint_every: int | None = None,
    save_every: int = 1,
) -> Trajectory:
    """Simulate one robot from ``state0`` under the given wheel torques.

    Args:
        params: :class:`~mecjax.RobotParams` of one robot (``vmap`` for a batch).
        state0: initial :class:`~mecjax.State`.
        torques: either an ``(N, 4)`` array of torque samples [N m] taken at
            ``t0 + k dt``, or a function ``tau(t) -> (4,)`` evaluated at the
            integrator's stage times (then ``n_steps`` is required).
        dt: step [s].
        model: ``"paper"`` (eqs. 3.26-3.30) or ``"rigid"`` (rigid-body model).
        method: ``"rk4"`` (order 4), ``"semi_implicit_euler"`` or ``"euler"`` (order 1).
        hold: how an array of samples is held between samples:
            ``"zoh"`` (zero-order hold: ``tau_k`` over ``[t_k, t_k+1)``, what a
            motor controller applies and what logs record; ``N`` samples give
            ``N`` steps), or ``"linear"`` (interpolation between ``tau_k`` and
            ``tau_k+1``; ``N`` samples give ``N - 1`` steps). With a smooth torque
            history, ``"zoh"`` limits any method to first order, ``"linear"`` to
            second; a function keeps RK4 at fourth order. Ignored for a function.
        t0: initial time [s].
        n_steps: number of steps, for a torque function.
        sign: ``"smooth"`` (4.2) or ``"exact"`` sign in the rolling friction.
        slope: slope of the smooth sign [s/rad].
        checkpoint_every: if given, rematerialise the scan in chunks of this
            many steps (``jax.checkpoint``): reverse-mode memory then grows
            with ``n / checkpoint_every + checkpoint_every`` instead of ``n``,
            at the cost of one more forward pass.
        save_every: keep every ``save_every``-th state only (it must divide
            the number of steps ``n``); ``save_every=n`` keeps the initial and
            the final state, so a large batch does not materialise its
            trajectories. The integration itself is unchanged.

    Returns:
        :class:`~mecjax.Trajectory` with ``n // save_every + 1`` samples (the
        initial state first; ``n + 1`` by default) at ``t0 + j save_every dt``.

    Examples:
        >>> import jax.numpy as jnp, mecjax
        >>> p = mecjax.RobotParams.paper()
        >>> tau = jnp.full((1000, 4), 0.05)
        >>> traj = mecjax.rollout(p, mecjax.State.zeros(), tau, 1e-3)
        >>> traj.pose.shape
        (1001, 3)
    """
    integrator = integrators.get(method)
    check_for_model(params, model)
    if sign not in SIGNS:
        raise ValueError(f"sign must be one of {SIGNS}, got {sign!r}")
    _check_state(state0)
    _check_dt(dt)
    if checkpoint_every is not None and (int(checkpoint_every) != checkpoint_every or checkpoint_every < 1):
        raise ValueError(f"checkpoint_every must be a positive integer, got {checkpoint_every!r}")
    if int(save_every) != save_every or save_every < 1:
        raise ValueError(f"save_every must be a positive integer, got {save_every!r}")
    save_every = int(save_every)
    if callable(torques):
        if n_steps is None or int(n_steps) != n_steps or n_steps < 1:
            raise ValueError("n_steps (a positive integer) is required when torques is a function")
        _check_save_every(save_every, int(n_steps))
        return _rollout_function(
            params, state0, dt, t0, torques, int(n_steps), model, integrator.name, sign, slope, checkpoint_every,
            save_every,
        )
    if hold not in HOLDS:
        raise ValueError(f"hold must be one of {HOLDS}, got {hold!r}")
    _check_array_input(torques, hold)
    _check_save_every(save_every, np.shape(torques)[0] - (1 if hold == "linear" else 0))
    return _rollout_samples(
        params, state0, jnp.asarray(torques), dt, t0, model, integrator.name, hold, sign, slope, checkpoint_every,
        save_every,
    )


def _check_save_every(save_every, n):
    if n % save_every:
        raise ValueError(f"save_every must divide the number of steps n = {n}, got {save_every}")


def _scan(step, carry, xs, checkpoint_every):
    """``lax.scan`` of ``step``, optionally checkpointed in chunks (nested scans)."""
    if checkpoint_every is None:
        return jax.lax.scan(step, carry, xs)
    n = jax.tree_util.tree_leaves(xs)[0].shape[0]
    k = min(checkpoint_every, n)
    n_chunks, rest = divmod(n, k)
    head = jax.tree_util.tree_map(lambda x: x[: n_chunks * k].reshape((n_chunks, k) + x.shape[1:]), xs)

    @jax.checkpoint
    def chunk(c, xs_chunk):
        return jax.lax.scan(step, c, xs_chunk)

    carry, ys = jax.lax.scan(chunk, carry, head)
    ys = jax.tree_util.tree_map(lambda y: y.reshape((n_chunks * k,) + y.shape[2:]), ys)
    if rest:
        tail = jax.tree_util.tree_map(lambda x: x[n_chunks * k :], xs)
        carry, ys_tail = jax.lax.scan(step, carry, tail)
        ys = jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a, b]), ys, ys_tail)
    return carry, ys


def _scan_saving_every(step, carry, xs, save_every, checkpoint_every):
    """Scan ``step`` over blocks of ``save_every`` steps, keeping each block's last carry.

    Checkpointing acts across blocks (``checkpoint_every // save_every`` blocks
    per chunk) when ``checkpoint_every >= save_every``, else inside each block.
    """
    n = jax.tree_util.tree_leaves(xs)[0].shape[0]
    blocks = jax.tree_util.tree_map(lambda x: x.reshape((n // save_every, save_every) + x.shape[1:]), xs)
    inner = checkpoint_every if checkpoint_every is not None and checkpoint_every < save_every else None
    outer = None if checkpoint_every is None or inner is not None else checkpoint_every // save_every

    def no_output(c, x):
        return step(c, x)[0], None

    def block(c, xb):
        c, _ = _scan(no_output, c, xb, inner)
        return c, c

    return _scan(block, carry, blocks, outer)


def _integrate(params, state0, dt, t0, n, inputs, input_at, model, method, sign, slope, checkpoint_every, save_every=1):
    system = _System(params, model, sign, slope)
    step_fn = integrators.get(method).step
    dtype = jnp.result_type(state0.pose, state0.phi_dot)
    dt = jnp.asarray(dt, dtype)
    t0 = jnp.asarray(t0, dtype)
    ks = jnp.arange(n)

    def step(carry, x):
        q, v = carry
        k, u_k = x
        t = t0 + k.astype(dtype) * dt
        q, v = step_fn(system, t, q, v, dt, functools.partial(input_at, t, dt, u_k))
        return (q, v), (q, v)

    q0 = (state0.pose, state0.phi)
    if save_every == 1:
        _, (qs, vs) = _scan(step, (q0, state0.phi_dot), (ks, inputs), checkpoint_every)
    else:
        _, (qs, vs) = _scan_saving_every(step, (q0, state0.phi_dot), (ks, inputs), save_every, checkpoint_every)
    pose = jnp.concatenate([state0.pose[None], qs[0]])
    phi = jnp.concatenate([state0.phi[None], qs[1]])
    phi_dot = jnp.concatenate([state0.phi_dot[None], vs])
    t = t0 + jnp.arange(n // save_every + 1, dtype=dtype) * (save_every * dt)
    v_body = jax.vmap(lambda w: kinematics.forward(params, w))(phi_dot)
    return Trajectory(t, pose, phi, phi_dot, v_body)


@functools.partial(jax.jit, static_argnames=("model", "method", "hold", "sign", "checkpoint_every", "save_every"))
def _rollout_samples(params, state0, torques, dt, t0, model, method, hold, sign, slope, checkpoint_every, save_every=1):
    if hold == "zoh":
        inputs = torques

        def input_at(t, dt, u_k, c):
            return u_k

    else:
        inputs = (torques[:-1], torques[1:])

        def input_at(t, dt, u_k, c):
            a, b = u_k
            return a + c * (b - a)

    n = torques.shape[0] - (1 if hold == "linear" else 0)
    return _integrate(
        params, state0, dt, t0, n, inputs, input_at, model, method, sign, slope, checkpoint_every, save_every
    )


@functools.partial(jax.jit, static_argnames=("fn", "n", "model", "method", "sign", "checkpoint_every", "save_every"))
def _rollout_function(params, state0, dt, t0, fn, n, model, method, sign, slope, checkpoint_every, save_every=1):
    def input_at(t, dt, u_k, c):
        return fn(t + c * dt)

    return _integrate(
        params, state0, dt, t0, n, None, input_at, model, method, sign, slope, checkpoint_every, save_every
    )
