"""The lateral kinematic gain ``RobotParams.lateral_gain`` (g_y) against independent references.

* the kinematics typed in from the wheels' contact velocities with the
  contacting roller's no-slip condition ``rho phi_dot = u_x -+ u_y / g_y``;
* the rigid model's accelerations against a KKT solve of the unconstrained
  Lagrangian (platform + wheel spins) with those constraints enforced by
  multipliers (numpy, written here);
* the work-energy balance of a rollout, finite-difference gradients in g_y,
  minimum-norm inverse dynamics against numpy's lstsq;
* the roller-count formula against numeric quadrature of the tilted roller.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import integrate

import mecjax
from mecjax import dynamics, kinematics
from mecjax.models import rigid

N_VEC = np.array([1.0, 1.0, -1.0, -1.0])
WHEELS = ((1, 1), (1, -1), (-1, 1), (-1, -1))  # (x, y) signs of wheels 1..4: FL, FR, RL, RR
ROLLER = (-1, 1, 1, -1)  # the sign of u_y in each wheel's no-slip condition (2.1)-(2.4)


def _J_contact(p, g):
    """Rows: ``rho phi_dot_i = u_x + ROLLER_i u_y / g`` with ``u = [v_x - w y_i, v_y + w x_i]``."""
    rho, s_x, s_y = float(p.rho), float(p.s_x), float(p.s_y)
    rows = []
    for (sx, sy), c in zip(WHEELS, ROLLER):
        x_i, y_i = sx * s_x, sy * s_y
        # u_x = v_x - w y_i;  u_y = v_y + w x_i
        rows.append([1.0, c / g, -y_i + c * x_i / g])
    return np.array(rows) / rho


def _kkt_body_acceleration(p, g, v_body, tau, slope=10.0):
    """dV/dt from the 7-coordinate Lagrangian (world pose, wheel angles) with the constraints as multipliers."""
    m_pc, I_pc, I_k = float(p.m_pc), float(p.I_pc), float(p.I_k)
    N_f = float(p.m_pc) * float(p.g) / 4.0 * float(p.f)
    beta = 0.7
    c, s = math.cos(beta), math.sin(beta)
    T = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])  # world -> body
    v_world = T.T @ v_body
    bd = v_world[2]
    T_dot = bd * np.array([[-s, c, 0.0], [-c, -s, 0.0], [0.0, 0.0, 0.0]])
    Jn = _J_contact(p, g)
    A = np.hstack([-Jn @ T, np.eye(4)])
    A_dot = np.hstack([-Jn @ T_dot, np.zeros((4, 4))])
    phi_dot = Jn @ v_body
    q_dot = np.concatenate([v_world, phi_dot])
    M = np.diag([m_pc, m_pc, I_pc, I_k, I_k, I_k, I_k])
    F = np.concatenate([np.zeros(3), tau - N_f * np.tanh(0.5 * slope * phi_dot)])
    K = np.block([[M, A.T], [A, np.zeros((4, 4))]])
    q_ddot = np.linalg.solve(K, np.concatenate([F, -A_dot @ q_dot]))[:7]
    return T @ q_ddot[:3] + T_dot @ v_world, q_ddot[3:]


def _robot(rng, g):
    p = mecjax.RobotParams.paper()
    k = lambda: float(rng.uniform(0.7, 1.4))
    return p.replace(s_x=0.095 * k(), s_y=0.158 * k(), m_p=2.0 * k(), I_k=5e-4 * k(), I_kzp=0.0139 * k(),
                     lateral_gain=g)


@pytest.mark.parametrize("g", [0.9885, 0.95, 1.03])
def test_kinematics_follow_the_contact_condition(g):
    p = _robot(np.random.default_rng(0), g)
    Jc = _J_contact(p, g)
    np.testing.assert_allclose(kinematics.J(p), Jc, rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(kinematics.J_od(p), np.linalg.pinv(Jc), rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(kinematics.J(p).T @ N_VEC, 0.0, atol=1e-12)  # same null space
    V = np.array([0.3, -0.2, 0.9])
    np.testing.assert_allclose(kinematics.inverse(p, V), Jc @ V, rtol=1e-13)
    np.testing.assert_allclose(kinematics.forward(p, Jc @ V), V, rtol=1e-12)
    # A pure sideways move: g_y times as far per wheel turn as the ideal wheel.
    ideal = p.replace(lateral_gain=1.0)
    w = kinematics.inverse(ideal, np.array([0.0, 1.0, 0.0]))
    assert float(kinematics.forward(p, w)[1]) == pytest.approx(g, rel=1e-13)
    # and turns through the s_x share of its lever s_x/g + s_y.
    w = kinematics.inverse(ideal, np.array([0.0, 0.0, 1.0]))
    L = float(p.s_x + p.s_y)
    assert float(kinematics.forward(p, w)[2]) == pytest.approx(L / (float(p.s_x) / g + float(p.s_y)), rel=1e-13)


@pytest.mark.parametrize("g", [0.9885, 0.93, 1.02])
def test_rigid_accelerations_match_lagrange_multipliers(g):
    rng = np.random.default_rng(1)
    for _ in range(5):
        p = _robot(rng, g)
        v_body = rng.normal(size=3) * np.array([0.5, 0.5, 2.0])
        tau = rng.normal(size=4) * 0.1
        vb_dot, phi_dd = _kkt_body_acceleration(p, g, v_body, tau)
        np.testing.assert_allclose(rigid.body_acceleration(p, jnp.asarray(v_body), jnp.asarray(tau)), vb_dot,
                                   rtol=1e-10, atol=1e-12)
        phi_dot = _J_contact(p, g) @ v_body
        np.testing.assert_allclose(dynamics.forward_dynamics(p, jnp.asarray(phi_dot), jnp.asarray(tau), model="rigid"),
                                   phi_dd, rtol=1e-10, atol=1e-10)
        # Inverse dynamics: the minimum-norm torques (numpy lstsq) that give the KKT acceleration.
        F = np.asarray(rigid.mass_matrix(p)) @ vb_dot + np.asarray(rigid.coriolis(p, jnp.asarray(v_body)))
        fr = float(p.N * p.f) * np.tanh(5.0 * phi_dot)
        tau_min = np.linalg.lstsq(_J_contact(p, g).T, F + _J_contact(p, g).T @ fr, rcond=None)[0]
        got = rigid.body_inverse_dynamics(p, jnp.asarray(v_body), jnp.asarray(vb_dot))
        np.testing.assert_allclose(got, tau_min, rtol=1e-9, atol=1e-12)


def test_mass_matrix_is_the_lagrangian_one():
    p = _robot(np.random.default_rng(2), 0.9885)
    Jc = _J_contact(p, 0.9885)
    M = np.diag([float(p.m_pc), float(p.m_pc), float(p.I_pc)]) + float(p.I_k) * Jc.T @ Jc
    np.testing.assert_allclose(rigid.mass_matrix(p), M, rtol=1e-13, atol=1e-16)
    assert float(rigid.mass_matrix(p)[1, 1]) > float(rigid.mass_matrix(p)[0, 0])  # sideways heavier


def test_work_energy_balance_and_gradient_in_g():
    g = 0.96
    p = mecjax.RobotParams.paper(f=0.02, lateral_gain=g)
    slope = 1.0

    def tau_fn(t):
        return 0.05 * jnp.array([jnp.sin(2 * t), 0.5 + jnp.cos(3 * t), -0.3, jnp.sin(t + 1.0)])

    s0 = mecjax.State.from_body(p, jnp.zeros(3), jnp.array([0.3, 0.1, 0.8]))
    dt, n = 0.005, 200
    traj = mecjax.rollout(p, s0, tau_fn, dt, n_steps=n, model="rigid", slope=slope)
    np.testing.assert_allclose(traj.phi_dot @ N_VEC, 0.0, atol=1e-12)  # no slip with the gain's kinematics
    tau = jax.vmap(tau_fn)(traj.t)
    pw = np.asarray(jnp.sum(tau * traj.phi_dot, axis=1) - float(p.N * p.f) * jnp.sum(
        jnp.tanh(0.5 * slope * traj.phi_dot) * traj.phi_dot, axis=1))
    work = dt / 3 * (pw[0] + pw[-1] + 4 * pw[1:-1:2].sum() + 2 * pw[2:-1:2].sum())
    V = np.asarray(traj.v_body)
    e = 0.5 * float(p.m_pc) * (V[:, 0] ** 2 + V[:, 1] ** 2) + 0.5 * float(p.I_pc) * V[:, 2] ** 2 \
        + 0.5 * float(p.I_k) * np.sum(np.asarray(traj.phi_dot) ** 2, axis=1)
    np.testing.assert_allclose(e, jax.vmap(lambda w: dynamics.kinetic_energy(p, w, model="rigid"))(traj.phi_dot),
                               rtol=1e-12)
    assert abs(e[-1] - e[0]) > 1e-3
    assert e[-1] - e[0] == pytest.approx(work, rel=1e-6)

    # d(final pose)/d g_y: forward mode against central differences (reverse mode: tests/test_gradients.py's path).
    samples = tau[:60]

    def loss(gy):
        tr = mecjax.rollout(p.replace(lateral_gain=gy), s0, samples, 0.01, model="rigid", slope=slope)
        return jnp.sum(tr.pose[-1] ** 2)

    value_and_tangent = jax.jit(lambda gy: jax.jvp(loss, (gy,), (jnp.ones_like(gy),)))  # one compilation
    h = 1e-5
    fd = (float(value_and_tangent(jnp.asarray(g + h))[0]) - float(value_and_tangent(jnp.asarray(g - h))[0])) / (2 * h)
    assert float(value_and_tangent(jnp.asarray(g))[1]) == pytest.approx(fd, rel=1e-6)
    assert abs(fd) > 1e-4


def test_ideal_gain_is_the_paper_kinematics_and_batches_share_one_compilation():
    p = mecjax.RobotParams.paper()
    assert float(p.lateral_gain) == 1.0
    np.testing.assert_allclose(kinematics.J(p), np.array(
        [[1, -1, -p.L], [1, 1, p.L], [1, 1, -p.L], [1, -1, p.L]]) / p.rho, rtol=1e-15)
    traces = []

    @jax.jit
    def final(params):
        traces.append(1)
        s0 = jax.vmap(lambda q: mecjax.State.from_body(q, jnp.zeros(3), jnp.array([0.3, 0.2, 0.5])))(params)
        return mecjax.rollout(params, s0, jnp.full((20, 4), 0.02), 0.01).pose[:, -1]

    a = final(mecjax.params.broadcast(p, 3).replace(lateral_gain=jnp.array([1.0, 0.99, 0.95])))
    b = final(mecjax.params.broadcast(p, 3).replace(lateral_gain=jnp.array([0.98, 0.97, 0.9])))
    assert len(traces) == 1
    assert not np.allclose(a, b)
    one = mecjax.rollout(p.replace(lateral_gain=0.95), mecjax.State.from_body(p.replace(lateral_gain=0.95),
                         jnp.zeros(3), jnp.array([0.3, 0.2, 0.5])), jnp.full((20, 4), 0.02), 0.01).pose[-1]
    np.testing.assert_allclose(a[2], one, rtol=1e-12, atol=1e-15)


def test_paper_model_refuses_a_gain_and_bad_values_are_refused():
    p = mecjax.RobotParams.paper(lateral_gain=0.99)
    s0 = mecjax.State.zeros()
    with pytest.raises(ValueError, match=r"lateral_gain = 0\.99.*model='paper'.*model='rigid'"):
        mecjax.rollout(p, s0, jnp.zeros((5, 4)), 0.01, model="paper")
    for bad, what in ((0.0, "positive"), (-0.5, "non-negative"), (np.nan, "finite")):
        with pytest.raises(ValueError, match=rf"RobotParams\.lateral_gain must be {what}"):
            mecjax.RobotParams.paper(lateral_gain=bad)
    assert mecjax.RobotParams(**p.to_dict()).lateral_gain == 0.99  # to_dict keeps a non-ideal gain
    assert "lateral_gain" not in mecjax.RobotParams.paper().to_dict()


@pytest.mark.parametrize("n", [6, 12, 24])
def test_roller_tilt_gain_is_the_mean_secant_of_the_contacting_roller(n):
    a = math.pi / n
    mean_sec = integrate.quad(lambda th: 1.0 / math.cos(th), -a, a)[0] / (2 * a)
    assert float(kinematics.roller_tilt_gain(n)) == pytest.approx(1.0 / mean_sec, rel=1e-12)
    with pytest.raises(ValueError, match="n_rollers"):
        kinematics.roller_tilt_gain(2.5)
