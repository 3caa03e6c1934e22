"""Pieces both models share: the generalised forces and the body-space inertia."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..friction import DEFAULT_SLOPE, rolling_friction_moment
from ..params import RobotParams


def wheel_forces(params: RobotParams, phi_dot, tau, sign="smooth", slope=DEFAULT_SLOPE) -> jax.Array:
    """Generalised forces of the wheel coordinates ``Q_i = tau_i - N f sgn(phi_dot_i)``
    (4,) [N m], eqs. (3.20)-(3.23) with (3.39) and (3.47).

    Args:
        params: robot parameters (a single robot; ``vmap`` for a batch).
        phi_dot: (4,) wheel speeds [rad/s].
        tau: (4,) driving torques [N m].
        sign, slope: the friction sign, ``"smooth"`` (4.2, with ``slope`` [s/rad]) or ``"exact"``.

    Returns:
        (4,) ``Q`` [N m].
    """
    return tau - rolling_friction_moment(params, phi_dot, sign, slope)


def body_mass_diagonal(params: RobotParams) -> jax.Array:
    """Diagonal of the body-space inertia ``J^T M J`` (3,):
    ``[m_pc + 4 I_k/rho^2, m_pc + 4 I_k/rho^2, I_pc + 4 I_k L^2/rho^2]``,
    the left-hand coefficients of (3.48)-(3.50) [kg, kg, kg m^2].

    Args:
        params: robot parameters (a single robot; ``vmap`` for a batch).

    Returns:
        (3,) ``[m_e, m_e, I_e]``.
    """
    wheel = 4.0 * params.I_k / params.rho**2
    m = params.m_pc + wheel
    return jnp.stack([m, m, params.I_pc + wheel * params.L**2])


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
