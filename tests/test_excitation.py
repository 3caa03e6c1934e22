"""Fourier excitations against an independent numpy implementation of the
series (with its hand derivative), SciPy's integration of the pose, and the
forward dynamics of both models."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import mecjax
from mecjax import dynamics, excitation, kinematics
from mecjax.excitation import FourierExcitation, fourier_body_velocity, peaks, scale_to_bounds


def numpy_velocity(exc, t):
    """V(t) and dV/dt (M, 3) by hand: window w = sin^2(pi t / D), F the series."""
    t = np.asarray(t, float)[:, None]
    a, b, c = np.asarray(exc.a), np.asarray(exc.b), np.asarray(exc.offset)
    k = np.arange(1, a.shape[1] + 1)[None, :]
    w0 = 2 * np.pi / exc.period
    s, co = np.sin(k * w0 * t), np.cos(k * w0 * t)
    F = c + s @ a.T + co @ b.T
    dF = (k * w0 * co) @ a.T - (k * w0 * s) @ b.T
    if exc.boundary == "periodic":
        return F, dF
    D = exc.duration
    win = np.sin(np.pi * t / D) ** 2
    dwin = 2 * np.sin(np.pi * t / D) * np.cos(np.pi * t / D) * np.pi / D
    return win * F, dwin * F + win * dF


def numpy_peaks(exc, n=40001):
    t = np.linspace(0, exc.duration, n)
    v, dv = numpy_velocity(exc, t)
    acc = dv[:, :2] + v[:, 2:3] * np.stack([-v[:, 1], v[:, 0]], 1)
    return dict(
        v=np.hypot(v[:, 0], v[:, 1]).max(),
        beta_dot=np.abs(v[:, 2]).max(),
        a=np.hypot(acc[:, 0], acc[:, 1]).max(),
        beta_ddot=np.abs(dv[:, 2]).max(),
    )


BOUNDS = dict(v_max=0.4, beta_dot_max=1.0, a_max=0.8, beta_ddot_max=2.0)
KEYS = dict(v="v_max", beta_dot="beta_dot_max", a="a_max", beta_ddot="beta_ddot_max")


@pytest.fixture(scope="module")
def random_exc():
    return fourier_body_velocity(4, 5.0, duration=10.0, seed=3, **BOUNDS)


def test_velocity_and_rate_match_the_hand_formula(random_exc):
    t = np.array([0.0, 0.37, 2.5, 7.9, 10.0])
    v_hand, dv_hand = numpy_velocity(random_exc, t)
    v, dv = jax.jit(jax.vmap(random_exc.velocity_and_rate))(jnp.asarray(t))
    np.testing.assert_allclose(v, v_hand, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(dv, dv_hand, rtol=1e-12, atol=1e-13)


def test_bounds_hold_on_a_finer_independent_grid(random_exc):
    got = numpy_peaks(random_exc)
    for key, bound in KEYS.items():
        assert got[key] <= BOUNDS[bound] * (1 + 1e-3), key
    # The scale is the largest admissible one: some bound is reached.
    assert max(got[k] / BOUNDS[b] for k, b in KEYS.items()) == pytest.approx(1.0, abs=1e-3)
    own = peaks(random_exc)
    for key in KEYS:
        assert own[key] == pytest.approx(got[key], rel=1e-3)


def test_scaling_is_one_factor_never_clipping():
    raw = fourier_body_velocity(3, 4.0, seed=1, v_max=None, beta_dot_max=None, a_max=None, beta_ddot_max=None)
    scaled = scale_to_bounds(raw, **BOUNDS)
    ratio = np.asarray(scaled.a) / np.asarray(raw.a)
    assert np.allclose(ratio, ratio.flat[0], rtol=1e-12)
    np.testing.assert_allclose(np.asarray(scaled.b), ratio.flat[0] * np.asarray(raw.b), rtol=1e-12)
    np.testing.assert_allclose(np.asarray(scaled.offset), ratio.flat[0] * np.asarray(raw.offset), rtol=1e-12)


@pytest.mark.parametrize("bound", ["v_max", "beta_dot_max", "a_max", "beta_ddot_max"])
def test_each_bound_alone_is_reached(bound):
    raw = fourier_body_velocity(3, 4.0, seed=2, v_max=None, beta_dot_max=None, a_max=None, beta_ddot_max=None)
    key = {v: k for k, v in KEYS.items()}[bound]
    exc = scale_to_bounds(raw, **{bound: 0.7})
    assert numpy_peaks(exc)[key] == pytest.approx(0.7, rel=1e-3)


def test_wheel_speed_bound(params):
    exc = fourier_body_velocity(3, 4.0, seed=2, v_max=None, beta_dot_max=None, a_max=None, beta_ddot_max=None,
                                phi_dot_max=10.0, params=params)
    v, _ = numpy_velocity(exc, np.linspace(0, exc.duration, 20001))
    phi_dot = v @ np.asarray(kinematics.J(params)).T
    assert np.abs(phi_dot).max() == pytest.approx(10.0, rel=1e-3)


def test_rest_and_periodic_boundaries(random_exc):
    D = random_exc.duration
    v, dv = jax.jit(jax.vmap(random_exc.velocity_and_rate))(jnp.array([0.0, D, D + 1.0]))
    np.testing.assert_allclose(v, 0, atol=1e-15)
    np.testing.assert_allclose(dv, 0, atol=1e-13)
    np.testing.assert_array_equal(v[2], 0.0)  # at rest after the end
    per = fourier_body_velocity(3, 2.0, duration=6.0, boundary="periodic", seed=4, **BOUNDS)
    v = jax.jit(jax.vmap(per.body_velocity))(jnp.array([0.3, 1.1, 2.3, 3.1, 0.0]))
    np.testing.assert_allclose(v[2:4], v[:2], atol=1e-12)
    assert np.abs(v[4]).max() > 0  # periodic need not start at rest


def test_pose_matches_scipy(random_exc):
    def rhs(t, y):
        v, _ = numpy_velocity(random_exc, [t])
        c, s = math.cos(y[2]), math.sin(y[2])
        return [c * v[0, 0] - s * v[0, 1], s * v[0, 0] + c * v[0, 1], v[0, 2]]

    exc = random_exc.replace(pose0=np.array([0.5, -0.2, 0.3]))
    t = np.linspace(0, exc.duration, 201)
    ref = solve_ivp(rhs, (0, exc.duration), [0.5, -0.2, 0.3], t_eval=t, rtol=1e-11, atol=1e-12).y.T
    np.testing.assert_allclose(exc.pose(t), ref, atol=1e-8)
    assert np.abs(ref[:, :2] - ref[0, :2]).max() > 0.3  # it moves


@pytest.mark.parametrize("model", ["rigid", "paper"])
def test_torques_produce_the_designed_acceleration(params, model, random_exc):
    tau_fn = random_exc.torques(params, model)

    @jax.jit
    def check(t):
        phi_dot, phi_ddot = random_exc.wheel_motion(params, t)
        tau = tau_fn(t)
        return dynamics.forward_dynamics(params, phi_dot, tau, model), phi_ddot, tau

    for t in (1.3, 6.1):
        got, phi_ddot, tau = check(t)
        np.testing.assert_allclose(got, phi_ddot, rtol=1e-10, atol=1e-12)
        assert np.abs(tau).max() > 1e-3
    samples = random_exc.torque_samples(params, jnp.array([1.3, 6.1]), model)
    np.testing.assert_allclose(samples[1], tau, rtol=1e-12)
    np.testing.assert_allclose(excitation.excitation_torques(params, random_exc, model)(6.1), tau, rtol=1e-12)
    np.testing.assert_array_equal(excitation.excitation_torques(params, random_exc, model, t=jnp.array([1.3, 6.1])), samples)


def test_default_excitation_turns_while_translating(params):
    exc = excitation.default_excitation()
    assert exc.describe() == excitation.bundled_excitation().describe()
    assert exc.duration == 30.0 and exc.period == 10.0 and exc.n_harmonics == 6
    assert exc.describe() == excitation.default_excitation().describe()  # deterministic
    t = np.linspace(0, 30, 30001)
    v, dv = numpy_velocity(exc, t)
    got = numpy_peaks(exc)
    for key, bound in KEYS.items():
        assert got[key] <= excitation.DEFAULT_BOUNDS[bound] * (1 + 1e-3)
    # Rigid model: the body force is m_e dv/dt + m_pc beta_dot z x v. The
    # two regressor columns must be far from collinear to tell m_pc from
    # m_e = m_pc + 4 I_k / rho^2 (i.e. from I_k).
    cor = v[:, 2:3] * np.stack([-v[:, 1], v[:, 0]], 1)
    A = np.stack([dv[:, :2].ravel(), cor.ravel()], 1)
    A /= np.linalg.norm(A, axis=0)
    assert np.linalg.cond(A) < 3.0
    assert np.hypot(*cor.T).max() > 0.3 * np.hypot(dv[:, 0], dv[:, 1]).max()
    # The straight-line excitation has no Coriolis column at all.
    vs, _ = numpy_velocity(excitation.straight_excitation(), t)
    np.testing.assert_array_equal(vs[:, 2], 0.0)


def test_straight_and_turn_excitations():
    direction = 0.4
    st = excitation.straight_excitation(6.0, direction=direction)
    t = np.linspace(0.1, 5.9, 50)
    v, dv = numpy_velocity(st, t)
    np.testing.assert_array_equal(v[:, 2], 0.0)
    np.testing.assert_allclose(v[:, 1], math.tan(direction) * v[:, 0], atol=1e-14)
    assert np.abs(v[:, 0]).max() > 0.1
    turn = excitation.turn_excitation(6.0)
    v, _ = numpy_velocity(turn, t)
    np.testing.assert_array_equal(v[:, :2], 0.0)
    assert np.abs(v[:, 2]).max() > 0.5


def test_pytree_gradient_with_respect_to_coefficients(random_exc):
    # dV_i/da_ik = w(t) sin(k w0 t): the hand value of the basis function.
    t, i, k = 2.2, 1, 3

    def vi(e):
        return e.body_velocity(t)[i]

    g = jax.jit(jax.grad(vi))(random_exc)
    w = math.sin(math.pi * t / random_exc.duration) ** 2
    expected = np.zeros_like(np.asarray(random_exc.a))
    expected[i, k - 1] = w * math.sin(k * 2 * math.pi / random_exc.period * t)
    np.testing.assert_allclose(g.a[:, k - 1], expected[:, k - 1], atol=1e-14)
    assert g.period == random_exc.period  # static fields carried through


def test_float32_follows_the_inputs():
    exc = fourier_body_velocity(2, 3.0, seed=0, v_max=0.5)
    e32 = exc.replace(a=jnp.asarray(exc.a, jnp.float32), b=jnp.asarray(exc.b, jnp.float32),
                      offset=jnp.asarray(exc.offset, jnp.float32), pose0=jnp.zeros(3, jnp.float32))
    v, dv = jax.jit(e32.velocity_and_rate)(jnp.float32(1.0))
    assert v.dtype == jnp.float32 and dv.dtype == jnp.float32
    v64, _ = numpy_velocity(exc, [1.0])
    np.testing.assert_allclose(v, v64[0], rtol=1e-5, atol=1e-6)


def test_description_round_trip(random_exc):
    back = FourierExcitation.from_description(random_exc.describe())
    np.testing.assert_array_equal(back.a, random_exc.a)
    assert (back.period, back.duration, back.boundary) == (random_exc.period, random_exc.duration, random_exc.boundary)


@pytest.mark.parametrize(
    "call, pattern",
    [
        (lambda: FourierExcitation(np.zeros((2, 3)), np.zeros((2, 3)), np.zeros(3), np.zeros(3), 1.0), r"a must have shape \(3, n_harmonics\)"),
        (lambda: FourierExcitation(np.zeros((3, 3)), np.zeros((3, 2)), np.zeros(3), np.zeros(3), 1.0), "same shape"),
        (lambda: FourierExcitation(np.zeros((3, 1)), np.zeros((3, 1)), np.zeros(3), np.zeros(3), -1.0), "period must be a positive"),
        (lambda: FourierExcitation(np.zeros((3, 1)), np.zeros((3, 1)), np.zeros(3), np.zeros(3), 1.0, boundary="loop"), "boundary must be one of"),
        (lambda: fourier_body_velocity(0), "n_harmonics must be a positive integer"),
        (lambda: fourier_body_velocity(2, v_max=-1.0), "v_max must be a positive number"),
        (lambda: fourier_body_velocity(2, phi_dot_max=5.0), "phi_dot_max needs params"),
        (lambda: fourier_body_velocity(2, coefficients=(np.zeros((3, 2)), np.zeros((3, 2)))), "identically zero"),
        (lambda: fourier_body_velocity(2, coefficients=(np.zeros((3, 3)), np.zeros((3, 3)))), r"must have shape \(3, 2\)"),
        (lambda: excitation.default_excitation(-3.0), "duration must be a positive"),
    ],
)
def test_errors(call, pattern):
    with pytest.raises(ValueError, match=pattern):
        call()
