"""The rigid model's centre-of-mass offset ``RobotParams.c_x, c_y`` against independent references.

* the body accelerations against Newton-Euler about S as experiments/mismatch_dynamics.py writes it
  (its own equations and matrix inverse), its load shift cancelled by per-wheel friction factors;
* the accelerations against a KKT solve of the world-frame Lagrangian (centre of mass at
  ``x + R(beta) c``, wheel spins as coordinates, the no-slip constraints by multipliers; numpy here);
* the mass matrix against the Hessian of the kinetic energy, the energy of a free rollout (f = 0, no
  torque) conserved, the inverse dynamics against numpy's minimum-norm solve;
* ``c = 0`` given against ``c = None`` (the untouched code path), jit/vmap/grad (finite differences), float32.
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

from experiment_loader import load_experiment

WHEELS = ((1, 1), (1, -1), (-1, 1), (-1, -1))  # (x, y) signs of wheels 1..4: FL, FR, RL, RR
ROLLER = (-1, 1, 1, -1)  # the sign of u_y in each wheel's no-slip condition (2.1)-(2.4)
SLOPE = 10.0


def _robot(c_x=0.012, c_y=-0.008, g=1.0, f=0.02):
    return mecjax.RobotParams.paper(f=f, lateral_gain=g).replace(c_x=c_x, c_y=c_y)


def _J_contact(p, g):
    rho, s_x, s_y = float(p.rho), float(p.s_x), float(p.s_y)
    return np.array([[1.0, c / g, -sy * s_y + c * sx * s_x / g] for (sx, sy), c in zip(WHEELS, ROLLER)]) / rho


def _kkt(p, g, c, v_body, tau, beta=0.7):
    """dV/dt from T = 1/2 m |d/dt (x + R(beta) c)|^2 + 1/2 I_c beta_dot^2 + 1/2 I_k |phi_dot|^2 (world frame)."""
    m, I_S, I_k = float(p.m_pc), float(p.I_pc), float(p.I_k)
    N_f = m * float(p.g) / 4.0 * float(p.f)
    cb, sb = math.cos(beta), math.sin(beta)
    T = np.array([[cb, sb, 0.0], [-sb, cb, 0.0], [0.0, 0.0, 1.0]])  # world -> body
    v_world = T.T @ v_body
    bd = v_world[2]
    r = np.array([-sb * c[0] - cb * c[1], cb * c[0] - sb * c[1]])  # d/dbeta R(beta) c
    r_b = -np.array([cb * c[0] - sb * c[1], sb * c[0] + cb * c[1]])  # d^2/dbeta^2 R(beta) c
    M = np.diag([m, m, I_S, I_k, I_k, I_k, I_k])  # I_S = I_c + m |c|^2: the yaw inertia about S
    M[0, 2] = M[2, 0] = m * r[0]
    M[1, 2] = M[2, 1] = m * r[1]
    h = np.zeros(7)
    h[:2] = m * bd**2 * r_b  # dM/dt q_dot - dT/dq: the centripetal force on the offset mass
    T_dot = bd * np.array([[-sb, cb, 0.0], [-cb, -sb, 0.0], [0.0, 0.0, 0.0]])
    Jn = _J_contact(p, g)
    A = np.hstack([-Jn @ T, np.eye(4)])
    A_dot = np.hstack([-Jn @ T_dot, np.zeros((4, 4))])
    phi_dot = Jn @ v_body
    q_dot = np.concatenate([v_world, phi_dot])
    F = np.concatenate([np.zeros(3), tau - N_f * np.tanh(0.5 * SLOPE * phi_dot)])
    K = np.block([[M, A.T], [A, np.zeros((4, 4))]])
    q_ddot = np.linalg.solve(K, np.concatenate([F - h, -A_dot @ q_dot]))[:7]
    return T @ q_ddot[:3] + T_dot @ v_world, q_ddot[3:]


@pytest.fixture(scope="module")
def md():
    return load_experiment("mismatch_dynamics")


@pytest.mark.parametrize("g", [1.0, 0.9885])
def test_accelerations_match_newton_euler_of_mismatch_dynamics(md, g):
    rng = np.random.default_rng(0)
    for c in ((0.01, 0.0), (-0.007, 0.012)):
        p = _robot(*c, g=g)
        ratio = md.normal_loads(p, c) / (float(p.m_pc) * float(p.g) / 4.0)
        k = md._constants(p, md.Effects(com_offset=c, lateral_gain=g, friction_scale=tuple(1.0 / ratio)), SLOPE)
        deriv = jax.jit(md._derivative)
        ours = jax.jit(lambda V, tau, p=p: (rigid.body_acceleration(p, V, tau, slope=SLOPE),
                                            dynamics.forward_dynamics(p, kinematics.inverse(p, V), tau, slope=SLOPE)))
        for _ in range(3):
            V = rng.normal(size=3) * np.array([0.5, 0.5, 3.0])
            tau = rng.normal(size=4) * 0.2
            ref = np.asarray(deriv(k, jnp.concatenate([jnp.zeros(4), jnp.asarray(V)]), jnp.asarray(tau)))
            got, wd = ours(jnp.asarray(V), jnp.asarray(tau))
            np.testing.assert_allclose(got, ref[4:], rtol=1e-11, atol=1e-12)
            # (wd: the wheel-space form a rollout runs)
            np.testing.assert_allclose(wd, np.asarray(k["K"]) @ ref[4:], rtol=1e-10, atol=1e-11)


@pytest.mark.parametrize("g", [1.0, 0.95])
def test_accelerations_match_world_frame_lagrange_multipliers(g):
    rng = np.random.default_rng(1)
    c = (0.011, 0.006)
    p = _robot(*c, g=g)
    for _ in range(3):
        V = rng.normal(size=3) * np.array([0.5, 0.5, 3.0])
        tau = rng.normal(size=4) * 0.2
        vb_dot, phi_dd = _kkt(p, g, c, V, tau)
        np.testing.assert_allclose(rigid.body_acceleration(p, jnp.asarray(V), jnp.asarray(tau), slope=SLOPE), vb_dot,
                                   rtol=1e-10, atol=1e-12)
        got = dynamics.forward_dynamics(p, jnp.asarray(_J_contact(p, g) @ V), jnp.asarray(tau), slope=SLOPE)
        np.testing.assert_allclose(got, phi_dd, rtol=1e-10, atol=1e-10)
        # inverse dynamics: numpy's minimum-norm torques for the KKT acceleration
        Jc = _J_contact(p, g)
        F = np.asarray(rigid.mass_matrix(p)) @ vb_dot + np.asarray(rigid.coriolis(p, jnp.asarray(V)))
        fr = float(p.N * p.f) * np.tanh(0.5 * SLOPE * (Jc @ V))
        tau_min = np.linalg.lstsq(Jc.T, F + Jc.T @ fr, rcond=None)[0]
        np.testing.assert_allclose(rigid.body_inverse_dynamics(p, jnp.asarray(V), jnp.asarray(vb_dot), slope=SLOPE),
                                   tau_min, rtol=1e-9, atol=1e-12)
        # and they give back the motion (the projection of tau: J^T n = 0)
        np.testing.assert_allclose(Jc.T @ tau_min, Jc.T @ tau, rtol=1e-9, atol=1e-12)


def test_mass_matrix_is_the_hessian_of_the_kinetic_energy():
    p = _robot(g=0.97)
    J = kinematics.J(p)
    H = jax.jit(jax.hessian(lambda V: dynamics.kinetic_energy(p, J @ V, model="rigid")))(jnp.zeros(3))
    np.testing.assert_allclose(rigid.mass_matrix(p), H, rtol=1e-12, atol=1e-15)
    h_x, h_y = float(p.m_pc) * 0.012, float(p.m_pc) * -0.008
    assert float(H[0, 2]) == pytest.approx(-h_y, rel=1e-12) and float(H[1, 2]) == pytest.approx(h_x, rel=1e-12)


def test_free_motion_conserves_energy():
    """No torque, no friction: scipy's integration of the body accelerations keeps the kinetic energy."""
    p = _robot(c_x=0.02, c_y=0.015, f=0.0)
    zero = jnp.zeros(4)
    acc = jax.jit(lambda V: rigid.body_acceleration(p, V, zero))
    energy = jax.jit(lambda V: dynamics.kinetic_energy(p, kinematics.J(p) @ V, model="rigid"))
    V0 = np.array([0.4, -0.2, 3.0])
    sol = integrate.solve_ivp(lambda t, V: np.asarray(acc(jnp.asarray(V))), (0.0, 2.0), V0, rtol=1e-11, atol=1e-12,
                              dense_output=True)
    E = np.array([float(energy(jnp.asarray(V))) for V in sol.y.T])
    np.testing.assert_allclose(E, E[0], rtol=1e-8)
    assert np.max(np.abs(sol.y[:, -1] - V0)) > 0.05  # it moves: the offset couples turning and translating
    plain = np.asarray(rigid.body_acceleration(p.replace(c_x=None, c_y=None), jnp.asarray(V0), zero))
    assert np.max(np.abs(plain - np.asarray(acc(jnp.asarray(V0))))) > 0.1


def test_zero_offset_is_the_model_without_one():
    rng = np.random.default_rng(3)
    p = mecjax.RobotParams.paper(lateral_gain=0.98)
    wheel = jax.jit(jax.vmap(rigid.wheel_acceleration, in_axes=(None, 0, 0)))
    w, tau = jnp.asarray(rng.normal(size=(50, 4)) * 5.0), jnp.asarray(rng.normal(size=(50, 4)) * 0.2)
    w = jax.vmap(rigid.project)(w)
    plain = wheel(rigid.coefficients(p), w, tau)
    zero = wheel(rigid.coefficients(p.replace(c_x=0.0, c_y=0.0)), w, tau)
    np.testing.assert_allclose(zero, plain, rtol=1e-13, atol=1e-13)
    assert rigid.coefficients(p).com is None  # no offset: none of its terms in the loop
    assert float(rigid.mass_matrix(p)[0, 2]) == 0.0


def test_rollout_of_a_float32_batch():
    """A float32 batch of three offsets against scipy's float64 integration."""
    cs = np.array([-0.01, 0.0, 0.012])
    p = _robot(f=0.0)
    V0 = np.array([0.4, -0.2, 3.0])
    s0 = mecjax.State.from_body(p, jnp.zeros(3), jnp.asarray(V0))
    n, dt = 100, 0.002
    batch = mecjax.params.broadcast(p, 3).replace(c_x=jnp.asarray(cs)).astype(jnp.float32)
    traj = mecjax.rollout(batch, jax.tree_util.tree_map(lambda x: x.astype(jnp.float32), s0),
                          jnp.zeros((n, 4), jnp.float32), dt)
    assert traj.phi_dot.dtype == jnp.float32
    acc = jax.jit(lambda V, c_x: rigid.body_acceleration(p.replace(c_x=c_x), V, jnp.zeros(4)))
    for i, c in enumerate(cs):
        sol = integrate.solve_ivp(lambda t, V: np.asarray(acc(jnp.asarray(V), c)), (0.0, n * dt), V0,
                                  rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(traj.v_body[i, -1], sol.y[:, -1], rtol=1e-4, atol=1e-4)


def test_grad_and_vmap_in_the_offset():
    """grad of the yaw acceleration in c_x (jit) against central differences; vmap over c_x."""
    p, cs = _robot(), jnp.array([-0.01, 0.0, 0.012])
    V, tau = jnp.array([0.4, -0.2, 3.0]), jnp.array([0.1, -0.2, 0.05, 0.3])
    f = jax.jit(lambda c_x: rigid.body_acceleration(p.replace(c_x=c_x), V, tau)[2])
    fd = (float(f(0.012 + 1e-6)) - float(f(0.012 - 1e-6))) / 2e-6
    assert float(jax.grad(f)(0.012)) == pytest.approx(fd, rel=1e-6)
    # and vmap over the offset
    many = jax.vmap(lambda c_x: rigid.body_acceleration(p.replace(c_x=c_x), V, tau))(cs)
    np.testing.assert_allclose(many[2], rigid.body_acceleration(p.replace(c_x=0.012), V, tau), rtol=1e-13)


def test_bad_offsets_and_the_paper_model_are_refused():
    with pytest.raises(ValueError, match="c_x .*outside the wheel base.*s_x"):
        mecjax.RobotParams.paper(f=0.0).replace(c_x=0.2)
    with pytest.raises(ValueError, match="c_y must be finite"):
        mecjax.RobotParams.paper().replace(c_y=float("nan"))
    p = _robot()
    with pytest.raises(ValueError, match="c_x = 0.012.*model='paper'.*model='rigid'"):
        mecjax.rollout(p, mecjax.State.zeros() if hasattr(mecjax.State, "zeros") else
                       mecjax.State.from_body(p, jnp.zeros(3), jnp.zeros(3)), jnp.zeros((3, 4)), 0.01, model="paper")
    # zero is no offset, for the paper model too; and the dict names the fields given
    mecjax.params.check_for_model(p.replace(c_x=0.0, c_y=0.0), "paper")
    assert p.to_dict()["c_y"] == -0.008 and "c_x" not in mecjax.RobotParams.paper().to_dict()


def test_params_json_gives_the_offset(tmp_path):
    from mecjax.cli.simulate import _params

    path = tmp_path / "p.json"
    path.write_text('{"c_x": 0.01, "c_y": -0.02}')
    p = _params(path)
    assert (p.c_x, p.c_y) == (0.01, -0.02) and mecjax.RobotParams.competition(c_y=0.03).c_y == 0.03
