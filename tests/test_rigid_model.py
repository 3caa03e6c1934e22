"""The rigid-body model (mecjax.models.rigid) against independent computations.

* an unconstrained Lagrangian of platform + wheel spins with the rolling
  constraints enforced by Lagrange multipliers (a KKT solve written here in
  numpy, with J typed in from (2.5)-(2.8)): the accelerations must match;
* closed-form motions: the free body (I_k = 0) goes straight, a coasting
  turn is a circle whose radius follows from the equations;
* the paper's model where they must agree (beta_dot = 0) and where they must
  differ (by m_pc beta_dot x v);
* conservation of kinetic energy, the work-energy balance, minimum-norm
  inverse dynamics (against numpy's lstsq), no slip, gradients.

See docs/rigid_body_model.md for the derivation these tests check.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

import mecjax
from mecjax import dynamics, kinematics
from mecjax.models import paper, rigid
from mecjax.trajectories import StraightLine, set_torques

N_VEC = np.array([1.0, 1.0, -1.0, -1.0])


# ----------------------------------------------------------------------------
# An independent reference: Lagrange multipliers on the unconstrained system.
def _J_np(p):
    """(2.5)-(2.8) typed in: rows are wheels 1..4, columns v_x, v_y, beta_dot."""
    rho, L = float(p.rho), float(p.L)
    return np.array([[1, -1, -L], [1, 1, L], [1, 1, -L], [1, -1, L]], dtype=float) / rho


def _kkt_acceleration(p, beta, v_world, tau, slope=10.0):
    """Accelerations of the 7 coordinates (x, y, beta, phi_1..4) from the
    unconstrained kinetic energy
    ``T = 1/2 m_pc (x_dot^2 + y_dot^2) + 1/2 I_pc beta_dot^2 + 1/2 I_k |phi_dot|^2``
    with the rolling constraints ``phi_dot = J T(beta) q_dot_pose`` enforced by
    multipliers: ``M q_ddot = F + A^T lam``, ``A q_ddot + A_dot q_dot = 0``.

    Returns (pose_ddot (3,), phi_ddot (4,), v_body_dot (3,)).
    """
    m_pc, I_pc, I_k = float(p.m_pc), float(p.I_pc), float(p.I_k)
    N_f = float(p.m_pc) * float(p.g) / 4.0 * float(p.f)
    c, s = math.cos(beta), math.sin(beta)
    T = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])  # world -> body
    bd = v_world[2]
    T_dot = bd * np.array([[-s, c, 0.0], [-c, -s, 0.0], [0.0, 0.0, 0.0]])
    Jn = _J_np(p)
    A = np.hstack([-Jn @ T, np.eye(4)])  # A q_dot = 0
    A_dot = np.hstack([-Jn @ T_dot, np.zeros((4, 4))])
    phi_dot = Jn @ T @ v_world
    q_dot = np.concatenate([v_world, phi_dot])
    M = np.diag([m_pc, m_pc, I_pc, I_k, I_k, I_k, I_k])
    F = np.concatenate([np.zeros(3), tau - N_f * np.tanh(0.5 * slope * phi_dot)])
    K = np.block([[M, A.T], [A, np.zeros((4, 4))]])
    sol = np.linalg.solve(K, np.concatenate([F, -A_dot @ q_dot]))
    q_ddot = sol[:7]
    v_body_dot = T @ q_ddot[:3] + T_dot @ v_world
    return q_ddot[:3], q_ddot[3:], v_body_dot


def _random_params(rng, I_k=None, f=None):
    p = mecjax.RobotParams.paper()
    scale = lambda: float(rng.uniform(0.6, 1.6))
    return p.replace(
        R=0.035 * scale(),
        r=0.015 * scale(),
        s_x=0.095 * scale(),
        s_y=0.158 * scale(),
        m_p=2.0 * scale(),
        m_k=0.4 * scale(),
        I_k=0.0005 * scale() if I_k is None else I_k,
        I_pzp=0.0178 * scale(),
        I_kzp=0.0139 * scale(),
        f=0.002 * scale() if f is None else f,
    )


@pytest.mark.parametrize("I_k", [None, 0.0])
def test_accelerations_match_lagrange_multipliers(I_k):
    rng = np.random.default_rng(0 if I_k is None else 1)
    for _ in range(10):
        p = _random_params(rng, I_k=I_k)
        beta = float(rng.uniform(-np.pi, np.pi))
        v_world = rng.normal(size=3) * np.array([0.5, 0.5, 2.0])
        tau = rng.normal(size=4) * 0.1
        pose_dd, phi_dd, vb_dot = _kkt_acceleration(p, beta, v_world, tau)
        v_body = kinematics.world_to_body(beta, jnp.asarray(v_world))
        np.testing.assert_allclose(rigid.body_acceleration(p, v_body, jnp.asarray(tau)), vb_dot, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(
            dynamics.platform_acceleration_world(p, beta, jnp.asarray(v_world), jnp.asarray(tau), model="rigid"),
            pose_dd,
            rtol=1e-10,
            atol=1e-12,
        )
        phi_dot = kinematics.inverse(p, v_body)
        np.testing.assert_allclose(
            dynamics.forward_dynamics(p, phi_dot, jnp.asarray(tau), model="rigid"), phi_dd, rtol=1e-10, atol=1e-10
        )


def test_issue_equations_written_out(params):
    """The three scalar equations of issue 3, term by term, at one state."""
    p = params
    v_x, v_y, bd = 0.3, -0.2, 0.7
    tau = np.array([0.05, -0.02, 0.03, 0.01])
    Q = tau - float(p.N) * float(p.f) * np.tanh(5.0 * np.asarray(kinematics.inverse(p, jnp.array([v_x, v_y, bd]))))
    rho, L, m_pc, I_pc, I_k = (float(getattr(p, k)) for k in ("rho", "L", "m_pc", "I_pc", "I_k"))
    me, Ie = m_pc + 4 * I_k / rho**2, I_pc + 4 * I_k * L**2 / rho**2
    expected = [
        ((Q[0] + Q[1] + Q[2] + Q[3]) / rho + m_pc * bd * v_y) / me,
        ((-Q[0] + Q[1] + Q[2] - Q[3]) / rho - m_pc * bd * v_x) / me,
        L * (-Q[0] + Q[1] - Q[2] + Q[3]) / rho / Ie,
    ]
    got = rigid.body_acceleration(p, jnp.array([v_x, v_y, bd]), jnp.asarray(tau))
    np.testing.assert_allclose(got, expected, rtol=1e-12)
    # J^T I_k J = (4 I_k / rho^2) diag(1, 1, L^2): the wheel-spin part of M_V.
    Jn = _J_np(p)
    np.testing.assert_allclose(I_k * Jn.T @ Jn, 4 * I_k / rho**2 * np.diag([1, 1, L**2]), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(rigid.mass_matrix(p), np.diag([me, me, Ie]), rtol=1e-12)
    # ... which is J^T M J of the paper's wheel-space mass matrix (3.27).
    np.testing.assert_allclose(Jn.T @ np.asarray(paper.mass_matrix(p)) @ Jn, np.diag([me, me, Ie]), rtol=1e-12, atol=1e-14)


# ----------------------------------------------------------------------------
# Where the two models agree and where they differ.
@pytest.mark.parametrize("alpha,beta0", [(math.pi / 6, -math.pi / 4), (-2.0, 0.4), (math.pi / 2, 0.0)])
def test_models_agree_on_straight_lines(alpha, beta0):
    p = mecjax.RobotParams.paper()  # with friction
    line = StraightLine(alpha=alpha, beta0=beta0, t_r=0.5, t_h=1.5, T=2.0, c=8.0)
    ts = jnp.linspace(0.0, 2.0, 101)
    tau_p = jax.jit(jax.vmap(set_torques(p, line.pose, model="paper")))(ts)
    tau_r = jax.jit(jax.vmap(set_torques(p, line.pose, model="rigid")))(ts)
    np.testing.assert_allclose(tau_r, tau_p, rtol=0, atol=1e-14)
    pose0, pose_dot0, _ = mecjax.trajectories.pose_derivatives(line.pose, ts[0])
    s0 = mecjax.State.from_world(p, pose0, pose_dot0)
    out = {m: mecjax.rollout(p, s0, tau_p, 0.02, model=m, hold="linear") for m in ("paper", "rigid")}
    np.testing.assert_allclose(out["rigid"].pose, out["paper"].pose, rtol=0, atol=1e-13)
    np.testing.assert_allclose(out["rigid"].phi_dot, out["paper"].phi_dot, rtol=0, atol=1e-12)
    np.testing.assert_allclose(out["rigid"].v_body[:, 2], 0.0, atol=1e-14)
    # ... and both follow the set line (up to the linear hold's O(dt^2) error).
    set_pose = jax.vmap(line.pose)(out["rigid"].t)
    np.testing.assert_allclose(out["rigid"].pose, set_pose, atol=2e-4)


def test_models_agree_for_any_non_turning_torques():
    """Open-loop torques ``a [1,1,1,1] + b [-1,1,1,-1]`` (no yaw moment, no n part)
    from a sideways-moving start: beta_dot stays 0 and the models agree."""
    p = mecjax.RobotParams.paper()
    t = jnp.linspace(0, 1.5, 76)
    a = 0.06 * jnp.sin(3 * t)
    b = 0.04 * jnp.cos(2 * t)
    tau = a[:, None] * jnp.ones(4) + b[:, None] * jnp.array([-1.0, 1.0, 1.0, -1.0])
    s0 = mecjax.State.from_body(p, jnp.array([0.1, -0.2, 0.8]), jnp.array([0.1, -0.3, 0.0]))
    tp = mecjax.rollout(p, s0, tau, 0.02, model="paper")
    tr = mecjax.rollout(p, s0, tau, 0.02, model="rigid")
    np.testing.assert_allclose(tr.v_body[:, 2], 0.0, atol=1e-15)
    np.testing.assert_allclose(tr.pose, tp.pose, atol=1e-13)
    np.testing.assert_allclose(tr.phi_dot, tp.phi_dot, atol=1e-12)


def test_difference_is_the_coriolis_force():
    rng = np.random.default_rng(3)
    for _ in range(10):
        p = _random_params(rng)
        V = rng.normal(size=3) * np.array([0.5, 0.5, 1.5])
        tau = rng.normal(size=4) * 0.1
        M_V = np.diag(np.asarray(rigid.mass_matrix(p)))
        expected = float(p.m_pc) * V[2] * np.array([-V[1], V[0], 0.0])
        a_p = np.asarray(paper.body_acceleration(p, jnp.asarray(V), jnp.asarray(tau)))
        a_r = np.asarray(rigid.body_acceleration(p, jnp.asarray(V), jnp.asarray(tau)))
        np.testing.assert_allclose(M_V * (a_p - a_r), expected, rtol=1e-10, atol=1e-14)
        # Inverse dynamics of one motion: J^T (tau_rigid - tau_paper) is that force.
        phi_dot = kinematics.inverse(p, jnp.asarray(V))
        phi_ddot = kinematics.inverse(p, jnp.asarray(rng.normal(size=3)))
        t_p = dynamics.inverse_dynamics(p, phi_dot, phi_ddot, model="paper")
        t_r = dynamics.inverse_dynamics(p, phi_dot, phi_ddot, model="rigid")
        np.testing.assert_allclose(_J_np(p).T @ np.asarray(t_r - t_p), expected, rtol=1e-10, atol=1e-14)
        # World frame: the same force, rotated.
        beta = float(rng.uniform(-3, 3))
        vw = kinematics.body_to_world(beta, jnp.asarray(V))
        d = dynamics.platform_acceleration_world(p, beta, vw, jnp.asarray(tau), model="paper") - (
            dynamics.platform_acceleration_world(p, beta, vw, jnp.asarray(tau), model="rigid")
        )
        np.testing.assert_allclose(
            np.asarray(d), np.asarray(kinematics.body_to_world(beta, jnp.asarray(expected / M_V))), atol=1e-12
        )


# ----------------------------------------------------------------------------
# Closed-form motions.
def test_free_body_goes_straight_while_spinning():
    p = mecjax.RobotParams.paper(I_k=0.0, f=0.0)
    v_world = jnp.array([0.3, -0.4, 2.0])
    s0 = mecjax.State.from_world(p, jnp.array([0.2, 0.1, 0.5]), v_world)
    # RK4 turns V at the yaw rate with a relative error ~ (beta_dot dt)^4 / 120
    # per unit angle: with dt = 2 ms that is ~1e-11 over 3 s, i.e. rounding level.
    dt, n = 0.002, 1500
    traj = mecjax.rollout(p, s0, jnp.zeros((n, 4)), dt, model="rigid")
    vw = traj.v_world()
    np.testing.assert_allclose(vw, jnp.broadcast_to(v_world, vw.shape), rtol=0, atol=1e-10)
    expected = s0.pose + traj.t[:, None] * v_world
    np.testing.assert_allclose(traj.pose, expected, rtol=0, atol=1e-10)
    assert float(traj.pose[-1, 2] - traj.pose[0, 2]) == pytest.approx(6.0, abs=1e-12)


def _circle(v, omega, t):
    """Path from the origin, heading along x, velocity turning at ``omega``."""
    return np.stack([v / omega * np.sin(omega * t), v / omega * (1 - np.cos(omega * t))], axis=-1)


def test_coasting_turn_paper_circle_vs_rigid_circle():
    """Issue 3's example: 0.5 m/s while turning 1 rad/s, no torque, no friction.

    Paper model: the body velocity is constant in the body frame, so S drives
    a circle of radius v / beta_dot = 0.5 m. Rigid model:
    ``m_e dv/dt = -m_pc beta_dot x v`` turns v in the body frame at
    ``(m_pc/m_e) beta_dot``, so in the world frame at
    ``omega = beta_dot (m_e - m_pc)/m_e = beta_dot (4 I_k/rho^2)/m_e``: a much wider circle.
    """
    p = mecjax.RobotParams.paper(f=0.0)
    v, bd = 0.5, 1.0
    s0 = mecjax.State.from_body(p, jnp.zeros(3), jnp.array([v, 0.0, bd]))
    traj = {m: mecjax.rollout(p, s0, jnp.zeros((300, 4)), 0.01, model=m) for m in ("paper", "rigid")}
    t = np.asarray(traj["paper"].t)
    m_e = float(p.m_pc + 4 * p.I_k / p.rho**2)
    omega_rigid = bd * (m_e - float(p.m_pc)) / m_e
    assert omega_rigid == pytest.approx(0.8 / 4.4, rel=1e-12)  # paper values
    np.testing.assert_allclose(traj["paper"].pose[:, :2], _circle(v, bd, t), atol=1e-9)
    np.testing.assert_allclose(traj["rigid"].pose[:, :2], _circle(v, omega_rigid, t), atol=1e-9)
    drift = np.linalg.norm(np.asarray(traj["paper"].pose[-1, :2] - traj["rigid"].pose[-1, :2]))
    closed = np.linalg.norm(_circle(v, bd, 3.0) - _circle(v, omega_rigid, 3.0))
    assert drift == pytest.approx(closed, abs=1e-8)
    assert 1.4 < drift < 1.6  # "about 1.5 m within 3 s"
    # Both keep the speed and the yaw rate.
    for m in traj:
        np.testing.assert_allclose(np.linalg.norm(traj[m].v_body[:, :2], axis=1), v, atol=1e-10)
        np.testing.assert_allclose(traj[m].v_body[:, 2], bd, atol=1e-12)


# ----------------------------------------------------------------------------
# Energy.
def _hand_energy(p, V, phi_dot):
    return 0.5 * p.m_pc * (V[..., 0] ** 2 + V[..., 1] ** 2) + 0.5 * p.I_pc * V[..., 2] ** 2 + 0.5 * p.I_k * jnp.sum(
        phi_dot**2, axis=-1
    )


def test_kinetic_energy_formula(params):
    V = jnp.array([0.4, -0.3, 1.1])
    phi_dot = kinematics.inverse(params, V)
    e = _hand_energy(params, V, phi_dot)
    assert float(dynamics.kinetic_energy(params, phi_dot, model="rigid")) == pytest.approx(float(e), rel=1e-13)
    assert float(dynamics.kinetic_energy(params, phi_dot, model="paper")) == pytest.approx(float(e), rel=1e-13)
    # 1/2 V^T M_V V, with M_V the body-space mass matrix.
    assert float(0.5 * V @ rigid.mass_matrix(params) @ V) == pytest.approx(float(e), rel=1e-13)


@pytest.mark.parametrize("model", ["rigid", "paper"])
def test_energy_conserved_without_friction_and_torque(model):
    p = mecjax.RobotParams.paper(f=0.0)
    s0 = mecjax.State.from_body(p, jnp.zeros(3), jnp.array([0.4, -0.3, 1.7]))
    traj = mecjax.rollout(p, s0, jnp.zeros((300, 4)), 0.01, model=model)
    e = jax.vmap(lambda w: dynamics.kinetic_energy(p, w, model=model))(traj.phi_dot)
    np.testing.assert_allclose(e, e[0], rtol=1e-9)
    np.testing.assert_allclose(e, _hand_energy(p, traj.v_body, traj.phi_dot), rtol=1e-12)


def test_work_energy_balance_with_torque_and_friction():
    """``T(t) - T(0) = int (tau . phi_dot - N f sgn(phi_dot) . phi_dot) dt`` (Simpson's rule).

    A gentle sign slope (1 s/rad) keeps the friction power smooth where a
    wheel reverses, so that Simpson's rule on the samples converges fast.
    """
    p = mecjax.RobotParams.paper(f=0.02)
    slope = 1.0

    def tau_fn(t):
        return 0.05 * jnp.array([jnp.sin(2 * t), 0.5 + jnp.cos(3 * t), -0.3, jnp.sin(t + 1.0)])

    s0 = mecjax.State.from_body(p, jnp.zeros(3), jnp.array([0.3, 0.1, 0.8]))
    dt, n = 0.0025, 800  # Simpson's error ~5e-9 J here (it falls as dt^4)
    traj = mecjax.rollout(p, s0, tau_fn, dt, n_steps=n, model="rigid", slope=slope)
    tau = jax.vmap(tau_fn)(traj.t)
    drive, fric = jax.vmap(lambda w, u: dynamics.power(p, w, u, slope=slope))(traj.phi_dot, tau)
    pw = np.asarray(drive - fric)
    work = dt / 3 * (pw[0] + pw[-1] + 4 * pw[1:-1:2].sum() + 2 * pw[2:-1:2].sum())
    e = np.asarray(jax.vmap(lambda w: dynamics.kinetic_energy(p, w, model="rigid"))(traj.phi_dot))
    assert abs(e[-1] - e[0]) > 1e-3  # the balance is not trivially 0 = 0
    assert e[-1] - e[0] == pytest.approx(work, rel=1e-7)
    assert float(np.sum(fric)) > 0  # friction dissipates


# ----------------------------------------------------------------------------
# Inverse dynamics, the null space, no slip.
def test_inverse_dynamics_minimum_norm_and_round_trip():
    rng = np.random.default_rng(5)
    n = jnp.asarray(N_VEC)
    for sign in ("smooth", "exact"):
        p = _random_params(rng)
        V = jnp.asarray(rng.normal(size=3))
        Vd = jnp.asarray(rng.normal(size=3))
        phi_dot, phi_ddot = kinematics.inverse(p, V), kinematics.inverse(p, Vd)
        tau = dynamics.inverse_dynamics(p, phi_dot, phi_ddot, model="rigid", sign=sign)
        assert abs(float(dynamics.null_space_component(tau))) < 1e-15
        # Independent: min-norm solution of J^T (tau - friction) = M_V dV/dt + C(V).
        fr = dynamics.rolling_friction_moment(p, phi_dot, sign)
        M_V = np.asarray(rigid.mass_matrix(p))
        V_ = np.asarray(V)
        b = M_V @ np.asarray(Vd) + float(p.m_pc) * V_[2] * np.array([-V_[1], V_[0], 0.0]) + _J_np(p).T @ np.asarray(fr)
        tau_ls = np.linalg.lstsq(_J_np(p).T, b, rcond=None)[0]
        np.testing.assert_allclose(tau, tau_ls, rtol=1e-10, atol=1e-14)
        # The null-space choice adds lambda n and changes nothing in the motion.
        tau_l = dynamics.inverse_dynamics(p, phi_dot, phi_ddot, model="rigid", sign=sign, null_space=0.7)
        np.testing.assert_allclose(tau_l - tau, 0.7 * n, atol=1e-14)
        assert float(dynamics.null_space_component(tau_l)) == pytest.approx(0.7, abs=1e-14)
        for t_ in (tau, tau_l):
            np.testing.assert_allclose(
                dynamics.forward_dynamics(p, phi_dot, t_, model="rigid", sign=sign), phi_ddot, rtol=1e-11, atol=1e-11
            )
        # Wheel accelerations off the range of J are read through J_od.
        off = phi_ddot + 3.0 * n
        np.testing.assert_allclose(
            dynamics.inverse_dynamics(p, phi_dot, off, model="rigid", sign=sign), tau, atol=1e-13
        )
    with pytest.raises(ValueError, match="null_space"):
        dynamics.inverse_dynamics(p, phi_dot, phi_ddot, model="paper", null_space=1.0)


def test_forward_dynamics_satisfies_no_slip():
    rng = np.random.default_rng(6)
    p = mecjax.RobotParams.paper()
    for _ in range(5):
        phi_dot = jnp.asarray(rng.normal(size=4) * 10)  # even with an n part
        tau = jnp.asarray(rng.normal(size=4) * 0.1)
        acc = dynamics.forward_dynamics(p, phi_dot, tau, model="rigid")
        assert abs(float(kinematics.slip_residual(acc))) < 1e-12
        # The paper's model, by contrast, accelerates along n.
        assert abs(float(kinematics.slip_residual(dynamics.forward_dynamics(p, phi_dot, tau, model="paper")))) > 1e-6
    s0 = mecjax.State.from_body(p, jnp.zeros(3), jnp.array([0.2, 0.3, -1.0]))
    traj = mecjax.rollout(p, s0, jnp.asarray(rng.normal(size=(50, 4)) * 0.1), 0.01, model="rigid")
    np.testing.assert_allclose(jax.vmap(kinematics.slip_residual)(traj.phi_dot), 0.0, atol=1e-13)


def test_null_space_torque_moves_nothing_in_either_model():
    """``tau = lambda n`` with f = 0: rigid model: nothing happens; paper model:
    the platform stays, the wheels counter-spin, ``d slip_residual/dt = lambda / I_k``."""
    p = mecjax.RobotParams.paper(f=0.0)
    lam = 0.01
    tau = jnp.tile(lam * jnp.asarray(N_VEC), (100, 1))
    s0 = mecjax.State.zeros(jnp.float64)
    tr = mecjax.rollout(p, s0, tau, 0.01, model="rigid")
    np.testing.assert_allclose(tr.phi_dot, 0.0, atol=1e-15)
    np.testing.assert_allclose(tr.pose, 0.0, atol=1e-15)
    tp = mecjax.rollout(p, s0, tau, 0.01, model="paper")
    np.testing.assert_allclose(tp.pose, 0.0, atol=1e-14)
    np.testing.assert_allclose(jax.vmap(kinematics.slip_residual)(tp.phi_dot), lam / float(p.I_k) * tp.t, rtol=1e-10)


# ----------------------------------------------------------------------------
# Gradients and dtypes.
def _turn_loss(params, model="rigid"):
    s0 = mecjax.State.from_body(params, jnp.zeros(3), jnp.array([0.4, 0.1, 1.0]))
    t = jnp.arange(15) * 0.02
    tau = 0.05 * jnp.stack([jnp.sin(3 * t), jnp.cos(2 * t), 0.3 + 0 * t, -jnp.sin(t)], axis=1)
    # Semi-implicit Euler: the same model functions as RK4 at a quarter of the
    # graph, so the jvp/vjp compilations stay short on the shared machine.
    traj = mecjax.rollout(params, s0, tau, 0.02, model=model, method="semi_implicit_euler")
    return jnp.sum(traj.pose[-1] ** 2) + jnp.sum(traj.v_body[-1] ** 2)


def test_gradients_of_rigid_rollout_at_free_body_limit():
    """d loss / d params (all eleven fields), at I_k = 0 and while turning, so the
    Coriolis path and the wheel-spin inertia's first-order effect are both exercised."""
    p = mecjax.RobotParams.paper(I_k=0.0).astype(jnp.float64)
    check_grads(_turn_loss, (p,), order=1, modes=("fwd", "rev"), eps=1e-6, atol=1e-6, rtol=1e-6)
    g = jax.grad(_turn_loss)(p)
    assert all(np.isfinite(float(getattr(g, k))) for k in mecjax.params.FIELDS)
    assert abs(float(g.I_k)) > 0 and abs(float(g.m_p)) > 0


def test_gradients_of_coriolis_path():
    p = mecjax.RobotParams.paper(I_k=0.0).astype(jnp.float64)
    V = jnp.array([0.4, -0.2, 1.3])
    tau = jnp.array([0.02, -0.01, 0.03, 0.0])
    acc = jax.jit(lambda q, v: rigid.body_acceleration(q, v, tau))
    check_grads(acc, (p, V), order=1, modes=("fwd", "rev"), eps=1e-6)
    inv = jax.jit(lambda q, v, a: rigid.body_inverse_dynamics(q, v, a))
    check_grads(inv, (p, V, jnp.array([0.1, 0.2, -0.3])), order=1, modes=("fwd", "rev"), eps=1e-6)
    # d(acceleration)/d(beta_dot) at v: the Coriolis part -m_pc [-v_y, v_x] / m_e, by hand.
    jac = jax.jacfwd(acc, argnums=1)(p.replace(f=0.0), V)
    m_e = float(p.m_pc)  # I_k = 0
    np.testing.assert_allclose(jac[:2, 2], -float(p.m_pc) / m_e * np.array([-V[1], V[0]]), rtol=1e-12)


def test_float32_rigid_rollout():
    p32 = mecjax.RobotParams.paper().astype(jnp.float32)
    s0 = mecjax.State.from_body(p32, jnp.zeros(3, jnp.float32), jnp.array([0.5, 0.0, 1.0], jnp.float32))
    tau = jnp.full((100, 4), 0.01, jnp.float32)
    t32 = mecjax.rollout(p32, s0, tau, 0.01, model="rigid")
    assert t32.pose.dtype == jnp.float32 and t32.phi_dot.dtype == jnp.float32
    p64 = mecjax.RobotParams.paper().astype(jnp.float64)
    s64 = jax.tree_util.tree_map(lambda x: x.astype(jnp.float64), s0)
    t64 = mecjax.rollout(p64, s64, tau.astype(jnp.float64), 0.01, model="rigid")
    np.testing.assert_allclose(t32.pose, t64.pose, atol=1e-4)
