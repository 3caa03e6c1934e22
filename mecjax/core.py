"""The model as a JAX user expects it: the vector field ``f(t, y, args)`` and one step.

:func:`vector_field` is the right-hand side of the state's differential
equation, in the signature of a diffrax ``ODETerm`` (``diffrax.ODETerm(
mecjax.core.vector_field)``), so any ODE solver can integrate the robot;
:func:`step` is one step of a fixed-step method, for controllers and learning
code that drive the simulation a step at a time. Both are for one robot
(``jax.vmap`` for a batch) and take the same controls as
:func:`mecjax.rollout` (see :mod:`mecjax.controls`), except torque samples,
which need a step index: give a :class:`~mecjax.controls.CubicSpline` or a
(4,) torque held over the step instead.

Examples:
    >>> import diffrax, jax.numpy as jnp, mecjax
    >>> from mecjax import core
    >>> args = core.Args(mecjax.RobotParams.paper(), lambda t: jnp.full(4, 0.05))
    >>> sol = diffrax.diffeqsolve(diffrax.ODETerm(core.vector_field), diffrax.Tsit5(), 0.0, 1.0, 1e-2,
    ...                           mecjax.State.zeros(), args)
    >>> sol.ys.pose.shape
    (1, 3)
"""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from . import controls, integrators, kinematics
from .friction import DEFAULT_SLOPE
from .friction import resolve as resolve_sign
from .models import MODULES, name_of, rigid
from .fixed_step import _System, _check_state
from .params import RobotParams, check_for_model, with_losses
from .state import State

__all__ = ["Args", "step", "vector_field"]


class Args(eqx.Module):
    """The ``args`` of :func:`vector_field`: the robot, its control and the model's choices.

    Attributes:
        params: :class:`~mecjax.RobotParams` of one robot.
        control: a function of time ``tau(t) -> (4,)`` [N m], a feedback
            control (:class:`~mecjax.controls.AbstractFeedback`, evaluated at
            every evaluation of the vector field), or a (4,) constant torque.
        model: ``"rigid"`` (default) or ``"paper"``.
        sign: ``"smooth"`` (4.2) or ``"exact"``.
        slope: slope of the smooth sign [s/rad].
    """

    params: RobotParams
    control: Any
    model: str = eqx.field(static=True, default="rigid")
    sign: str = eqx.field(static=True, default="smooth")
    slope: Any = DEFAULT_SLOPE


def _torque(control, t, state, dtype):
    if isinstance(control, controls.Samples):
        raise TypeError("torque samples need a step index: use mecjax.rollout, or give a controls.CubicSpline, "
                        "a function of time, or a (4,) torque held over the step")
    if isinstance(control, controls.AbstractFeedback):
        tau = control(t, state)
    elif callable(control):
        tau = control(t)
    else:
        tau = control
    tau = jnp.asarray(tau, dtype)
    if tau.shape != (4,):
        raise ValueError(f"the control must give (4,) torques [N m] for one robot, got shape {tau.shape}")
    return tau


def _one_robot(params, state, what):
    if not isinstance(params, RobotParams):
        raise TypeError(f"{what}: params must be a mecjax.RobotParams, got {type(params).__name__}")
    shapes = {np.shape(x) for x in jax.tree_util.tree_leaves(with_losses(params, None))}
    if params.losses is not None:
        shapes |= {np.shape(x)[:-1] for x in jax.tree_util.tree_leaves(params.losses)}
    if shapes != {()}:
        raise ValueError(f"{what} is for one robot: every RobotParams field must be a scalar (use jax.vmap for a "
                         f"batch), got field shapes {sorted(shapes)}")
    if _check_state(state) != ():
        raise ValueError(f"{what} is for one robot: the state must have pose (3,), phi (4,), phi_dot (4,) "
                         "(use jax.vmap for a batch)")


def vector_field(t, y: State, args) -> State:
    """The time derivative of the state: ``d/dt (pose, phi, phi_dot)``.

    ``d pose/dt`` is the body velocity ``J_od phi_dot`` (2.9) turned into the
    world frame, ``d phi/dt = phi_dot``, and ``d phi_dot/dt`` the model's
    forward dynamics (the paper's (3.29), or the rigid-body model) under the
    control's torque at ``(t, y)``.

    Args:
        t: time [s] (scalar).
        y: :class:`~mecjax.State` of one robot.
        args: :class:`Args`, or a tuple ``(params, control)`` (the rigid model,
            smooth sign with the paper's slope).

    Returns:
        :class:`~mecjax.State` of the derivatives: ``pose`` (3,) [m/s, m/s,
        rad/s] in the world frame, ``phi`` (4,) [rad/s], ``phi_dot`` (4,) [rad/s^2].
    """
    if not isinstance(args, Args):
        args = Args(*args)
    model = name_of(args.model)
    check_for_model(args.params, model)
    sign, slope = resolve_sign(args.sign, args.slope)
    _one_robot(args.params, y, "vector_field")
    module = MODULES[model]
    dtype = jnp.result_type(y.pose, y.phi_dot)
    tau = _torque(args.control, t, y, dtype)
    c = module.coefficients(args.params)
    rolling = rigid.project(y.phi_dot) if model == "rigid" else y.phi_dot  # the rigid model reads V only
    phi_ddot = module.wheel_acceleration(c, rolling, tau, sign, slope)
    v_body = kinematics.body_velocity(c.k, c.k_beta, y.phi_dot, c.k_y)
    pose_dot = kinematics.body_to_world(y.pose[2], v_body)
    return State(pose_dot.astype(dtype), jnp.asarray(y.phi_dot, dtype), phi_ddot.astype(dtype))


def step(params: RobotParams, state: State, control, t, dt, *, model: str = "rigid", method: str = "rk4",
         sign: str = "smooth", slope=DEFAULT_SLOPE) -> State:
    """One step of a fixed-step method from ``state`` at ``t`` to ``t + dt``.

    The same stages as a step of :func:`mecjax.rollout`: ``n`` calls of a
    one-stage method reproduce an ``n``-step rollout to rounding; for RK4 the
    rollout carries the heading's rotation ``(cos, sin)`` across steps while a
    step starts it from ``beta``, so they differ by RK4's local error.

    Args:
        params: :class:`~mecjax.RobotParams` of one robot (``jax.vmap`` for a batch).
        state: :class:`~mecjax.State` at ``t``.
        control: a (4,) torque [N m] held over the step; a function of time
            ``tau(t)`` (evaluated at the stage times); or a feedback control,
            evaluated at the stage times (``at="stages"``) or at ``(t, state)``
            and held (``at="step"``).
        t: time at the step's start [s].
        dt: step [s].
        model: ``"rigid"`` (default) or ``"paper"``.
        method: ``"rk4"``, ``"semi_implicit_euler"`` or ``"euler"``.
        sign, slope: the friction sign, as in :func:`mecjax.rollout`.

    Returns:
        :class:`~mecjax.State` at ``t + dt``.
    """
    integrator = integrators.get(method)
    model = name_of(model)
    check_for_model(params, model)
    sign, slope = resolve_sign(sign, slope)
    _one_robot(params, state, "step")
    module = MODULES[model]
    dtype = jnp.result_type(state.pose, state.phi_dot)
    t = jnp.asarray(t, dtype)
    dt = jnp.asarray(dt, dtype)
    carry_rotation = integrator.stages > 1
    feedback = None
    if isinstance(control, controls.AbstractFeedback) and getattr(control, "at", "stages") == "stages":
        def feedback(s, pose, phi, phi_dot):
            return _torque(control, s, State(pose, phi, phi_dot), dtype)

        u = lambda c: None  # noqa: E731 (the system evaluates the policy at each stage)
    elif isinstance(control, controls.AbstractFeedback):
        held = _torque(control, t, state, dtype)
        u = lambda c: held  # noqa: E731
    elif callable(control) and not isinstance(control, controls.Samples):
        u = lambda c: _torque(control, t + c * dt, state, dtype)  # noqa: E731
    else:
        held = _torque(control, t, state, dtype)
        u = lambda c: held  # noqa: E731
    system = _System(module.coefficients(params), module.wheel_acceleration, sign, slope, carry_rotation, feedback)
    pose, phi, phi_dot = (jnp.asarray(x, dtype) for x in state)
    off = phi_dot - rigid.project(phi_dot) if model == "rigid" else jnp.zeros_like(phi_dot)  # as in rollout
    q = (pose, jnp.stack([jnp.cos(pose[2]), jnp.sin(pose[2])]), phi) if carry_rotation else (pose, phi)
    q, v = integrator.step(system, t, q, phi_dot - off, dt, u)
    return State(q[0], q[-1] + off * dt, v + off)


