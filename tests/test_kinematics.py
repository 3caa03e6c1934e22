"""Kinematics (paper Section 2, (3.31)-(3.32)) against hand values, numpy and closed forms."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import mecjax
from mecjax import kinematics

SETTINGS = settings(max_examples=25, deadline=None)

geometry = st.fixed_dictionaries(
    dict(
        R=st.floats(0.01, 0.2),
        r=st.floats(0.0, 0.05),
        s_x=st.floats(0.02, 0.5),
        s_y=st.floats(0.02, 0.5),
    )
)
speed = st.floats(-3.0, 3.0)
body_velocity = st.tuples(speed, speed, speed)

RHO = 0.05  # R + r of the paper [m]
L = 0.253  # s_x + s_y of the paper [m]


def J_paper(rho, Lr):
    """(2.11) written out entry by entry."""
    return np.array([[1, -1, -Lr], [1, 1, Lr], [1, 1, -Lr], [1, -1, Lr]], float) / rho


def test_pure_forward_motion(params):
    v = 0.5
    np.testing.assert_allclose(kinematics.inverse(params, jnp.array([v, 0.0, 0.0])), [v / RHO] * 4, rtol=1e-14)
    np.testing.assert_allclose(kinematics.inverse(params, jnp.array([v, 0.0, 0.0])), [10.0] * 4, rtol=1e-14)


def test_pure_sideways_motion(params):
    # Moving left (+y): front-left and rear-right spin backwards, the others forwards.
    v = 0.3
    np.testing.assert_allclose(
        kinematics.inverse(params, jnp.array([0.0, v, 0.0])), [-6.0, 6.0, 6.0, -6.0], rtol=1e-14
    )


def test_pure_rotation(params):
    # Counter-clockwise yaw: left wheels (1, 3) backwards, right wheels (2, 4) forwards, at L w / rho.
    w = 2.0
    expected = np.array([-1.0, 1.0, -1.0, 1.0]) * L * w / RHO
    np.testing.assert_allclose(kinematics.inverse(params, jnp.array([0.0, 0.0, w])), expected, rtol=1e-14)
    np.testing.assert_allclose(expected, [-10.12, 10.12, -10.12, 10.12], rtol=1e-14)


def test_forward_hand_values(params):
    np.testing.assert_allclose(kinematics.forward(params, jnp.full(4, 10.0)), [0.5, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(
        kinematics.forward(params, jnp.array([-6.0, 6.0, 6.0, -6.0])), [0.0, 0.3, 0.0], atol=1e-15
    )
    np.testing.assert_allclose(
        kinematics.forward(params, jnp.array([-1.0, 1.0, -1.0, 1.0])), [0.0, 0.0, RHO / L], atol=1e-15
    )


def test_J_and_J_od_entries(params):
    np.testing.assert_allclose(kinematics.J(params), J_paper(RHO, L), rtol=1e-14)
    # (2.14) as printed.
    J_od = RHO / 4 * np.array([[1, 1, 1, 1], [-1, 1, 1, -1], [-1 / L, 1 / L, -1 / L, 1 / L]])
    np.testing.assert_allclose(kinematics.J_od(params), J_od, rtol=1e-14)


@SETTINGS
@given(geometry)
def test_J_od_is_pseudoinverse(geo):
    p = mecjax.RobotParams.paper(**geo)
    J = np.asarray(kinematics.J(p))
    J_od = np.asarray(kinematics.J_od(p))
    np.testing.assert_allclose(J, J_paper(geo["R"] + geo["r"], geo["s_x"] + geo["s_y"]), rtol=1e-13)
    np.testing.assert_allclose(J_od @ J, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(J_od, np.linalg.pinv(J), rtol=1e-10, atol=1e-14)
    # J^T n = 0 for n = [1, 1, -1, -1], and J_od n = 0.
    n = np.asarray(kinematics.null_space_direction())
    np.testing.assert_allclose(J.T @ n, 0.0, atol=1e-12)
    np.testing.assert_allclose(J_od @ n, 0.0, atol=1e-14)


@SETTINGS
@given(geometry, body_velocity)
def test_inverse_forward_round_trip(geo, v):
    p = mecjax.RobotParams.paper(**geo)
    v = jnp.array(v)
    phi_dot = kinematics.inverse(p, v)
    np.testing.assert_allclose(phi_dot, np.asarray(kinematics.J(p)) @ np.asarray(v), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(kinematics.forward(p, phi_dot), v, rtol=1e-12, atol=1e-12)
    assert abs(float(kinematics.slip_residual(phi_dot))) < 1e-10


@SETTINGS
@given(geometry, st.tuples(speed, speed, speed, speed))
def test_forward_is_least_squares(geo, w):
    """For any wheel speeds, J forward(w) is w minus its component along n."""
    p = mecjax.RobotParams.paper(**geo)
    w = np.array(w)
    v = np.asarray(kinematics.forward(p, jnp.asarray(w)))
    v_lsq = np.linalg.lstsq(np.asarray(kinematics.J(p)), w, rcond=None)[0]
    np.testing.assert_allclose(v, v_lsq, rtol=1e-10, atol=1e-12)
    n = np.array([1.0, 1.0, -1.0, -1.0])
    np.testing.assert_allclose(kinematics.inverse(p, jnp.asarray(v)), w - n * (n @ w) / 4, atol=1e-10)
    assert float(kinematics.slip_residual(jnp.asarray(w))) == pytest.approx((w[0] + w[1] - w[2] - w[3]) / 4)


def test_body_world_hand_value():
    # Heading 90 degrees: moving along world +x is moving to the body's right (-y_p), (3.31)-(3.32).
    beta = math.pi / 2
    np.testing.assert_allclose(
        kinematics.world_to_body(beta, jnp.array([1.0, 0.0, 0.7])), [0.0, -1.0, 0.7], atol=1e-15
    )
    # Heading 30 degrees, world velocity (1, 2): v_x = cos + 2 sin, v_y = -sin + 2 cos.
    b = math.pi / 6
    out = kinematics.world_to_body(b, jnp.array([1.0, 2.0, 0.0]))
    np.testing.assert_allclose(out, [math.sqrt(3) / 2 + 1.0, -0.5 + math.sqrt(3), 0.0], rtol=1e-14, atol=1e-15)


@SETTINGS
@given(st.floats(-7.0, 7.0), body_velocity)
def test_body_world_round_trip(beta, v):
    v = jnp.array(v)
    np.testing.assert_allclose(kinematics.world_to_body(beta, kinematics.body_to_world(beta, v)), v, atol=1e-12)
    np.testing.assert_allclose(kinematics.body_to_world(beta, kinematics.world_to_body(beta, v)), v, atol=1e-12)
    # Rotation preserves speed.
    w = kinematics.body_to_world(beta, v)
    assert float(w[0] ** 2 + w[1] ** 2) == pytest.approx(float(v[0] ** 2 + v[1] ** 2), rel=1e-12, abs=1e-14)


def test_world_acceleration_is_time_derivative():
    """world_acceleration equals d/dt body_to_world(beta(t), v(t)) taken by jvp."""

    def beta(t):
        return 0.3 + 0.8 * t + 0.2 * t**2

    def v_body(t):
        return jnp.stack([0.5 + 0.1 * jnp.sin(t), -0.2 + 0.3 * t, 0.8 + 0.4 * t])  # beta_dot = d beta / dt

    def v_world(t):
        return kinematics.body_to_world(beta(t), v_body(t))

    for t in [0.0, 0.7, 2.0]:
        t = jnp.asarray(t)
        _, expected = jax.jvp(v_world, (t,), (jnp.ones_like(t),))
        _, vdot = jax.jvp(v_body, (t,), (jnp.ones_like(t),))
        out = kinematics.world_acceleration(beta(t), v_body(t), vdot)
        np.testing.assert_allclose(out, expected, rtol=1e-12, atol=1e-14)


def _circle(pose0, v, t):
    """Closed-form pose after moving with constant body twist v = (v_x, v_y, w), w != 0, for time t."""
    x0, y0, b0 = pose0
    vx, vy, w = v
    b = b0 + w * t
    x = x0 + (vx * (math.sin(b) - math.sin(b0)) + vy * (math.cos(b) - math.cos(b0))) / w
    y = y0 + (-vx * (math.cos(b) - math.cos(b0)) + vy * (math.sin(b) - math.sin(b0))) / w
    return np.array([x, y, b])


@pytest.mark.parametrize("v", [(0.4, 0.0, 0.8), (0.3, -0.2, -1.5), (0.0, 0.5, 2.5)])
def test_odometry_exact_for_constant_twist_arc(params, v):
    pose0 = np.array([0.2, -0.1, 0.4])
    ts = np.linspace(0.0, 3.0, 7)  # coarse: 0.5 s between samples, up to 0.75 rad per sample
    phi_dot = np.asarray(kinematics.inverse(params, jnp.asarray(v)))
    phi = ts[:, None] * phi_dot[None, :] + np.array([0.1, 0.2, 0.3, 0.4])
    poses = np.asarray(kinematics.odometry(params, jnp.asarray(phi), jnp.asarray(pose0)))
    assert poses.shape == (len(ts), 3)
    expected = np.stack([_circle(pose0, v, t) for t in ts])
    np.testing.assert_allclose(poses, expected, rtol=0, atol=1e-12)
    # Sanity of the closed form: a circle of radius |v| / |w| around a fixed centre.
    radius = math.hypot(v[0], v[1]) / abs(v[2])
    dist = np.hypot(np.diff(expected[:, 0]), np.diff(expected[:, 1]))
    chord = 2 * radius * abs(math.sin(v[2] * 0.5 / 2))
    np.testing.assert_allclose(dist, chord, rtol=1e-12)


def test_odometry_straight_line(params):
    beta0 = -math.pi / 4
    alpha = math.pi / 6
    # Travel 1.2 m along world direction alpha with heading beta0: body direction alpha - beta0.
    d = 1.2
    v_body = np.array([math.cos(alpha - beta0), math.sin(alpha - beta0), 0.0]) * d
    dphi = np.asarray(kinematics.inverse(params, jnp.asarray(v_body)))
    s = np.array([0.0, 0.1, 0.5, 0.55, 1.0])  # uneven fractions of the path
    phi = s[:, None] * dphi[None, :]
    poses = np.asarray(kinematics.odometry(params, jnp.asarray(phi), jnp.array([1.0, 2.0, beta0])))
    expected = np.stack([1.0 + s * d * math.cos(alpha), 2.0 + s * d * math.sin(alpha), np.full_like(s, beta0)], 1)
    np.testing.assert_allclose(poses, expected, atol=1e-14)
    # Default pose0 is the origin with heading 0.
    poses0 = np.asarray(kinematics.odometry(params, jnp.asarray(phi)))
    np.testing.assert_allclose(poses0[:, :2], s[:, None] * d * np.array([math.cos(alpha - beta0), math.sin(alpha - beta0)]), atol=1e-14)


def test_odometry_gradient_finite_at_zero_rotation(params):
    """The SE(2) increment has a removable singularity at d_beta = 0; its gradient must be finite
    and agree with central differences there (checked across the series/closed-form switch)."""
    from jax.test_util import check_grads

    v_body = jnp.array([0.4, 0.1, 0.0])
    phi = jnp.arange(4.0)[:, None] * kinematics.inverse(params, v_body)[None, :]

    @jax.jit
    def final_pose(phi):
        pose = kinematics.odometry(params, phi, jnp.array([0.0, 0.0, 0.3]))[-1]
        return pose @ jnp.array([1.0, -2.0, 3.0])

    grad = jax.grad(final_pose)(phi)
    assert np.all(np.isfinite(np.asarray(grad)))
    check_grads(final_pose, (phi,), order=1, modes=("fwd", "rev"), eps=1e-3)
    # Hand value: turning a straight step of length d slightly (d_beta -> 0) moves the end point
    # sideways by d * d_beta / 2 (the arc's midpoint heading). Wheel pattern [-1, 1, -1, 1] * e
    # gives d_beta = rho e / L.
    d = 0.4

    @jax.jit
    def end_y(e):
        dp = jnp.asarray([1.0, 1.0, 1.0, 1.0]) * d / RHO + jnp.asarray([-1.0, 1.0, -1.0, 1.0]) * e
        return kinematics.odometry(params, jnp.stack([jnp.zeros(4), dp]))[-1, 1]

    assert float(jax.grad(end_y)(0.0)) == pytest.approx(d * RHO / L / 2, rel=1e-12)
