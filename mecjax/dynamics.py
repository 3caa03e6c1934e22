"""Dynamics of the robot, with the model chosen by one argument.

``model="paper"`` is the paper's wheel-space model (3.26)-(3.30);
``model="rigid"`` is the rigid-body model with nonholonomic rolling
constraints (see :mod:`mecjax.models.rigid`), the default. Every function takes one
robot's arrays; batch with ``jax.vmap``. The friction sign is smooth (4.2)
by default, exact with ``sign="exact"``.

Torques along ``n = [1, 1, -1, -1]`` (``J^T n = 0``) move nothing without
slip. In the paper's model they spin the wheels against each other with the
platform still (``M n = I_k n``); in the rigid model they have no effect at
all, and :func:`inverse_dynamics` returns the minimum-norm torques (no
component along ``n``); :func:`null_space_component` reads that component
off any torque vector.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .friction import DEFAULT_SLOPE, rolling_friction_moment
from .friction import resolve as resolve_sign
from .kinematics import null_space_direction
from .losses import loss_moments
from .models import MODULES
from .models.paper import mass_matrix_inverse
from .params import RobotParams, check_model

__all__ = [
    "mass_matrix",
    "mass_matrix_inverse",
    "inverse_dynamics",
    "forward_dynamics",
    "body_acceleration",
    "platform_acceleration_world",
    "kinetic_energy",
    "power",
    "null_space_component",
    "rolling_friction_moment",
]


def _model(model: str):
    return MODULES[check_model(model)]


def mass_matrix(params: RobotParams, model: str = "rigid") -> jax.Array:
    """The model's mass matrix.

    ``model="paper"``: the wheel-space ``M`` (4, 4) [kg m^2] of eq. (3.27).
    ``model="rigid"``: the body-space ``diag(m_e, m_e, I_e)`` (3, 3) = ``J^T M J``.

    Args:
        params: robot parameters.
        model: ``"rigid"`` (the default) or ``"paper"``, or ``models.Rigid()`` / ``models.Paper()``.

    Returns:
        (4, 4) [kg m^2] for ``"paper"``; (3, 3) [kg, kg, kg m^2 on the diagonal] for ``"rigid"``.
    """
    return _model(model).mass_matrix(params)


def inverse_dynamics(
    params: RobotParams,
    phi_dot: jax.Array,
    phi_ddot: jax.Array,
    model: str = "rigid",
    sign: str = "smooth",
    slope=DEFAULT_SLOPE,
    null_space=0.0,
) -> jax.Array:
    """Driving torques (4,) [N m] from wheel speeds and accelerations.

    ``model="paper"``: eq. (3.28), ``tau = M phi_ddot + N f sgn(phi_dot)``.
    ``model="rigid"``: the minimum-norm torques of the rigid-body model for
    the body motion ``V = J_od phi_dot``, ``dV/dt = J_od phi_ddot``, plus
    ``null_space * n`` (any value gives the same motion).

    Args:
        params: robot parameters.
        phi_dot: (4,) wheel speeds [rad/s].
        phi_ddot: (4,) wheel accelerations [rad/s^2].
        model: ``"rigid"`` (the default) or ``"paper"``, or ``models.Rigid()`` / ``models.Paper()``.
        sign: ``"smooth"`` (4.2, default) or ``"exact"``, or a sign law
            (``friction.SmoothSign(slope)``, ``friction.ExactSign()``, or your
            own :class:`~mecjax.friction.AbstractSign`).
        slope: slope of the smooth sign [s/rad] (paper: 10); a ``SmoothSign``'s own slope replaces it.
        null_space: rigid model only: the coefficient of ``n`` to add [N m].

    Returns:
        (4,) driving torques ``tau`` [N m].
    """
    sign, slope = resolve_sign(sign, slope)
    if model == "paper":
        if not (isinstance(null_space, (int, float)) and null_space == 0):
            raise ValueError("null_space is a choice of the rigid model only; the paper's (3.28) is unique")
        return _model(model).inverse_dynamics(params, phi_dot, phi_ddot, sign, slope)
    return _model(model).inverse_dynamics(params, phi_dot, phi_ddot, sign, slope, null_space)


def forward_dynamics(
    params: RobotParams,
    phi_dot: jax.Array,
    tau: jax.Array,
    model: str = "rigid",
    sign: str = "smooth",
    slope=DEFAULT_SLOPE,
) -> jax.Array:
    """Wheel accelerations (4,) [rad/s^2] from wheel speeds and torques.

    ``model="paper"``: eq. (3.29), ``M^-1 Q`` with the closed form (3.30).
    ``model="rigid"``: ``J dV/dt`` with ``V = J_od phi_dot`` (no slip).

    Args:
        params: robot parameters.
        phi_dot: (4,) wheel speeds [rad/s].
        tau: (4,) driving torques [N m].
        model, sign, slope: as in :func:`inverse_dynamics`.

    Returns:
        (4,) wheel accelerations ``phi_ddot`` [rad/s^2].
    """
    sign, slope = resolve_sign(sign, slope)
    return _model(model).forward_dynamics(params, phi_dot, tau, sign, slope)


def body_acceleration(params, v_body, tau, model="rigid", sign="smooth", slope=DEFAULT_SLOPE):
    """``d/dt [v_x, v_y, beta_dot]`` (3,) in the platform frame.

    ``model="paper"``: (3.40)-(3.42) read in the body frame (no Coriolis term);
    ``model="rigid"``: with ``m_pc beta_dot x v``.

    Args:
        params: robot parameters.
        v_body: (3,) ``[v_x, v_y, beta_dot]`` [m/s, m/s, rad/s].
        tau: (4,) driving torques [N m].
        model, sign, slope: as in :func:`inverse_dynamics`.

    Returns:
        (3,) ``[dv_x/dt, dv_y/dt, beta_ddot]`` [m/s^2, m/s^2, rad/s^2].
    """
    sign, slope = resolve_sign(sign, slope)
    return _model(model).body_acceleration(params, v_body, tau, sign, slope)


def platform_acceleration_world(params, beta, v_world, tau, model="rigid", sign="smooth", slope=DEFAULT_SLOPE):
    """World-frame platform acceleration ``[x_ddot, y_ddot, beta_ddot]`` (3,).

    ``model="paper"``: eqs. (3.48)-(3.50) solved for the accelerations.

    Args:
        beta: heading [rad].
        v_world: (3,) ``[x_dot, y_dot, beta_dot]`` [m/s, m/s, rad/s].
        tau: (4,) torques [N m].
        model, sign, slope: as in :func:`inverse_dynamics`.

    Returns:
        (3,) ``[x_ddot, y_ddot, beta_ddot]`` [m/s^2, m/s^2, rad/s^2].
    """
    sign, slope = resolve_sign(sign, slope)
    return _model(model).platform_acceleration_world(params, beta, v_world, tau, sign, slope)


def kinetic_energy(params, phi_dot, model="rigid"):
    """Kinetic energy [J] of the robot at wheel speeds ``phi_dot`` (4,).

    ``model="paper"``: ``1/2 phi_dot^T M phi_dot`` (3.6)/(3.13);
    ``model="rigid"``: ``1/2 m_pc |v|^2 + 1/2 I_pc beta_dot^2 + 1/2 I_k |J V|^2``.
    The two agree when ``phi_dot`` satisfies no slip.

    Args:
        params: robot parameters.
        phi_dot: (4,) wheel speeds [rad/s].
        model: ``"rigid"`` (the default) or ``"paper"``, or ``models.Rigid()`` / ``models.Paper()``.

    Returns:
        Scalar kinetic energy [J].
    """
    return _model(model).kinetic_energy(params, phi_dot)


def power(params, phi_dot, tau, sign="smooth", slope=DEFAULT_SLOPE):
    """``(driving power, friction power)`` [W]: ``tau . phi_dot`` and
    ``(N f sgn(phi_dot) + tau_loss) . phi_dot`` (the latter >= 0, dissipated; ``tau_loss``
    the losses of ``params.losses``, :func:`mecjax.losses.loss_moments`, none when ``None``).

    Args:
        params: robot parameters.
        phi_dot: (4,) wheel speeds [rad/s].
        tau: (4,) driving torques [N m].
        sign, slope: the sign function of the rolling friction, as in :func:`inverse_dynamics`.

    Returns:
        A pair of scalars [W].
    """
    sign, slope = resolve_sign(sign, slope)
    moments = rolling_friction_moment(params, phi_dot, sign, slope)
    if params.losses is not None:
        moments = moments + loss_moments(params, phi_dot, sign, slope)
    return tau @ phi_dot, moments @ phi_dot


def null_space_component(tau: jax.Array) -> jax.Array:
    """The coefficient ``lambda`` of ``n = [1, 1, -1, -1]`` in ``tau = tau_range + lambda n``.

    ``lambda = n . tau / 4`` [N m]; ``tau - lambda n`` has no component along ``n``.

    Args:
        tau: (..., 4) torques [N m].

    Returns:
        (...,) the coefficients ``lambda`` [N m].
    """
    n = null_space_direction(dtype=jnp.result_type(tau))
    return jnp.asarray(tau) @ n / 4.0
