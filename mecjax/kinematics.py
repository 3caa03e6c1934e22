"""Kinematics of the mecanum platform (paper Section 2, and (3.31)-(3.32)).

Conventions (ERRATA): wheel 1 front-left, 2 front-right, 3 rear-left,
4 rear-right; body axes x forward, y left; ``beta`` counter-clockwise.
The body velocity is ``v_body = [v_x, v_y, beta_dot]`` ([m/s, m/s, rad/s]),
the velocity of the centre S in the platform frame ``x_p y_p`` and the yaw
rate. Wheel speeds ``phi_dot`` are (4,) [rad/s].

All functions are written for one robot; batch with ``jax.vmap``.

Lateral gain. ``RobotParams.lateral_gain`` ``g_y`` (default 1: the paper's
ideal wheel) scales the sideways motion per wheel turn: with the contact
velocity ``u = [v_x - beta_dot y_i, v_y + beta_dot x_i]`` of wheel ``i`` at
``(x_i, y_i) = (+-s_x, +-s_y)``, no slip along the contacting roller reads
``rho phi_dot_i = u_x -+ u_y / g_y`` instead of (2.1)-(2.4)'s
``u_x -+ u_y``. Written out, ``J`` (2.11) keeps its form with the ``v_y``
column divided by ``g_y`` and the lever ``L = s_x + s_y`` replaced by
``L_g = s_x / g_y + s_y`` (only the ``s_x`` part of the yaw column, which
enters through ``u_y``, is divided); ``J_od = diag(1, g_y, 1) J_od(L_g)``,
and the null space ``n = [1, 1, -1, -1]`` is unchanged. For ``N`` rollers per
wheel, averaging the tilt of the contacting roller over its passage gives
:func:`roller_tilt_gain`.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ._components import unstack
from .params import RobotParams

# Direction of torques/wheel speeds that no slip-free motion can absorb:
# J^T n = 0 (ERRATA, "genuine errors").
NULL_SPACE = (1.0, 1.0, -1.0, -1.0)


def null_space_direction(dtype=None) -> jax.Array:
    """``n = [1, 1, -1, -1]``: the null space of ``J^T`` (``J^T n = 0``).

    Wheel speeds along ``n`` do not satisfy the rolling constraints
    (2.1)-(2.4) for any platform motion; torques along ``n`` do no work on
    any slip-free motion.

    Args:
        dtype: the array's dtype (default: JAX's default float).

    Returns:
        (4,) the direction ``n`` (not normalised).
    """
    return jnp.asarray(NULL_SPACE, dtype=dtype)


def roller_tilt_gain(n_rollers):
    """The lateral kinematic gain of a mecanum wheel with ``n_rollers`` rollers.

    The contacting roller's axis is turned about the wheel axis by its angle
    ``theta`` from its lowest position (``|theta| <= pi/N``), so no slip along
    it gives ``rho phi_dot = u_x +- u_y / cos theta``; over one roller's
    passage (``theta`` uniform in wheel angle) the mean of ``1 / cos theta`` is
    ``ln tan(pi/4 + pi/(2N)) / (pi/N)``, and

        g_y = (pi / N) / ln tan(pi/4 + pi/(2N))    (0.98851 for N = 12, 0.99714 for N = 24).

    Args:
        n_rollers: rollers per wheel ``N`` (a positive integer, or an array of them).

    Returns:
        ``g_y`` [-], in ``(0, 1)``, approaching 1 as ``N`` grows.

    Raises:
        ValueError: for a concrete ``n_rollers`` that is not an integer >= 3
            (fewer rollers cannot keep a contact: ``pi/4 + pi/(2N)`` reaches ``pi/2``).
    """
    if not isinstance(n_rollers, jax.core.Tracer):
        arr = np.asarray(n_rollers, dtype=np.float64)
        if not np.all(np.isfinite(arr)) or np.any(arr < 3) or np.any(arr != np.round(arr)):
            raise ValueError(f"n_rollers must be an integer >= 3 (rollers per wheel), got {n_rollers!r}")
    a = jnp.pi / jnp.asarray(n_rollers, dtype=jnp.result_type(float))
    return a / jnp.log(jnp.tan(jnp.pi / 4.0 + a / 2.0))


def J(params: RobotParams) -> jax.Array:
    """Inverse-kinematics matrix ``J`` (4, 3), eq. (2.11): ``phi_dot = J v_body``.

    With the lateral gain ``g_y`` (``params.lateral_gain``, module docstring)
    the ``v_y`` column is divided by ``g_y`` and the lever is
    ``L_g = s_x / g_y + s_y``; ``g_y = 1`` is (2.11).

    Args:
        params: robot parameters (``rho = R + r``, ``L_g = s_x / g_y + s_y``).

    Returns:
        (4, 3) matrix [1/m, 1/m, 1] mapping ``[v_x, v_y, beta_dot]`` to wheel speeds [rad/s].
    """
    rho, L = params.rho, params.L_g
    one = jnp.ones_like(jnp.asarray(rho))
    lat = one / params.lateral_gain
    return (
        jnp.stack(
            [
                jnp.stack([one, -lat, -L * one]),
                jnp.stack([one, lat, L * one]),
                jnp.stack([one, lat, -L * one]),
                jnp.stack([one, -lat, L * one]),
            ]
        )
        / rho
    )


def J_od(params: RobotParams) -> jax.Array:
    """Forward-kinematics matrix ``J_od = (J^T J)^-1 J^T`` (3, 4), eq. (2.14).

    The printed (2.13) reads ``J_od = J+ phi_dot J+``: OCR damage for
    ``J_od = J+`` (ERRATA). With the lateral gain ``g_y``:
    ``diag(1, g_y, 1)`` times the same matrix with ``L_g = s_x/g_y + s_y``.

    Args:
        params: robot parameters.

    Returns:
        (3, 4) matrix [m, m, 1] mapping wheel speeds [rad/s] to ``[v_x, v_y, beta_dot]``.
    """
    rho, L = params.rho, params.L_g
    one = jnp.ones_like(jnp.asarray(rho))
    lat = params.lateral_gain * one
    return (
        rho
        / 4.0
        * jnp.stack(
            [
                jnp.stack([one, one, one, one]),
                jnp.stack([-lat, lat, lat, -lat]),
                jnp.stack([-one / L, one / L, -one / L, one / L]),
            ]
        )
    )


def inverse(params: RobotParams, v_body: jax.Array) -> jax.Array:
    """Wheel speeds from the body velocity, eqs. (2.5)-(2.8) / (2.9).

    Args:
        params: robot parameters: one robot, or fields of shape ``batch``.
        v_body: (3,) ``[v_x, v_y, beta_dot]`` [m/s, m/s, rad/s], or ``(*batch, 3)``.

    Returns:
        (4,) wheel speeds ``phi_dot`` [rad/s]; ``(*batch, 4)`` for a batch
        (what ``jax.vmap`` of the one-robot call gives).
    """
    v_body = jnp.asarray(v_body)
    return jnp.moveaxis(wheel_speeds(1.0 / params.rho, params.L_g, jnp.moveaxis(v_body, -1, 0), params.lateral_gain),
                        0, -1)


def wheel_speeds(inv_rho, L, v_body: jax.Array, lateral_gain=1.0) -> jax.Array:
    """(2.5)-(2.8) with the constants given: ``phi_dot = J v_body`` for
    ``inv_rho = 1/rho`` [1/m] and ``L = s_x + s_y`` [m] (``L_g = s_x/g_y + s_y``
    with a lateral gain ``g_y``, which divides ``v_y``).

    Component-first (``v_body`` may be ``(3, *batch)`` with constants of shape
    ``batch``), for the loops of a batched rollout; :func:`inverse` is this
    with the constants of a :class:`~mecjax.RobotParams`.

    Args:
        inv_rho: ``1 / (R + r)`` [1/m].
        L: ``s_x + s_y`` [m] (``L_g`` with a lateral gain).
        v_body: (3, ...) ``[v_x, v_y, beta_dot]`` [m/s, m/s, rad/s].
        lateral_gain: ``g_y`` [-] (default 1: the ideal wheel).

    Returns:
        (4, ...) wheel speeds [rad/s].
    """
    v_x, v_y, beta_dot = unstack(v_body)
    v_y = v_y / lateral_gain
    w = L * beta_dot
    return jnp.stack([v_x - v_y - w, v_x + v_y + w, v_x + v_y - w, v_x - v_y + w]) * inv_rho


def forward_coefficients(params: RobotParams):
    """The constants of the forward kinematics (2.16)-(2.18): ``(rho/4, rho/(4 L_g))``.

    The sideways one, ``g_y rho/4``, is :func:`lateral_coefficient` (``rho/4``
    for the ideal wheel).

    Args:
        params: robot parameters (any batch shape).

    Returns:
        ``(k, k_beta)``: ``rho/4`` [m] and ``rho/(4 L_g)`` [-] (``L_g = s_x/g_y + s_y``;
        ``L`` for ``g_y = 1``), the parameters' shape.
    """
    k = params.rho / 4.0
    return k, k / params.L_g


def lateral_coefficient(params: RobotParams):
    """``k_y = g_y rho / 4`` [m]: the sideways constant of the forward kinematics, ``v_y = k_y (-p1+p2+p3-p4)``.

    Args:
        params: robot parameters (any batch shape).

    Returns:
        ``g_y rho / 4`` [m] (``rho/4``, the paper's (2.17), for ``g_y = 1``).
    """
    return params.lateral_gain * params.rho / 4.0


def forward(params: RobotParams, phi_dot: jax.Array) -> jax.Array:
    """Body velocity from wheel speeds, eqs. (2.16)-(2.18) / (2.15).

    Args:
        params: robot parameters: one robot, or fields of shape ``batch``.
        phi_dot: (4,) wheel speeds [rad/s], or ``(*batch, 4)``.

    Returns:
        (3,) ``[v_x, v_y, beta_dot]`` [m/s, m/s, rad/s]: the least-squares
        body velocity (exact when ``phi_dot`` satisfies the rolling
        constraints, i.e. has no component along ``n = [1, 1, -1, -1]``);
        ``(*batch, 3)`` for a batch.
    """
    phi_dot = jnp.asarray(phi_dot)
    k, k_beta = forward_coefficients(params)
    return jnp.moveaxis(body_velocity(k, k_beta, jnp.moveaxis(phi_dot, -1, 0), lateral_coefficient(params)), 0, -1)


def body_velocity(k, k_beta, phi_dot: jax.Array, k_y=None) -> jax.Array:
    """(2.16)-(2.18) with the constants of :func:`forward_coefficients` given.

    Component-first (``phi_dot`` may be ``(4, *batch)`` with constants of
    shape ``batch``), for the loops of a batched rollout; :func:`forward` is
    this with the constants of a :class:`~mecjax.RobotParams`.

    Args:
        k: ``rho / 4`` [m].
        k_beta: ``rho / (4 L_g)`` [-].
        phi_dot: (4, ...) wheel speeds [rad/s].
        k_y: ``g_y rho / 4`` [m] (:func:`lateral_coefficient`); ``None``: ``k`` (the ideal wheel).

    Returns:
        (3, ...) ``[v_x, v_y, beta_dot]`` [m/s, m/s, rad/s].
    """
    k_y = k if k_y is None else k_y
    p1, p2, p3, p4 = unstack(phi_dot)
    # Summed in pairs, so that mirror-symmetric wheel speeds (p1 = p4, p2 = p3: no yaw)
    # give exactly zero yaw rate in floating point.
    return jnp.stack([k * ((p1 + p2) + (p3 + p4)), k_y * ((p2 - p1) + (p3 - p4)), k_beta * ((p2 - p1) + (p4 - p3))])


def slip_residual(phi_dot: jax.Array) -> jax.Array:
    """``n . phi_dot / 4`` [rad/s]: how far ``phi_dot`` is from satisfying no slip.

    Zero exactly when ``phi_dot`` lies in the range of ``J``: the only
    integrable combination of (2.1)-(2.4), ``phi_1 + phi_2 - phi_3 - phi_4``.

    Args:
        phi_dot: (4,) wheel speeds [rad/s].

    Returns:
        Scalar residual [rad/s].
    """
    return (phi_dot[0] + phi_dot[1] - phi_dot[2] - phi_dot[3]) / 4.0


def rotation(beta: jax.Array) -> jax.Array:
    """Planar rotation (2, 2) from the platform frame to the world frame.

    Args:
        beta: heading [rad].

    Returns:
        (2, 2) ``[[cos, -sin], [sin, cos]]`` of ``beta``.
    """
    c, s = jnp.cos(beta), jnp.sin(beta)
    return jnp.stack([jnp.stack([c, -s]), jnp.stack([s, c])])


def world_to_body(beta: jax.Array, v_world: jax.Array) -> jax.Array:
    """Body velocity from world velocity, eqs. (3.31)-(3.32).

    Args:
        beta: platform heading [rad].
        v_world: (3,) ``[x_dot, y_dot, beta_dot]`` in the world frame.

    Returns:
        (3,) ``[v_x, v_y, beta_dot]`` in the platform frame.
    """
    c, s = jnp.cos(beta), jnp.sin(beta)
    x_dot, y_dot = v_world[0], v_world[1]
    return jnp.stack([c * x_dot + s * y_dot, -s * x_dot + c * y_dot, v_world[2]])


def body_to_world(beta: jax.Array, v_body: jax.Array) -> jax.Array:
    """World velocity from body velocity: the inverse of (3.31)-(3.32).

    Args:
        beta: platform heading [rad].
        v_body: (3,) ``[v_x, v_y, beta_dot]``.

    Returns:
        (3,) ``[x_dot, y_dot, beta_dot]``.
    """
    return rotate_to_world(jnp.cos(beta), jnp.sin(beta), v_body)


def rotate_to_world(cos_beta, sin_beta, v_body: jax.Array) -> jax.Array:
    """:func:`body_to_world` with the rotation given as ``(cos beta, sin beta)``.

    A rollout carries the rotation through its steps instead of calling
    ``cos``/``sin`` at every stage. Component-first: ``v_body`` may be
    ``(3, *batch)``.

    Args:
        cos_beta, sin_beta: ``cos`` and ``sin`` of the heading (any batch shape).
        v_body: (3, ...) ``[v_x, v_y, beta_dot]``.

    Returns:
        (3, ...) ``[x_dot, y_dot, beta_dot]``.
    """
    v_x, v_y, beta_dot = unstack(v_body)
    return jnp.stack([cos_beta * v_x - sin_beta * v_y, sin_beta * v_x + cos_beta * v_y, beta_dot])


def _se2_increment(d: jax.Array) -> jax.Array:
    """Body-frame displacement of a constant body twist ``d = v_body * dt``.

    Uses the SE(2) exponential: a straight step when ``d_beta = 0`` and an
    arc otherwise, with series expansions near zero so gradients stay finite.
    """
    dx, dy, db = d[0], d[1], d[2]
    small = jnp.abs(db) < 1e-4
    db_safe = jnp.where(small, 1.0, db)
    a = jnp.where(small, 1.0 - db**2 / 6.0, jnp.sin(db_safe) / db_safe)
    b = jnp.where(small, db / 2.0 - db**3 / 24.0, (1.0 - jnp.cos(db_safe)) / db_safe)
    return jnp.stack([a * dx - b * dy, b * dx + a * dy, db])


def odometry(params: RobotParams, phi: jax.Array, pose0: jax.Array | None = None) -> jax.Array:
    """Integrate the pose ``(x, y, beta)`` from wheel-angle histories.

    Between samples the body twist is taken as constant, ``J_od dphi``
    (2.15), and composed exactly on SE(2) (the platform moves along an arc),
    so odometry of a constant-twist motion is exact at any sample rate.

    Args:
        params: robot parameters.
        phi: (N, 4) wheel angles [rad] at the sample times.
        pose0: (3,) initial pose ``[x, y, beta]`` [m, m, rad]; default zeros.

    Returns:
        (N, 3) poses at the sample times, starting at ``pose0``.
    """
    phi = jnp.asarray(phi)
    if pose0 is None:
        pose0 = jnp.zeros(3, dtype=phi.dtype)
    pose0 = jnp.asarray(pose0, dtype=phi.dtype)
    dphi = jnp.diff(phi, axis=0)

    def step(pose, dp):
        d_body = _se2_increment(forward(params, dp))
        c, s = jnp.cos(pose[2]), jnp.sin(pose[2])
        new = pose + jnp.stack(
            [c * d_body[0] - s * d_body[1], s * d_body[0] + c * d_body[1], d_body[2]]
        )
        return new, new

    _, poses = jax.lax.scan(step, pose0, dphi)
    return jnp.concatenate([pose0[None], poses], axis=0)


def world_acceleration(beta: jax.Array, v_body: jax.Array, v_body_dot: jax.Array) -> jax.Array:
    """World acceleration ``[x_ddot, y_ddot, beta_ddot]`` from body velocity and its rate.

    The time derivative of :func:`body_to_world`:
    ``d/dt (R(beta) v) = R(beta) (dv/dt + beta_dot [-v_y, v_x])``, cf. (3.33)-(3.35).

    Args:
        beta: heading [rad].
        v_body: (3,) ``[v_x, v_y, beta_dot]`` [m/s, m/s, rad/s].
        v_body_dot: (3,) its time derivative [m/s^2, m/s^2, rad/s^2].

    Returns:
        (3,) ``[x_ddot, y_ddot, beta_ddot]`` [m/s^2, m/s^2, rad/s^2].
    """
    bd = v_body[2]
    a = jnp.stack([v_body_dot[0] - bd * v_body[1], v_body_dot[1] + bd * v_body[0], v_body_dot[2]])
    return body_to_world(beta, a)
