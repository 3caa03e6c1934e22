"""Pieces both models share: the generalised forces and the body-space inertia."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .. import losses as _losses
from ..friction import DEFAULT_SLOPE
from ..friction import sign as sign_function
from ..params import RobotParams


def wheel_forces(params: RobotParams, phi_dot, tau, sign="smooth", slope=DEFAULT_SLOPE) -> jax.Array:
    """Generalised forces of the wheel coordinates ``Q_i = tau_i - N f sgn(phi_dot_i) - tau_loss,i``
    (4,) [N m], eqs. (3.20)-(3.23) with (3.39) and (3.47), and the losses of
    ``params.losses`` (:func:`mecjax.losses.loss_moments`: ``tau_loss = tau_c
    sgn(phi_dot) + b phi_dot + J_od^T D J_od phi_dot``; none when ``None``).

    Args:
        params: robot parameters (a single robot; ``vmap`` for a batch).
        phi_dot: (4,) wheel speeds [rad/s].
        tau: (4,) driving torques [N m].
        sign, slope: the friction sign, ``"smooth"`` (4.2, with ``slope`` [s/rad]) or ``"exact"``.

    Returns:
        (4,) ``Q`` [N m].
    """
    Q = friction_reduced_torques(params.N * params.f, phi_dot, tau, sign, slope)
    if params.losses is None:
        return Q
    return Q - _losses.loss_moments(params, phi_dot, sign, slope)


def reduced_torques(c, phi_dot, tau, sign="smooth", slope=DEFAULT_SLOPE) -> jax.Array:
    """``Q = tau - N f sgn(phi_dot) - tau_loss`` (4, ...) [N m] from a model's coefficients, component-first.

    Args:
        c: a model's ``Coefficients`` (fields ``friction``, ``k``, ``k_beta``, ``k_y``, ``tau_c``, ``b``, ``d``).
        phi_dot: (4, ...) wheel speeds [rad/s].
        tau: (4, ...) driving torques [N m].
        sign, slope: the friction sign, ``"smooth"`` (4.2, with ``slope`` [s/rad]) or ``"exact"``.

    Returns:
        (4, ...) ``Q`` [N m]; the losses' terms only where ``c`` has them (not ``None``).
    """
    Q = friction_reduced_torques(c.friction, phi_dot, tau, sign, slope)
    if c.tau_c is None and c.b is None and c.d is None:
        return Q
    return Q - _losses.loss_torques(c.tau_c, c.b, c.d, c.k, c.k_beta, phi_dot,
                                    lambda x: sign_function(x, sign, slope), c.k_y)


def friction_reduced_torques(friction, phi_dot, tau, sign="smooth", slope=DEFAULT_SLOPE) -> jax.Array:
    """:func:`wheel_forces` with the friction moment ``N f`` [N m] given (the models' coefficient form).

    Component-first: ``phi_dot`` and ``tau`` may be ``(4, *batch)`` with
    ``friction`` of shape ``batch``.

    Args:
        friction: ``N f`` [N m], (3.47).
        phi_dot: (4, ...) wheel speeds [rad/s].
        tau: (4, ...) driving torques [N m].
        sign, slope: the friction sign, ``"smooth"`` (4.2, with ``slope`` [s/rad]) or ``"exact"``.

    Returns:
        (4, ...) ``Q = tau - N f sgn(phi_dot)`` [N m].
    """
    return tau - friction * sign_function(phi_dot, sign, slope)


def body_mass_diagonal(params: RobotParams) -> jax.Array:
    """Diagonal of the body-space inertia ``J^T M J`` (3,):
    ``[m_pc + 4 I_k/rho^2, m_pc + 4 I_k/rho^2, I_pc + 4 I_k L^2/rho^2]``,
    the left-hand coefficients of (3.48)-(3.50) [kg, kg, kg m^2].

    With a lateral gain ``g_y`` (rigid model only) it is
    ``diag(m_pc, m_pc, I_pc) + I_k J^T J`` of the kinematics
    :func:`mecjax.kinematics.J`: ``[m_pc + 4 I_k/rho^2, m_pc + 4 I_k/(g_y rho)^2,
    I_pc + 4 I_k L_g^2/rho^2]`` (``L_g = s_x/g_y + s_y``): a wheel turn moves the
    platform sideways only ``g_y`` as far, so the wheels' spin inertia weighs
    ``1/g_y^2`` as much in the sideways mass.

    Args:
        params: robot parameters (a single robot; ``vmap`` for a batch).

    Returns:
        (3,) ``[m_e, m_ey, I_e]`` (``m_ey = m_e`` for ``g_y = 1``).
    """
    wheel = 4.0 * params.I_k / params.rho**2
    m = params.m_pc + wheel
    m_y = params.m_pc + wheel / params.lateral_gain**2
    return jnp.stack([m, m_y, params.I_pc + wheel * params.L_g**2])


def matvec(A: jax.Array, x: jax.Array) -> jax.Array:
    """``A @ x`` for a small matrix ``A`` (m, n) and vector ``x`` (n,), as a sum of columns.

    ``A[:, 0] x_0 + A[:, 1] x_1 + ...``: the same products, summed in the
    same order, as the matrix product. Written out so that, under ``vmap``
    inside a rollout's scan, XLA fuses it with the surrounding elementwise
    work instead of emitting a batched dot of tiny matrices per stage (which,
    with its layout copies, took half the step time on CPU).

    Args:
        A: (m, n) matrix (leading batch axes allowed).
        x: (n,) vector.

    Returns:
        (m,) ``A @ x``.
    """
    out = A[..., 0] * x[0]
    for j in range(1, A.shape[-1]):
        out = out + A[..., j] * x[j]
    return out
