"""The rigid-body model: the platform as a rigid body with nonholonomic rolling constraints.

Derived by Lagrange-d'Alembert with the body-frame quasi-velocities
``V = [v_x, v_y, beta_dot]`` (see ``docs/rigid_body_model.md``). With
``rho = R + r``, ``L = s_x + s_y`` and ``Q_i = tau_i - N f sgn(phi_dot_i)``:

    (m_pc + 4 I_k/rho^2) dv_x/dt - m_pc beta_dot v_y = (Q1 + Q2 + Q3 + Q4) / rho
    (m_pc + 4 I_k/rho^2) dv_y/dt + m_pc beta_dot v_x = (-Q1 + Q2 + Q3 - Q4) / rho
    (I_pc + 4 I_k L^2/rho^2) d(beta_dot)/dt          = L (-Q1 + Q2 - Q3 + Q4) / rho

i.e. ``M_V dV/dt + m_pc beta_dot [-v_y, v_x, 0] = J^T Q``. The wheel speeds
follow the no-slip constraint ``phi_dot = J V``. Only ``J^T Q`` enters: torques
along ``n = [1, 1, -1, -1]`` do nothing. Wheel-space arguments are read
through ``V = J_od phi_dot``; returned accelerations satisfy no slip.

Lateral gain. With ``RobotParams.lateral_gain = g_y`` the constraint is
``phi_dot = J_g V`` (:func:`mecjax.kinematics.J`: the ``v_y`` column over
``g_y``, the lever ``L_g = s_x/g_y + s_y``), still constant. The Lagrangian
``T = 1/2 m_pc |v|^2 + 1/2 I_pc beta_dot^2 + 1/2 I_k |phi_dot|^2`` with the
wheel angles as coordinates and the constraint's multipliers eliminated by
``J_g^T`` gives the same equations with ``M_V = diag(m_pc, m_pc, I_pc) + I_k
J_g^T J_g = diag(m_pc + 4 I_k/rho^2, m_pc + 4 I_k/(g_y rho)^2, I_pc + 4 I_k
L_g^2/rho^2)``, the same velocity product (the wheels' spin carries no
``omega x v`` term), and ``J_g^T Q = [(Q1+Q2+Q3+Q4)/rho, (-Q1+Q2+Q3-Q4)/(g_y
rho), L_g (-Q1+Q2-Q3+Q4)/rho]``. ``g_y = 1`` is the model above.

Centre-of-mass offset. With ``RobotParams.c_x, c_y`` (the whole robot's
centre of mass from S in the body frame; ``None``: at S, none of the terms
below) and the first moments ``h = m_pc c``, the centre of mass moves with
``v + beta_dot x c`` and, ``I_pc`` being the yaw inertia about S,

    T = 1/2 m_pc |v|^2 + beta_dot (h_x v_y - h_y v_x) + 1/2 I_pc beta_dot^2 + 1/2 I_k |J V|^2,

so the inertia gains off-diagonal entries and the velocity products two terms
(Lagrange in the quasi-velocities ``V``, derivation in ``docs/rigid_body_model.md``):

    M_V = [[m_e, 0, -h_y], [0, m_ey, h_x], [-h_y, h_x, I_e]],
    bias = m_pc beta_dot [-v_y, v_x, 0] + [-beta_dot^2 h_x, -beta_dot^2 h_y, beta_dot (h_x v_x + h_y v_y)],

``M_V dV/dt + bias = J^T Q``: Newton-Euler about S for a body whose centre of
mass is not at S. The normal loads stay ``N = m_pc g / 4``.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from .. import kinematics
from .. import losses as _losses
from .._components import unstack
from ..friction import DEFAULT_SLOPE, rolling_friction_moment
from ..params import RobotParams, com_offset, has_com_offset
from ._common import body_mass_diagonal, matvec, reduced_torques, wheel_forces


def mass_matrix(params: RobotParams) -> jax.Array:
    """Body-space inertia ``M_V = diag(m_e, m_ey, I_e)`` (3, 3) with
    ``m_e = m_pc + 4 I_k/rho^2`` [kg], ``m_ey = m_pc + 4 I_k/(g_y rho)^2`` [kg]
    (``m_e`` for the ideal wheel ``g_y = 1``), ``I_e = I_pc + 4 I_k L_g^2/rho^2`` [kg m^2].

    Equal to ``J^T M J`` of the paper's wheel-space ``M`` (3.27) for ``g_y = 1``.
    With a centre-of-mass offset (``params.c_x, c_y`` not ``None``) the first
    moments ``h = m_pc c`` [kg m] fill the off-diagonal entries
    ``M[0, 2] = M[2, 0] = -h_y``, ``M[1, 2] = M[2, 1] = h_x``.

    Args:
        params: robot parameters (a single robot; ``vmap`` for a batch).

    Returns:
        (3, 3) ``M_V`` (diagonal without an offset).
    """
    M = jnp.diag(body_mass_diagonal(params))
    if not has_com_offset(params):
        return M
    h_x, h_y = first_moments(params)
    return M + jnp.array([[0.0, 0.0, -1.0], [0.0, 0.0, 0.0], [-1.0, 0.0, 0.0]], M.dtype) * h_y \
        + jnp.array([[0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]], M.dtype) * h_x


def first_moments(params: RobotParams):
    """The first moments of mass about S, ``(m_pc c_x, m_pc c_y)`` [kg m] (zeros for ``c = None``).

    Args:
        params: robot parameters.

    Returns:
        ``(h_x, h_y)`` [kg m].
    """
    c_x, c_y = com_offset(params)
    return params.m_pc * c_x, params.m_pc * c_y


def coriolis(params: RobotParams, v_body) -> jax.Array:
    """Velocity-product force ``m_pc beta_dot [-v_y, v_x, 0]`` (3,) [N, N, N m].

    The term the paper's model lacks: ``m_pc`` times the body-frame
    components of ``omega x v``. Only the platform's (and the wheels' carried)
    mass appears, not the wheel spin inertia. With a centre-of-mass offset
    (first moments ``h = m_pc c``) it gains ``[-beta_dot^2 h_x, -beta_dot^2 h_y,
    beta_dot (h_x v_x + h_y v_y)]`` (the centripetal force on the offset mass
    and the moment of the Coriolis force about S).

    Args:
        params: robot parameters (a single robot; ``vmap`` for a batch).
        v_body: (3,) ``[v_x, v_y, beta_dot]`` [m/s, m/s, rad/s].

    Returns:
        (3,) ``m_pc beta_dot [-v_y, v_x, 0]`` [N, N, N m].
    """
    v_x, v_y, beta_dot = v_body[0], v_body[1], v_body[2]
    m = params.m_pc
    out = jnp.stack([-m * beta_dot * v_y, m * beta_dot * v_x, jnp.zeros_like(v_x)])
    if not has_com_offset(params):
        return out
    h_x, h_y = first_moments(params)
    w2 = beta_dot * beta_dot
    return out + jnp.stack([-w2 * h_x, -w2 * h_y, beta_dot * (h_x * v_x + h_y * v_y)])


def generalized_forces(params, phi_dot, tau, sign="smooth", slope=DEFAULT_SLOPE):
    """Body-frame generalised forces ``J^T Q`` (3,) [N, N, N m] of the quasi-velocities.

    Args:
        params: robot parameters (a single robot; ``vmap`` for a batch).
        phi_dot: (4,) wheel speeds [rad/s] (the friction signs act on them).
        tau: (4,) driving torques [N m].
        sign, slope: the friction sign, ``"smooth"`` (4.2, with ``slope`` [s/rad]) or ``"exact"``.

    Returns:
        (3,) ``J^T (tau - N f sgn(phi_dot))`` [N, N, N m].
    """
    return matvec(kinematics.J(params).T, wheel_forces(params, phi_dot, tau, sign, slope))


def body_acceleration(params, v_body, tau, sign="smooth", slope=DEFAULT_SLOPE):
    """``dV/dt`` (3,) [m/s^2, m/s^2, rad/s^2] from the body velocity and the torques:
    ``M_V^-1 (J^T Q - m_pc beta_dot [-v_y, v_x, 0])`` (``J`` with the lateral gain).

    Args:
        v_body: (3,) ``[v_x, v_y, beta_dot]``.
        tau: (4,) driving torques [N m].
    """
    c = coefficients(params)
    return _body_acceleration(c, v_body, kinematics.inverse(params, v_body), tau, sign, slope)


class Coefficients(NamedTuple):
    """The rigid-body model reduced to the constants a rollout's loop needs
    (computed once per robot by :func:`coefficients`, outside the loop).

    With ``m_e = m_pc + 4 I_k/rho^2``, ``m_ey = m_pc + 4 I_k/(g_y rho)^2``,
    ``I_e = I_pc + 4 I_k L_g^2/rho^2`` and ``L_g = s_x/g_y + s_y`` (the lateral
    gain ``g_y``; ``m_ey = m_e``, ``L_g = L`` for the ideal wheel ``g_y = 1``):

    Attributes:
        force: ``1 / (rho m_e)`` [1/(m kg)]: forward acceleration per unit wheel-force sum.
        coriolis: ``m_pc / m_e`` [-]: weight of the velocity-product term (forward).
        yaw: ``L_g / (rho I_e)`` [1/(kg m^2)]: yaw acceleration per unit wheel-force sum.
        friction: ``N f`` (3.47) [N m].
        k, k_beta: ``rho/4`` [m] and ``rho/(4 L_g)`` [-] of the forward kinematics (2.16)-(2.18).
        pair, spin, coriolis_pair: the same model in wheel space, for :func:`wheel_acceleration`:
            ``1/(rho^2 m_e) + 1/((g_y rho)^2 m_ey)`` [1/(kg m^2)] (``2 / (rho^2 m_e)`` for
            ``g_y = 1``), ``L_g^2 / (rho^2 I_e)`` [1/(kg m^2)] and
            ``m_pc rho / (8 L_g m_e) (g_y + m_e/(g_y m_ey)) / 2`` [-] (``m_pc rho / (8 L m_e)``)
            (``J dV/dt`` written out; see there).
        force_y: ``1 / (g_y rho m_ey)`` [1/(m kg)]: sideways acceleration per unit wheel-force sum.
        coriolis_y: ``m_pc / m_ey`` [-]: weight of the velocity-product term (sideways).
        k_y: ``g_y rho / 4`` [m], the sideways constant of the forward kinematics.
        cross, coriolis_cross: the wheel-space terms that couple the pairs (1, 4) and (2, 3) when
            the sideways and forward motions differ: ``1/(rho^2 m_e) - 1/((g_y rho)^2 m_ey)``
            [1/(kg m^2)] and ``m_pc rho / (8 L_g m_e) (m_e/(g_y m_ey) - g_y) / 2`` [-]; exactly 0 for
            ``g_y = 1``.
        tau_c, b, d: the losses (:mod:`mecjax.losses`) component-first, ``(4, ...)``,
            ``(4, ...)``, ``(3, ...)``, or ``None`` (no losses: nothing of them in the loop).
        com: ``None`` (no centre-of-mass offset: nothing of it in the loop), or the offset's
            constants ``(h_x, h_y, 1/m_e, 1/m_ey, 1/I_s, 1/rho, 1/(g_y rho), L_g/rho)`` with the
            first moments ``h = m_pc c`` [kg m] and ``I_s = I_e - h_y^2/m_e - h_x^2/m_ey`` [kg m^2]
            (the Schur complement of ``M_V``); ``yaw`` and ``spin`` then hold ``I_s`` for ``I_e``.
    """

    force: jax.Array
    coriolis: jax.Array
    yaw: jax.Array
    friction: jax.Array
    k: jax.Array
    k_beta: jax.Array
    pair: jax.Array
    spin: jax.Array
    coriolis_pair: jax.Array
    force_y: jax.Array
    coriolis_y: jax.Array
    k_y: jax.Array
    cross: jax.Array
    coriolis_cross: jax.Array
    tau_c: jax.Array | None = None
    b: jax.Array | None = None
    d: jax.Array | None = None
    com: tuple | None = None


def coefficients(params: RobotParams) -> Coefficients:
    """:class:`Coefficients` of ``params`` (any batch shape: each field keeps the parameters' shape).

    Args:
        params: robot parameters, scalar fields or a batch.

    Returns:
        :class:`Coefficients`.
    """
    m_e, m_ey, I_e = (d for d in body_mass_diagonal(params))
    rho, L, g_y = params.rho, params.L_g, params.lateral_gain
    k, k_beta = kinematics.forward_coefficients(params)
    # Written so that g_y = 1 gives the ideal wheel's coefficients bit for bit (x + x = 2 x, x - x = 0,
    # (1 + m_e/m_e) / 2 = 1 exactly).
    c_x, c_y = 1.0 / (rho**2 * m_e), 1.0 / ((g_y**2 * rho**2) * m_ey)
    cor = params.m_pc * rho / (8.0 * L * m_e)
    ratio = m_e / (g_y * m_ey)
    com = None
    if has_com_offset(params):  # the yaw row's Schur complement I_s replaces I_e (module docstring)
        h_x, h_y = first_moments(params)
        I_e = I_e - h_y * h_y / m_e - h_x * h_x / m_ey
        com = (h_x, h_y, 1.0 / m_e, 1.0 / m_ey, 1.0 / I_e, 1.0 / rho, 1.0 / (g_y * rho), L / rho)
    return Coefficients(1.0 / (rho * m_e), params.m_pc / m_e, L / (rho * I_e), params.N * params.f, k, k_beta,
                        c_x + c_y, L**2 / (rho**2 * I_e), cor * ((g_y + ratio) * 0.5),
                        1.0 / ((g_y * rho) * m_ey), params.m_pc / m_ey, kinematics.lateral_coefficient(params),
                        c_x - c_y, cor * ((ratio - g_y) * 0.5),
                        *_losses.coefficients(params.losses), com)


def _body_acceleration(c: Coefficients, v_body, phi_dot, tau, sign, slope):
    """``dV/dt`` from the coefficients, component-first: the three equations of the module docstring."""
    Q = reduced_torques(c, phi_dot, tau, sign, slope)
    Q1, Q2, Q3, Q4 = unstack(Q)
    v_x, v_y, beta_dot = unstack(v_body)
    a_x = c.force * ((Q1 + Q2) + (Q3 + Q4)) + c.coriolis * beta_dot * v_y
    a_y = c.force_y * ((Q2 - Q1) + (Q3 - Q4)) - c.coriolis_y * beta_dot * v_x
    yaw = c.yaw * ((Q2 - Q1) + (Q4 - Q3))  # in pairs: exactly 0 for mirror-symmetric forces
    if c.com is None:
        return jnp.stack([a_x, a_y, yaw])
    # the offset: block elimination of M_V dV/dt = J^T Q - bias (module docstring), from the accelerations
    # a_x, a_y the model without offset gives and the yaw row's Schur complement I_s (in c.yaw)
    h_x, h_y, inv_m, inv_my, inv_I = c.com[:5]
    w2 = beta_dot * beta_dot
    yaw = yaw + inv_I * (h_y * a_x - h_x * a_y + w2 * (h_x * h_y) * (inv_m - inv_my)
                         - beta_dot * (h_x * v_x + h_y * v_y))
    return jnp.stack([a_x + inv_m * (h_x * w2 + h_y * yaw), a_y + inv_my * (h_y * w2 - h_x * yaw), yaw])


def wheel_acceleration(c: Coefficients, phi_dot, tau, sign="smooth", slope=DEFAULT_SLOPE):
    """Wheel accelerations ``J dV/dt`` with ``V = J_od phi_dot``, from the coefficients.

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
        (4, ...) wheel accelerations [rad/s^2] in the range of ``J``.

    The friction acts on ``phi_dot`` as given: give wheel speeds in the
    range of ``J`` (:func:`project`), as :func:`forward_dynamics` and the
    rollout do (the latter carries a constant component along ``n`` of the
    initial state outside its loop).

    ``J dV/dt`` with ``V = J_od phi_dot`` (2.5)-(2.8), (2.16)-(2.18) and the
    body accelerations of the module docstring, multiplied out: the wheel
    pairs (1, 4) and (2, 3) share a translational part and differ by the yaw
    part, which gives
    ``phi_ddot_1,4 = pair (Q1 + Q4) + coriolis_pair w (p2 + p3) -/+ spin e`` and
    ``phi_ddot_2,3 = pair (Q2 + Q3) - coriolis_pair w (p1 + p4) +/- spin e``,
    with ``e = (Q2 - Q1) + (Q4 - Q3)`` and ``w = (p2 - p1) + (p4 - p3)`` (the
    yaw rate times ``4 L / rho``). Written this way the loop of a rollout has
    four coefficients instead of seven, and its gradient accumulates four.
    With a lateral gain ``g_y != 1`` the forward and sideways parts no longer
    cancel between the pairs: ``phi_ddot_1,4`` gains ``cross (Q2 + Q3) +
    coriolis_cross w (p1 + p4)`` and ``phi_ddot_2,3`` gains ``cross (Q1 + Q4) -
    coriolis_cross w (p2 + p3)`` (both 0 for ``g_y = 1``), with ``w`` the yaw
    rate times ``4 L_g / rho``.
    """
    if c.com is not None:  # a centre-of-mass offset: J dV/dt from the body accelerations
        a_x, a_y, yaw = unstack(_body_acceleration(c, kinematics.body_velocity(c.k, c.k_beta, phi_dot, c.k_y),
                                                   phi_dot, tau, sign, slope))
        j_x, j_y, j_b = c.com[5:]
        t_x, t_y, t_b = j_x * a_x, j_y * a_y, j_b * yaw
        return jnp.stack([t_x - t_y - t_b, t_x + t_y + t_b, t_x + t_y - t_b, t_x - t_y + t_b])
    Q1, Q2, Q3, Q4 = unstack(reduced_torques(c, phi_dot, tau, sign, slope))
    p1, p2, p3, p4 = unstack(phi_dot)
    w = (p2 - p1) + (p4 - p3)  # in pairs: exactly 0 for mirror-symmetric wheel speeds
    yaw = c.spin * ((Q2 - Q1) + (Q4 - Q3))
    q14, q23, p14, p23 = Q1 + Q4, Q2 + Q3, p1 + p4, p2 + p3
    along = c.pair * q14 + c.cross * q23 + c.coriolis_pair * w * p23 + c.coriolis_cross * w * p14
    across = c.pair * q23 + c.cross * q14 - c.coriolis_pair * w * p14 - c.coriolis_cross * w * p23
    return jnp.stack([along - yaw, across + yaw, across - yaw, along + yaw])


def body_inverse_dynamics(params, v_body, v_body_dot, sign="smooth", slope=DEFAULT_SLOPE, null_space=0.0):
    """Torques (4,) [N m] that produce ``dV/dt`` at ``V``: the minimum-norm solution
    plus ``null_space * n``.

    All torques ``tau_min + lambda n`` (``n = [1, 1, -1, -1]``) give the same
    motion; ``tau_min`` is the one with no component along ``n``.

    Args:
        params: robot parameters (a single robot; ``vmap`` for a batch).
        v_body: (3,) ``V = [v_x, v_y, beta_dot]`` [m/s, m/s, rad/s].
        v_body_dot: (3,) ``dV/dt`` [m/s^2, m/s^2, rad/s^2].
        sign, slope: the friction sign, ``"smooth"`` (4.2, with ``slope`` [s/rad]) or ``"exact"``.
        null_space: coefficient [N m] of ``n`` added to the minimum-norm torques.

    Returns:
        (4,) driving torques [N m].
    """
    phi_dot = kinematics.inverse(params, v_body)
    if has_com_offset(params):  # the first moments' off-diagonal inertia: the full M_V
        F = matvec(mass_matrix(params), v_body_dot) + coriolis(params, v_body)
    else:
        F = body_mass_diagonal(params) * v_body_dot + coriolis(params, v_body)
    fr = rolling_friction_moment(params, phi_dot, sign, slope)
    if params.losses is not None:  # tau_loss; its body damping part J_od^T D V lies in range(J)
        fr = fr + _losses.loss_moments(params, phi_dot, sign, slope)
    n = kinematics.null_space_direction(dtype=jnp.result_type(fr))
    fr_range = fr - n * (n @ fr) / 4.0
    return kinematics.J_od(params).T @ F + fr_range + null_space * n


def inverse_dynamics(params, phi_dot, phi_ddot, sign="smooth", slope=DEFAULT_SLOPE, null_space=0.0):
    """Minimum-norm driving torques (4,) [N m] for wheel speeds and accelerations.

    The wheel quantities are read as the body motion ``V = J_od phi_dot``,
    ``dV/dt = J_od phi_ddot``. Add ``null_space * n`` with the argument of that
    name; see :func:`body_inverse_dynamics`.

    Args:
        params: robot parameters (a single robot; ``vmap`` for a batch).
        phi_dot: (4,) wheel speeds [rad/s].
        phi_ddot: (4,) wheel accelerations [rad/s^2].
        sign, slope: the friction sign, ``"smooth"`` (4.2, with ``slope`` [s/rad]) or ``"exact"``.
        null_space: coefficient [N m] of ``n`` to add.

    Returns:
        (4,) driving torques [N m].
    """
    Jod = kinematics.J_od(params)
    return body_inverse_dynamics(params, Jod @ phi_dot, Jod @ phi_ddot, sign, slope, null_space)


def forward_dynamics(params, phi_dot, tau, sign="smooth", slope=DEFAULT_SLOPE):
    """Wheel accelerations ``J dV/dt`` (4,) [rad/s^2] (they satisfy no slip),
    with ``V = J_od phi_dot``.

    Args:
        params: robot parameters (a single robot; ``vmap`` for a batch).
        phi_dot: (4,) wheel speeds [rad/s].
        tau: (4,) driving torques [N m].
        sign, slope: the friction sign, ``"smooth"`` (4.2, with ``slope`` [s/rad]) or ``"exact"``.

    Returns:
        (4,) wheel accelerations [rad/s^2] in the range of ``J``.

    Every term depends on ``phi_dot`` only through ``V`` (the friction acts on
    the wheel speeds ``J V``, as in :func:`inverse_dynamics`), so the two
    invert each other for every state, off the range of ``J`` too.
    """
    return wheel_acceleration(coefficients(params), project(phi_dot), tau, sign, slope)


def project(phi_dot):
    """``J J_od phi_dot``: wheel speeds ``(4, ...)`` (component-first) without their component along
    ``n = [1, 1, -1, -1]`` (the orthogonal projection onto the range of ``J``) [rad/s]."""
    p1, p2, p3, p4 = unstack(phi_dot)
    m = 0.25 * ((p1 + p2) - (p3 + p4))
    return jnp.stack([p1 - m, p2 - m, p3 + m, p4 + m])


def platform_acceleration_world(params, beta, v_world, tau, sign="smooth", slope=DEFAULT_SLOPE):
    """World-frame ``[x_ddot, y_ddot, beta_ddot]`` (3,) of the rigid model.

    Args:
        beta: heading [rad].
        v_world: (3,) ``[x_dot, y_dot, beta_dot]``.
        tau: (4,) torques [N m].
    """
    v_body = kinematics.world_to_body(beta, v_world)
    return kinematics.world_acceleration(beta, v_body, body_acceleration(params, v_body, tau, sign, slope))


def kinetic_energy(params, phi_dot):
    """``1/2 m_pc |v|^2 + 1/2 I_pc beta_dot^2 + 1/2 I_k |J V|^2`` [J] with ``V = J_od phi_dot``
    (``J``, ``J_od`` with the lateral gain), plus ``beta_dot (h_x v_y - h_y v_x)`` with a
    centre-of-mass offset (first moments ``h = m_pc c``, :func:`first_moments`).

    Args:
        params: robot parameters (a single robot; ``vmap`` for a batch).
        phi_dot: (4,) wheel speeds [rad/s], read through ``V = J_od phi_dot``.

    Returns:
        Scalar kinetic energy [J].
    """
    v = kinematics.J_od(params) @ phi_dot
    w = kinematics.J(params) @ v
    T = 0.5 * params.m_pc * (v[0] ** 2 + v[1] ** 2) + 0.5 * params.I_pc * v[2] ** 2 + 0.5 * params.I_k * (w @ w)
    if not has_com_offset(params):
        return T
    h_x, h_y = first_moments(params)
    return T + v[2] * (h_x * v[1] - h_y * v[0])
