"""A small rigid-body model of the robot with effects the estimators' rigid model lacks.

Used by ``experiments/mismatch_study.py`` to make recordings from physics
that the identification's rigid model does not contain. The platform (all
masses, wheels included) is one rigid body of mass ``m_pc`` whose centre of
mass sits at ``c = (c_x, c_y)`` [m] in the body frame from the centre S of
the wheel layout, with yaw inertia ``I_S`` about S; each wheel spins with
inertia ``I_k``. With the body-frame velocity ``V = [v_x, v_y, beta_dot]`` at S
(Newton-Euler about S, ``a_S = [dv_x/dt - w v_y, dv_y/dt + w v_x]``, ``w = beta_dot``):

    m (a_x - dw/dt c_y - w^2 c_x)                     = F_x
    m (a_y + dw/dt c_x - w^2 c_y)                     = F_y
    I_S dw/dt + m (c_x a_y - c_y a_x)                 = M_z

and the wheels obey no slip ``phi_dot = K V`` with ``K`` the ideal wheel's
(2.11) with the lever ``s_x / g_y + s_y``, times ``diag(1, 1/g_y, 1)`` (``g_y``
the lateral kinematic gain: ``g_y < 1`` makes the robot move sideways, and
turn through the ``s_x`` share of its lever, ``g_y`` times as far per wheel
turn as the ideal wheel, as finite rollers do: no slip along the contacting
roller divides the contact's sideways velocity ``v_y + beta_dot x_i`` by
``g_y``). Lagrange-d'Alembert with these constraints gives

    (M_S + I_k K^T K) dV/dt + bias(V) = K^T Q,
    Q_i = tau_i(t - delay) + A_i sin(n_r phi_i + theta_i) - N_i f_i sgn(phi_dot_i) - b_i phi_dot_i

(``M_S`` the 3x3 rigid-body inertia about S, ``bias`` the velocity products
above). The normal loads follow the centre of mass by statics with equal
suspension stiffness, ``N_i = m g / 4 (1 + sx_i c_x / s_x + sy_i c_y / s_y)``
(wheel ``i`` at ``(sx_i s_x, sy_i s_y)``, signs ``WHEEL_SIGNS``), which
sums to ``m g`` and balances the weight's moments. With ``c = 0``,
``g_y = 1``, equal ``f_i``, ``b = 0``, ``A = 0`` this is the rigid model of
``mecjax.models.rigid`` (tested in ``tests/test_mismatch_study.py``).

Integration: classical RK4 at the sample interval, each torque sample held
over its interval (zero-order hold), as ``mecjax.simulation.simulate_recording``
does; ``N`` samples give the ``N`` states at which they were applied.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

WHEEL_SIGNS = ((1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0))  # (x, y) of wheels 1..4 (FL, FR, RL, RR)


@dataclasses.dataclass(frozen=True)
class Effects:
    """The unmodelled effects (all off by default: then the rigid model).

    Attributes:
        com_offset: ``(c_x, c_y)`` [m], the centre of mass from S in the body frame.
        lateral_gain: ``g_y`` [-], sideways displacement per wheel turn relative to the ideal wheel.
        friction_scale: (4,) factors on ``f`` per wheel [-].
        viscous: (4,) or scalar viscous wheel friction ``b_i`` [N m s/rad].
        ripple: (4,) or scalar amplitude of the roller-passing torque on the wheels [N m].
        ripple_phase: (4,) phases ``theta_i`` [rad].
        n_rollers: rollers per wheel (the ripple's order in ``phi``).
    """

    com_offset: tuple = (0.0, 0.0)
    lateral_gain: float = 1.0
    friction_scale: tuple = (1.0, 1.0, 1.0, 1.0)
    viscous: float | tuple = 0.0
    ripple: float | tuple = 0.0
    ripple_phase: tuple = (0.0, 0.0, 0.0, 0.0)
    n_rollers: int = 12


def normal_loads(params, com_offset) -> np.ndarray:
    """Wheel normal loads ``N_i`` (4,) [N] for a centre of mass at ``com_offset`` (c_x, c_y) [m] from S."""
    m, g = float(params.m_pc), float(params.g)
    s_x, s_y = float(params.s_x), float(params.s_y)
    c_x, c_y = (float(v) for v in com_offset)
    return np.array([m * g / 4.0 * (1.0 + sx * c_x / s_x + sy * c_y / s_y) for sx, sy in WHEEL_SIGNS])


def _constants(params, effects: Effects, slope):
    from mecjax import kinematics

    m = float(params.m_pc)
    c_x, c_y = (float(v) for v in effects.com_offset)
    I_S = float(params.I_pc)
    M_S = np.array([[m, 0.0, -m * c_y], [0.0, m, m * c_x], [-m * c_y, m * c_x, I_S]])
    g_y = float(effects.lateral_gain)
    ideal = params.replace(s_x=float(params.s_x) / g_y, lateral_gain=1.0)  # the lever s_x/g_y + s_y
    K = np.asarray(kinematics.J(ideal), dtype=np.float64) @ np.diag([1.0, 1.0 / g_y, 1.0])
    M = M_S + float(params.I_k) * K.T @ K
    friction = normal_loads(params, effects.com_offset) * float(params.f) * np.asarray(effects.friction_scale, float)
    return dict(
        m=m, c_x=c_x, c_y=c_y, K=jnp.asarray(K), M_inv=jnp.asarray(np.linalg.inv(M)),
        friction=jnp.asarray(friction), viscous=jnp.asarray(np.broadcast_to(np.asarray(effects.viscous, float), 4)),
        ripple=jnp.asarray(np.broadcast_to(np.asarray(effects.ripple, float), 4)),
        phase=jnp.asarray(np.asarray(effects.ripple_phase, float)), n_r=float(effects.n_rollers), slope=float(slope),
    )


def _derivative(k, y, tau):
    phi, V = y[:4], y[4:7]  # then, when the state carries it, the pose [x, y, beta]
    phi_dot = k["K"] @ V
    Q = (tau + k["ripple"] * jnp.sin(k["n_r"] * phi + k["phase"])
         - k["friction"] * jnp.tanh(0.5 * k["slope"] * phi_dot) - k["viscous"] * phi_dot)
    v_x, v_y, w = V[0], V[1], V[2]
    m, c_x, c_y = k["m"], k["c_x"], k["c_y"]
    bias = jnp.stack([-m * w * v_y - m * w**2 * c_x, m * w * v_x - m * w**2 * c_y, m * (c_x * w * v_x + c_y * w * v_y)])
    out = [phi_dot, k["M_inv"] @ (k["K"].T @ Q - bias)]
    if y.shape[0] == 10:
        c, s = jnp.cos(y[9]), jnp.sin(y[9])
        out.append(jnp.stack([c * v_x - s * v_y, s * v_x + c * v_y, w]))
    return jnp.concatenate(out)


@jax.jit
def _rk4_scan(k, y0, tau, dt):
    def step(y, u):
        f = functools.partial(_derivative, k)
        k1 = f(y, u)
        k2 = f(y + 0.5 * dt * k1, u)
        k3 = f(y + 0.5 * dt * k2, u)
        k4 = f(y + dt * k3, u)
        return y + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4), y

    _, ys = jax.lax.scan(step, y0, tau)
    return ys


def simulate(params, tau_acting, dt, effects: Effects = Effects(), phi0=None, v_body0=None, slope=10.0,
             with_pose=False):
    """Simulate under the torque samples that act on the wheels (zero-order hold).

    Args:
        params: :class:`mecjax.RobotParams` (one robot; ``I_pc`` is the yaw inertia about S).
        tau_acting: (N, 4) torques [N m] acting over ``[t_k, t_k + dt)``.
        dt: sample interval and step [s].
        effects: :class:`Effects`.
        phi0: (4,) initial wheel angles [rad] (default 0).
        v_body0: (3,) initial body velocity ``[v_x, v_y, beta_dot]`` [m/s, m/s, rad/s] (default rest).
        slope: slope of the smooth friction sign (4.2) [s/rad].

        with_pose: also return the pose of S, integrated from the origin.

    Returns:
        ``(phi, phi_dot)``, each (N, 4) [rad, rad/s], at the N sample times at which the torques were applied;
        with ``with_pose``, ``(phi, phi_dot, pose)`` with ``pose`` (N, 3) ``[x, y, beta]`` [m, m, rad].
    """
    k = _constants(params, effects, slope)
    phi0 = np.zeros(4) if phi0 is None else np.asarray(phi0, float)
    v0 = np.zeros(3) if v_body0 is None else np.asarray(v_body0, float)
    ys = np.asarray(_rk4_scan(k, jnp.asarray(np.concatenate([phi0, v0, np.zeros(3)])),
                              jnp.asarray(tau_acting, jnp.float64), jnp.asarray(float(dt))))
    out = ys[:, :4], ys[:, 4:7] @ np.asarray(k["K"]).T
    return (*out, ys[:, 7:10]) if with_pose else out
