"""The paper's model: Lagrange equations in the four wheel angles, eqs. (3.12)-(3.30).

The wheel angles are taken as independent generalised coordinates, giving
``M phi_ddot = Q`` with the constant mass matrix ``M`` (3.27). This is exact
to the paper; it lacks the velocity-product term ``m_pc beta_dot x v`` of a
turning platform (ERRATA), so it is right only while ``beta_dot * v = 0``.
Torques along ``n = [1, 1, -1, -1]`` spin the wheels against each other,
``n^T phi_ddot = n^T Q / I_k``, with the platform still (``M n = I_k n``).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from .. import kinematics
from .. import losses as _losses
from .._components import unstack
from ..friction import DEFAULT_SLOPE, rolling_friction_moment
from ..friction import sign as sign_function
from ..params import RobotParams
from ._common import body_mass_diagonal, reduced_torques, wheel_forces


def mass_matrix(params: RobotParams) -> jax.Array:
    """Mass matrix ``M`` (4, 4) [kg m^2], eq. (3.27), in terms of ``A, B, C`` (3.9)-(3.11).

    Args:
        params: robot parameters (a single robot; ``vmap`` for a batch).

    Returns:
        (4, 4) symmetric positive-definite ``M`` [kg m^2].
    """
    A, B, C = params.A, params.B, params.C
    d = A + B + C
    e = A - B
    return jnp.stack(
        [
            jnp.stack([d, -B, B, e]),
            jnp.stack([-B, d, e, B]),
            jnp.stack([B, e, d, -B]),
            jnp.stack([e, B, -B, d]),
        ]
    )


def mass_matrix_inverse(params: RobotParams) -> jax.Array:
    """Closed-form ``M^-1`` (4, 4) [1/(kg m^2)], eq. (3.30).

    Checked entry by entry against a numeric inverse: (3.30) is correct as
    printed (no typo in its entries), only the tags around it are OCR damage
    ((3.26) printed as "(3.2.2)"). Its denominators are
    ``(8AB + 2AC + 4BC + C^2) C = (2A + C)(4B + C) C`` and ``(4B + C) C``.

    Args:
        params: robot parameters (a single robot; ``vmap`` for a batch). ``I_k > 0``.

    Returns:
        (4, 4) ``M^-1`` [1/(kg m^2)].
    """
    p, q, s = _inverse_entries(params)
    return jnp.stack(
        [
            jnp.stack([p, q, -q, s]),
            jnp.stack([q, p, s, -q]),
            jnp.stack([-q, s, p, q]),
            jnp.stack([s, -q, q, p]),
        ]
    )


def _inverse_entries(params: RobotParams):
    """The three distinct entries ``p, q, s`` of ``M^-1`` (3.30):
    ``M^-1 = [[p, q, -q, s], [q, p, s, -q], [-q, s, p, q], [s, -q, q, p]]``."""
    A, B, C = params.A, params.B, params.C
    den = (8 * A * B + 2 * A * C + 4 * B * C + C**2) * C
    p = (2 * A * B + A * C + 3 * B * C + C**2) / den
    q = B / ((4 * B + C) * C)
    s = -(2 * A * B + A * C - B * C) / den
    return p, q, s


class Coefficients(NamedTuple):
    """The paper's model reduced to the constants a rollout's loop needs
    (computed once per robot by :func:`coefficients`, outside the loop).

    Attributes:
        p, q, s: the entries of ``M^-1`` (3.30) [1/(kg m^2)].
        friction: ``N f`` (3.47) [N m], the rolling-friction moment at full sign.
        k, k_beta: ``rho/4`` [m] and ``rho/(4 L)`` [-] of the forward kinematics (2.16)-(2.18).
        k_y: ``rho/4`` [m], the sideways constant of (2.17) (``g_y rho/4`` in general; the paper's
            model takes only ``lateral_gain = 1``, :func:`mecjax.params.check_for_model`).
        tau_c, b, d: the losses (:mod:`mecjax.losses`) component-first, ``(4, ...)``,
            ``(4, ...)``, ``(3, ...)``, or ``None`` (no losses: nothing of them in the loop).
    """

    p: jax.Array
    q: jax.Array
    s: jax.Array
    friction: jax.Array
    k: jax.Array
    k_beta: jax.Array
    k_y: jax.Array
    tau_c: jax.Array | None = None
    b: jax.Array | None = None
    d: jax.Array | None = None


def coefficients(params: RobotParams) -> Coefficients:
    """:class:`Coefficients` of ``params`` (any batch shape: each field keeps the parameters' shape).

    Args:
        params: robot parameters (``I_k > 0``), scalar fields or a batch.

    Returns:
        :class:`Coefficients`.
    """
    p, q, s = _inverse_entries(params)
    k, k_beta = kinematics.forward_coefficients(params)
    return Coefficients(p, q, s, params.N * params.f, k, k_beta, kinematics.lateral_coefficient(params),
                        *_losses.coefficients(params.losses))


def wheel_acceleration(c: Coefficients, phi_dot, tau, sign="smooth", slope=DEFAULT_SLOPE):
    """``phi_ddot = M^-1 Q`` (3.29)-(3.30) with ``Q = tau - N f sgn(phi_dot)`` (3.20)-(3.23)
    (minus the losses' moments, :mod:`mecjax.losses`, when the robot has them), written out over the structure of (3.30) (12 multiplications, no matrix).

    Component-first: the wheel index is the leading axis, so ``phi_dot`` may
    be ``(4,)`` for one robot or ``(4, *batch)`` for a batch whose
    coefficients have shape ``batch``; this is the form a batched rollout
    runs with the batch contiguous in memory.

    Args:
        c: :func:`coefficients` of the robot(s).
        phi_dot: (4, ...) wheel speeds [rad/s].
        tau: (4, ...) driving torques [N m] (broadcast against ``phi_dot``).
        sign, slope: the friction sign, ``"smooth"`` (4.2, with ``slope`` [s/rad]) or ``"exact"``.

    Returns:
        (4, ...) wheel accelerations [rad/s^2].
    """
    Q = reduced_torques(c, phi_dot, tau, sign, slope)
    Q1, Q2, Q3, Q4 = unstack(Q)
    d23, d14 = Q2 - Q3, Q1 - Q4
    return jnp.stack(
        [
            c.p * Q1 + c.q * d23 + c.s * Q4,
            c.p * Q2 + c.q * d14 + c.s * Q3,
            c.p * Q3 - c.q * d14 + c.s * Q2,
            c.p * Q4 - c.q * d23 + c.s * Q1,
        ]
    )


def generalized_forces(params, phi_dot, tau, sign="smooth", slope=DEFAULT_SLOPE):
    """Generalised forces ``Q`` (4,) [N m] of the wheel angles, eqs. (3.20)-(3.23).

    Args:
        params: robot parameters (a single robot; ``vmap`` for a batch).
        phi_dot: (4,) wheel speeds [rad/s].
        tau: (4,) driving torques [N m].
        sign, slope: the friction sign, ``"smooth"`` (4.2, with ``slope`` [s/rad]) or ``"exact"``.

    Returns:
        (4,) ``Q`` [N m].
    """
    return wheel_forces(params, phi_dot, tau, sign, slope)


def inverse_dynamics(params, phi_dot, phi_ddot, sign="smooth", slope=DEFAULT_SLOPE):
    """Driving torques ``tau = M phi_ddot + N f sgn(phi_dot) + tau_loss`` (4,) [N m], eq. (3.28).

    ``tau_loss = tau_c sgn(phi_dot) + b phi_dot + J_od^T D J_od phi_dot`` are the
    losses of ``params.losses`` (:mod:`mecjax.losses`; none when ``None``).

    Args:
        params: robot parameters.
        phi_dot: (4,) wheel speeds [rad/s].
        phi_ddot: (4,) wheel accelerations [rad/s^2].
        sign, slope: the sign function of the rolling friction.
    """
    tau = mass_matrix(params) @ phi_ddot + rolling_friction_moment(params, phi_dot, sign, slope)
    if params.losses is None:
        return tau
    return tau + _losses.loss_moments(params, phi_dot, sign, slope)


def forward_dynamics(params, phi_dot, tau, sign="smooth", slope=DEFAULT_SLOPE):
    """Wheel accelerations ``phi_ddot = M^-1 Q`` (4,) [rad/s^2], eq. (3.29) with (3.30).

    Args:
        params: robot parameters (``I_k > 0``).
        phi_dot: (4,) wheel speeds [rad/s].
        tau: (4,) driving torques [N m].
    """
    return wheel_acceleration(coefficients(params), phi_dot, tau, sign, slope)


def body_acceleration(params, v_body, tau, sign="smooth", slope=DEFAULT_SLOPE):
    """Platform acceleration ``d/dt [v_x, v_y, beta_dot]`` (3,) of the paper's model,
    eqs. (3.40)-(3.42) with (3.47): ``diag(m_e, m_e, I_e) dV/dt = J^T Q``.

    The wheel speeds are those of no slip, ``phi_dot = J v_body``.

    Args:
        params: robot parameters (a single robot; ``vmap`` for a batch).
        v_body: (3,) ``[v_x, v_y, beta_dot]`` [m/s, m/s, rad/s].
        tau: (4,) driving torques [N m].
        sign, slope: the friction sign, ``"smooth"`` (4.2, with ``slope`` [s/rad]) or ``"exact"``.

    Returns:
        (3,) ``[dv_x/dt, dv_y/dt, d(beta_dot)/dt]`` [m/s^2, m/s^2, rad/s^2].
    """
    phi_dot = kinematics.inverse(params, v_body)
    Q = generalized_forces(params, phi_dot, tau, sign, slope)
    return (kinematics.J(params).T @ Q) / body_mass_diagonal(params)


def platform_acceleration_world(params, beta, v_world, tau, sign="smooth", slope=DEFAULT_SLOPE):
    """World-frame platform acceleration ``[x_ddot, y_ddot, beta_ddot]`` (3,), eqs. (3.48)-(3.50).

    Solves the paper's three equations, as printed, for the accelerations:
    (3.48)-(3.49) are linear in ``x_ddot, y_ddot`` through the rotation by
    ``beta``, and (3.50) gives ``beta_ddot``. The sign functions act on the
    no-slip wheel speeds of the given velocity.

    Args:
        beta: heading [rad].
        v_world: (3,) ``[x_dot, y_dot, beta_dot]`` [m/s, m/s, rad/s].
        tau: (4,) driving torques [N m].
    """
    x_dot, y_dot, beta_dot = v_world[0], v_world[1], v_world[2]
    phi_dot = kinematics.inverse(params, kinematics.world_to_body(beta, v_world))
    if params.losses is not None:  # the losses' moments act like torques against the wheels
        tau = tau - _losses.loss_moments(params, phi_dot, sign, slope)
    sg = params.f * sign_function(phi_dot, sign, slope)
    t1, t2, t3, t4 = tau[0], tau[1], tau[2], tau[3]
    s1, s2, s3, s4 = sg[0], sg[1], sg[2], sg[3]  # f sgn(phi_dot_i)
    Gr4 = params.G_r / 4.0
    rho, L = params.rho, params.L
    m_e = params.m_pc + 4.0 * params.I_k / rho**2
    I_e = params.I_pc + 4.0 * params.I_k * L**2 / rho**2
    rhs1 = (t1 + t2 + t3 + t4 - Gr4 * (s1 + s2 + s3 + s4)) / rho  # (3.48)
    rhs2 = -(t1 - t2 - t3 + t4 - Gr4 * (s1 - s2 - s3 + s4)) / rho  # (3.49)
    beta_ddot = -L / rho * (t1 - t2 + t3 - t4 - Gr4 * (s1 - s2 + s3 - s4)) / I_e  # (3.50)
    c, s = jnp.cos(beta), jnp.sin(beta)
    # (3.48): c (x_dd + y_d b_d) + s (y_dd - x_d b_d) = rhs1 / m_e
    # (3.49): c (y_dd - x_d b_d) - s (x_dd + y_d b_d) = rhs2 / m_e
    # so [x_dd + y_d b_d, y_dd - x_d b_d] = R(beta) [rhs1, rhs2] / m_e.
    u = (c * rhs1 - s * rhs2) / m_e
    w = (s * rhs1 + c * rhs2) / m_e
    return jnp.stack([u - y_dot * beta_dot, w + x_dot * beta_dot, beta_ddot])


def kinetic_energy(params, phi_dot):
    """Kinetic energy ``1/2 phi_dot^T M phi_dot`` [J], eqs. (3.6), (3.13).

    Args:
        params: robot parameters (a single robot; ``vmap`` for a batch).
        phi_dot: (4,) wheel speeds [rad/s].

    Returns:
        Scalar kinetic energy [J].
    """
    return 0.5 * phi_dot @ (mass_matrix(params) @ phi_dot)
