"""The paper's wheel-space model (3.12)-(3.30), (3.48)-(3.50), checked by independent routes:
the energy (3.6) through forward kinematics, numpy's inverse, Newton's law by hand, and the
platform equations against the wheel equations."""

import math

import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import functools

import mecjax
from mecjax import dynamics as _dynamics
from mecjax import kinematics
from mecjax.models import paper


class _PaperDynamics:
    """mecjax.dynamics with the paper's model named in every call (the default is the rigid model)."""

    def __getattr__(self, name):
        f = getattr(_dynamics, name)
        return functools.partial(f, model="paper") if name in _MODEL_FUNCTIONS else f


_MODEL_FUNCTIONS = {"mass_matrix", "inverse_dynamics", "forward_dynamics", "body_acceleration",
                    "platform_acceleration_world", "kinetic_energy"}
dynamics = _PaperDynamics()

SETTINGS = settings(max_examples=25, deadline=None)

robot = st.fixed_dictionaries(
    dict(
        R=st.floats(0.01, 0.2),
        r=st.floats(0.0, 0.05),
        s_x=st.floats(0.03, 0.5),
        s_y=st.floats(0.03, 0.5),
        m_p=st.floats(0.2, 30.0),
        m_k=st.floats(0.05, 3.0),
        I_k=st.floats(1e-5, 1e-2),
        I_pzp=st.floats(1e-3, 2.0),
        I_kzp=st.floats(0.0, 0.5),
    )
)
speed = st.floats(-20.0, 20.0, allow_subnormal=False)
wheels = st.tuples(speed, speed, speed, speed)

N_F = 3.6 * 9.81 / 4 * 0.002  # N f [N m] of the paper's robot
N_VEC = np.array([1.0, 1.0, -1.0, -1.0])


def J_np(p):
    """(2.11) in numpy from the raw fields."""
    rho, L = float(p.R) + float(p.r), float(p.s_x) + float(p.s_y)
    return np.array([[1, -1, -L], [1, 1, L], [1, 1, -L], [1, -1, L]], float) / rho


def mass_matrix_from_energy(p):
    """M from the energy (3.6) with V = J_od phi_dot (2.15): J_od^T diag(m_pc, m_pc, I_pc) J_od + I_k I."""
    m_pc = float(p.m_p) + 4 * float(p.m_k)
    I_pc = float(p.I_pzp) + 4 * float(p.I_kzp)
    J_od = np.linalg.pinv(J_np(p))
    return J_od.T @ np.diag([m_pc, m_pc, I_pc]) @ J_od + float(p.I_k) * np.eye(4)


def energy_3_6(p, phi_dot):
    """(3.6) evaluated through forward kinematics (2.16)-(2.18)."""
    m_pc = float(p.m_p) + 4 * float(p.m_k)
    I_pc = float(p.I_pzp) + 4 * float(p.I_kzp)
    vx, vy, bd = np.linalg.pinv(J_np(p)) @ phi_dot
    return 0.5 * m_pc * (vx**2 + vy**2) + 0.5 * I_pc * bd**2 + 0.5 * float(p.I_k) * phi_dot @ phi_dot


def energy_3_13(p, w):
    """(3.13) with the brackets the OCR lost (ERRATA)."""
    A, B, C = float(p.A), float(p.B), float(p.C)
    w1, w2, w3, w4 = w
    return (
        0.5 * (A + B + C) * (w @ w)
        + (A - B) * (w1 * w4 + w2 * w3)
        - B * (w1 * w2 + w3 * w4 - w1 * w3 - w2 * w4)
    )


def test_mass_matrix_entries_3_27(params):
    A, B, C = 0.001125, 0.0001835 / 1.024144, 0.0005
    d, e = A + B + C, A - B
    expected = np.array([[d, -B, B, e], [-B, d, e, B], [B, e, d, -B], [e, B, -B, d]])
    np.testing.assert_allclose(paper.mass_matrix(params), expected, rtol=1e-13)
    np.testing.assert_allclose(dynamics.mass_matrix(params), expected, rtol=1e-13)


@SETTINGS
@given(robot)
def test_mass_matrix_symmetric_positive_definite(fields):
    p = mecjax.RobotParams.paper(**fields)
    M = np.asarray(paper.mass_matrix(p))
    np.testing.assert_array_equal(M, M.T)
    eig = np.linalg.eigvalsh(M)
    assert eig.min() > 0
    # Its eigenvalues are known in closed form: I_k (along n), 2A + C (twice, translation), 4B + C (rotation).
    A, B, C = float(p.A), float(p.B), float(p.C)
    np.testing.assert_allclose(np.sort(eig), np.sort([C, 2 * A + C, 2 * A + C, 4 * B + C]), rtol=1e-9)


@SETTINGS
@given(robot)
def test_mass_matrix_equals_energy_route(fields):
    p = mecjax.RobotParams.paper(**fields)
    M_energy = mass_matrix_from_energy(p)
    M = np.asarray(paper.mass_matrix(p))
    np.testing.assert_allclose(M, M_energy, rtol=1e-10, atol=1e-12 * np.abs(M_energy).max())


@SETTINGS
@given(robot)
def test_closed_form_inverse_3_30(fields):
    p = mecjax.RobotParams.paper(**fields)
    M = np.asarray(paper.mass_matrix(p))
    M_inv = np.asarray(paper.mass_matrix_inverse(p))
    np.testing.assert_allclose(M_inv, np.linalg.inv(M), rtol=1e-8, atol=1e-10 * np.abs(M_inv).max())
    np.testing.assert_allclose(M_inv @ M, np.eye(4), atol=1e-8)
    np.testing.assert_allclose(dynamics.mass_matrix_inverse(p), M_inv, rtol=1e-15)


@SETTINGS
@given(robot, wheels)
def test_kinetic_energy_equals_3_6_and_3_13(fields, w):
    p = mecjax.RobotParams.paper(**fields)
    w = np.array(w)
    E = float(paper.kinetic_energy(p, jnp.asarray(w)))
    E36 = energy_3_6(p, w)
    assert E == pytest.approx(E36, rel=1e-10, abs=1e-300)
    assert E == pytest.approx(energy_3_13(p, w), rel=1e-9, abs=1e-12 * max(E36, 1e-300))
    assert float(dynamics.kinetic_energy(p, jnp.asarray(w))) == E


@SETTINGS
@given(robot, wheels, wheels, st.sampled_from(["smooth", "exact"]))
def test_inverse_then_forward_dynamics(fields, w, a, sign):
    p = mecjax.RobotParams.paper(**fields, f=0.01)
    w, a = jnp.asarray(w), jnp.asarray(a)
    tau = dynamics.inverse_dynamics(p, w, a, sign=sign)
    # Independent: tau = M a + N f sgn(w) with numpy's M and the printed friction.
    sg = np.sign(np.asarray(w)) if sign == "exact" else 2 / (1 + np.exp(-10 * np.asarray(w))) - 1
    N = (float(p.m_p) + 4 * float(p.m_k)) * 9.81 / 4
    np.testing.assert_allclose(
        tau, mass_matrix_from_energy(p) @ np.asarray(a) + N * 0.01 * sg, rtol=1e-9, atol=1e-9 * np.abs(tau).max() + 1e-14
    )
    back = dynamics.forward_dynamics(p, w, tau, sign=sign)
    np.testing.assert_allclose(back, a, rtol=1e-7, atol=1e-7 * (np.abs(a).max() + 1))


def test_constant_speed_needs_N_f_per_wheel(params):
    # N = m_pc g / 4 = 8.829 N; N f = 0.017658 N m.
    for v_body in ([0.5, 0.0, 0.0], [0.0, 0.4, 0.0], [0.5, -0.2, 0.6]):
        w = kinematics.inverse(params, jnp.asarray(v_body))
        tau = dynamics.inverse_dynamics(params, w, jnp.zeros(4), sign="exact")
        np.testing.assert_allclose(tau, N_F * np.sign(np.asarray(w)), rtol=1e-14)
        # The paper's smooth sign at these speeds (|phi_dot| >= 2 rad/s) is within 1e-8 of the exact one.
        tau_s = dynamics.inverse_dynamics(params, w, jnp.zeros(4))
        np.testing.assert_allclose(tau_s, N_F * np.sign(np.asarray(w)), rtol=1e-8)
        # And those torques keep the speed: zero acceleration.
        np.testing.assert_allclose(dynamics.forward_dynamics(params, w, tau, sign="exact"), 0.0, atol=1e-12)
    assert float(params.N) * float(params.f) == pytest.approx(0.017658, rel=1e-12)


def test_forward_push_hand_value(params):
    """Equal torques tau at rest: (m_pc + 4 I_k / rho^2) dv/dt = 4 tau / rho (power balance by hand)."""
    tau = 0.1
    m_e = 3.6 + 4 * 0.0005 / 0.05**2  # 4.4 kg
    v_dot = 4 * tau / 0.05 / m_e
    a = dynamics.forward_dynamics(params, jnp.zeros(4), jnp.full(4, tau))
    np.testing.assert_allclose(a, [v_dot / 0.05] * 4, rtol=1e-12)
    assert v_dot / 0.05 == pytest.approx(36.36363636, rel=1e-9)


def test_rotation_push_hand_value(params):
    """Torques tau [-1, 1, -1, 1] at rest: (I_pc + 4 I_k L^2 / rho^2) beta_ddot = 4 tau L / rho."""
    tau, L, rho = 0.05, 0.253, 0.05
    I_e = 0.0734 + 4 * 0.0005 * L**2 / rho**2
    beta_ddot = 4 * tau * L / rho / I_e
    a = dynamics.forward_dynamics(params, jnp.zeros(4), tau * jnp.array([-1.0, 1.0, -1.0, 1.0]))
    np.testing.assert_allclose(kinematics.forward(params, a), [0.0, 0.0, beta_ddot], atol=1e-12)
    np.testing.assert_allclose(a, np.array([-1.0, 1.0, -1.0, 1.0]) * L * beta_ddot / rho, rtol=1e-12)


@pytest.mark.parametrize("phi_dot", [np.zeros(4), np.array([3.0, 5.0, 5.0, 3.0])])
def test_null_space_torque_spins_wheels_only(params, phi_dot):
    lam = 0.02
    p = params.replace(f=0.0) if phi_dot.any() else params  # at rest friction is zero anyway
    a = np.asarray(dynamics.forward_dynamics(p, jnp.asarray(phi_dot), lam * jnp.asarray(N_VEC)))
    np.testing.assert_allclose(a, N_VEC * lam / 0.0005, rtol=1e-12)  # n lambda / I_k = 40 n rad/s^2
    np.testing.assert_allclose(kinematics.forward(p, jnp.asarray(a)), 0.0, atol=1e-12)
    v_world = kinematics.body_to_world(0.3, kinematics.forward(p, jnp.asarray(phi_dot)))
    acc = dynamics.platform_acceleration_world(p, 0.3, v_world, lam * jnp.asarray(N_VEC))
    np.testing.assert_allclose(acc, 0.0, atol=1e-12)
    assert float(dynamics.null_space_component(lam * jnp.asarray(N_VEC))) == pytest.approx(lam)


def _wheel_route_world(p, beta, v_world, tau, sign):
    """World acceleration from the wheel equations: J_od M^-1 Q turned into the world frame."""
    v_body = kinematics.world_to_body(beta, v_world)
    phi_dot = kinematics.inverse(p, v_body)
    Q = np.asarray(tau) - np.asarray(mecjax.friction.rolling_friction_moment(p, phi_dot, sign))
    v_body_dot = np.linalg.pinv(J_np(p)) @ np.linalg.solve(mass_matrix_from_energy(p), Q)
    return kinematics.world_acceleration(beta, v_body, jnp.asarray(v_body_dot))


@SETTINGS
@given(
    robot,
    st.floats(-4.0, 4.0),
    st.tuples(st.floats(-1, 1), st.floats(-1, 1)),
    st.sampled_from([0.0, 0.7, -1.3]),
    st.tuples(*[st.floats(-0.2, 0.2)] * 4),
    st.sampled_from(["smooth", "exact"]),
)
def test_platform_acceleration_world_equals_wheel_route(fields, beta, xy_dot, beta_dot, tau, sign):
    p = mecjax.RobotParams.paper(**fields, f=0.005)
    v_world = jnp.array([xy_dot[0], xy_dot[1], beta_dot])
    tau = jnp.asarray(tau)
    out = np.asarray(dynamics.platform_acceleration_world(p, beta, v_world, tau, sign=sign))
    expected = np.asarray(_wheel_route_world(p, beta, v_world, tau, sign))
    np.testing.assert_allclose(out, expected, rtol=1e-8, atol=1e-9 * (np.abs(expected).max() + 1))


def test_platform_acceleration_world_hand_value(params):
    """Heading beta, pure forward push at rest: the world acceleration points along beta."""
    beta = math.pi / 3
    acc = dynamics.platform_acceleration_world(params, beta, jnp.zeros(3), jnp.full(4, 0.1))
    a = 4 * 0.1 / 0.05 / 4.4
    np.testing.assert_allclose(acc, [a * math.cos(beta), a * math.sin(beta), 0.0], rtol=1e-12, atol=1e-15)
    # Turning at beta_dot with body velocity v: the paper's model has no Coriolis term in the body
    # frame, so with zero net force the world acceleration is beta_dot x v (the rotating frame).
    p = params.replace(f=0.0)
    v_world = jnp.array([0.3, 0.0, 0.5])
    acc = dynamics.platform_acceleration_world(p, 0.0, v_world, jnp.zeros(4))
    np.testing.assert_allclose(acc, [0.0, 0.5 * 0.3, 0.0], atol=1e-15)


def test_body_acceleration_is_J_od_of_wheel_acceleration(params):
    v = jnp.array([0.4, -0.1, 0.3])
    tau = jnp.array([0.03, -0.01, 0.02, 0.05])
    a = dynamics.forward_dynamics(params, kinematics.inverse(params, v), tau)
    np.testing.assert_allclose(
        dynamics.body_acceleration(params, v, tau), np.linalg.pinv(J_np(params)) @ np.asarray(a), rtol=1e-10
    )


def test_paper_and_rigid_agree_without_turning(params):
    """ERRATA: the two models agree exactly when beta_dot * v = 0 (no n-component in the torques)."""
    tau = jnp.array([0.03, -0.01, 0.02, 0.05])
    tau = tau - jnp.asarray(N_VEC) * dynamics.null_space_component(tau)
    for v in ([0.4, -0.1, 0.0], [0.0, 0.0, 0.8]):
        w = kinematics.inverse(params, jnp.asarray(v))
        np.testing.assert_allclose(
            dynamics.forward_dynamics(params, w, tau, model="paper"),
            dynamics.forward_dynamics(params, w, tau, model="rigid"),
            rtol=1e-12,
            atol=1e-12,
        )
    # ... and differ by the missing m_pc beta_dot x v term when turning while moving.
    v = jnp.array([0.4, 0.0, 0.8])
    w = kinematics.inverse(params, v)
    d = kinematics.forward(params, dynamics.forward_dynamics(params, w, tau, model="rigid")) - kinematics.forward(
        params, dynamics.forward_dynamics(params, w, tau, model="paper")
    )
    np.testing.assert_allclose(d, [0.0, -3.6 * 0.8 * 0.4 / 4.4, 0.0], atol=1e-12)


def test_dispatch_errors(params):
    with pytest.raises(ValueError, match=r"model must be one of .*got 'bogus'"):
        dynamics.forward_dynamics(params, jnp.zeros(4), jnp.zeros(4), model="bogus")
    with pytest.raises(ValueError, match="null_space"):
        dynamics.inverse_dynamics(params, jnp.zeros(4), jnp.zeros(4), model="paper", null_space=1.0)
    with pytest.raises(ValueError, match="sign"):
        dynamics.forward_dynamics(params, jnp.zeros(4), jnp.zeros(4), sign="bogus")
