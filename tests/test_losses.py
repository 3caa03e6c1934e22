"""The losses of mecjax.losses (wheel Coulomb/viscous friction, body-frame damping) in both models.

Checked against independent computations: the power balance d/dt KE = tau . phi_dot - dissipated power
(the dissipation written out by hand in NumPy), hand values of simple motions, central finite differences,
inverse(forward(tau)) == tau, and vmap/batched rollouts against one-robot calls.
"""

from __future__ import annotations

import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mecjax
from mecjax import dynamics
from mecjax.losses import Losses
from mecjax.fixed_step import StepSizeWarning, stable_dt

jax.config.update("jax_enable_x64", True)

LOSSES = Losses(tau_c=[0.010, 0.020, 0.015, 0.030], b=[1e-3, 2e-3, 1.5e-3, 3e-3], d=[2.0, 8.0, 0.3])
PARAMS = mecjax.RobotParams.paper(losses=LOSSES)
MODELS = ("paper", "rigid")


def _on_range(model, w):
    return mecjax.models.rigid.project(w) if model == "rigid" else w


def _dissipation_by_hand(p, w, slope=10.0):
    """sum_i (N f + tau_c,i) tanh(slope w_i / 2) w_i + b_i w_i^2 + V^T D V with V = J_od w (NumPy)."""
    w = np.asarray(w)
    rho, L = p.R + p.r, p.s_x + p.s_y
    V = rho / 4.0 * np.array([w.sum(), -w[0] + w[1] + w[2] - w[3], (-w[0] + w[1] - w[2] + w[3]) / L])
    N = (p.m_p + 4 * p.m_k) * p.g / 4.0
    coulomb = (N * p.f + np.asarray(p.losses.tau_c)) * np.tanh(0.5 * slope * w) * w
    return coulomb.sum() + (np.asarray(p.losses.b) * w**2).sum() + V @ (np.asarray(p.losses.d) * V)


@pytest.mark.parametrize("model", MODELS)
def test_power_balance(model):
    """d/dt KE along the forward dynamics = tau . phi_dot - losses' and rolling friction's power."""
    rng = np.random.default_rng(3)
    for _ in range(3):
        w = _on_range(model, jnp.asarray(rng.normal(0, 3, 4)))
        tau = jnp.asarray(rng.normal(0, 0.2, 4))
        a = dynamics.forward_dynamics(PARAMS, w, tau, model=model)
        _, ke_dot = jax.jvp(lambda x: dynamics.kinetic_energy(PARAMS, x, model=model), (w,), (a,))
        expected = float(tau @ w) - _dissipation_by_hand(PARAMS, w)
        assert float(ke_dot) == pytest.approx(expected, rel=1e-10, abs=1e-12)
        drive, lost = dynamics.power(PARAMS, w, tau)
        assert float(lost) == pytest.approx(_dissipation_by_hand(PARAMS, w), rel=1e-12)
        assert float(lost) > 0


@pytest.mark.parametrize("model", MODELS)
def test_hand_values_of_pure_motions(model):
    """Sideways sliding decays by d_y + the wheels' viscous friction, turning by d_beta; by hand."""
    p = mecjax.RobotParams.paper(f=0.0, losses=Losses(b=0.002, d=[1.0, 6.0, 0.25]))
    rho, L = p.rho, p.L
    m_e = p.m_pc + 4 * p.I_k / rho**2
    I_e = p.I_pc + 4 * p.I_k * L**2 / rho**2
    v = 0.3  # m/s sideways: phi_dot = J [0, v, 0] = v/rho [-1, 1, 1, -1]
    acc = dynamics.body_acceleration(p, jnp.array([0.0, v, 0.0]), jnp.zeros(4), model=model)
    # generalised force in y: -d_y v - J_y^T b J_y v = -(d_y + 4 b / rho^2) v
    assert float(acc[1]) == pytest.approx(-(6.0 + 4 * 0.002 / rho**2) * v / m_e, rel=1e-12)
    assert abs(float(acc[0])) < 1e-14 and abs(float(acc[2])) < 1e-14
    w_turn = 1.5  # rad/s: the yaw row of J is L/rho [-1, 1, -1, 1]
    acc = dynamics.body_acceleration(p, jnp.array([0.0, 0.0, w_turn]), jnp.zeros(4), model=model)
    assert float(acc[2]) == pytest.approx(-(0.25 + 4 * 0.002 * L**2 / rho**2) * w_turn / I_e, rel=1e-12)
    # a hand number: m_e = 3.6 + 4 * 5e-4 / 0.05^2 = 4.4 kg, so dv_y/dt = -(6 + 3.2) 0.3 / 4.4
    assert float(dynamics.body_acceleration(p, jnp.array([0.0, v, 0.0]), jnp.zeros(4), model=model)[1]) == \
        pytest.approx(-9.2 * 0.3 / 4.4, rel=1e-12)


@pytest.mark.parametrize("model", MODELS)
def test_inverse_of_forward(model):
    rng = np.random.default_rng(5)
    w = _on_range(model, jnp.asarray(rng.normal(0, 2, 4)))
    tau = jnp.asarray(rng.normal(0, 0.2, 4))
    a = dynamics.forward_dynamics(PARAMS, w, tau, model=model)
    back = dynamics.inverse_dynamics(PARAMS, w, a, model=model)
    if model == "rigid":  # minimum-norm torques: tau less its component along n
        tau = tau - dynamics.null_space_component(tau) * jnp.array([1.0, 1.0, -1.0, -1.0])
    np.testing.assert_allclose(back, tau, rtol=0, atol=1e-13)
    # and forward(inverse(a)) == a
    np.testing.assert_allclose(dynamics.forward_dynamics(PARAMS, w, back, model=model), a, rtol=1e-12, atol=1e-10)


@pytest.mark.parametrize("model", MODELS)
def test_gradient_against_finite_differences(model):
    """d phi_ddot / d(losses) by jax.jacfwd against central differences."""
    w = _on_range(model, jnp.array([2.0, -1.0, 0.5, 1.5]))
    tau = jnp.array([0.1, 0.05, -0.1, 0.2])
    x0 = jnp.concatenate([LOSSES.tau_c, LOSSES.b, LOSSES.d])

    def acc(x):
        p = PARAMS.replace(losses=Losses(tau_c=x[:4], b=x[4:8], d=x[8:]))
        return dynamics.forward_dynamics(p, w, tau, model=model)

    jac = np.asarray(jax.jacfwd(acc)(x0))
    h = 1e-6
    for j in range(11):
        e = jnp.zeros(11).at[j].set(h)
        fd = (np.asarray(acc(x0 + e)) - np.asarray(acc(x0 - e))) / (2 * h)
        np.testing.assert_allclose(jac[:, j], fd, rtol=1e-6, atol=1e-6)


def test_rollout_gradient_and_batch():
    """A short rollout's gradient in d_y by finite differences; a batch equals its robots one by one."""
    tau = jnp.tile(jnp.array([[0.05, 0.15, 0.15, 0.05]]), (200, 1))  # drives sideways and forward

    def final_y(d_y):
        p = PARAMS.replace(losses=LOSSES.replace(d=jnp.stack([2.0, d_y, 0.3])))
        return mecjax.rollout(p, mecjax.State.zeros(), tau, 2e-3, save_every=200).pose[-1, 1]

    g = float(jax.grad(final_y)(8.0))
    fd = (float(final_y(8.0 + 1e-4)) - float(final_y(8.0 - 1e-4))) / 2e-4
    assert g == pytest.approx(fd, rel=1e-6)
    assert g < 0  # more sideways damping, less sideways travel
    d = np.array([[2.0, 0.0, 0.3], [2.0, 8.0, 0.3], [0.0, 20.0, 1.0]])
    batch = mecjax.params.broadcast(mecjax.RobotParams.paper(), 3).replace(
        losses=Losses(tau_c=np.tile(LOSSES.tau_c, (3, 1)), b=np.tile(LOSSES.b, (3, 1)), d=d))
    out = mecjax.rollout(batch, mecjax.State.zeros(), tau, 2e-3, model="paper").pose[:, -1]
    for i in range(3):
        one = mecjax.RobotParams.paper(losses=Losses(tau_c=LOSSES.tau_c, b=LOSSES.b, d=d[i]))
        np.testing.assert_allclose(out[i], mecjax.rollout(one, mecjax.State.zeros(), tau, 2e-3, model="paper").pose[-1],
                                   rtol=1e-12, atol=1e-15)
    via_vmap = jax.vmap(lambda p: dynamics.forward_dynamics(p, jnp.ones(4), jnp.zeros(4), model="paper"))(batch)
    for i in range(3):
        one = mecjax.RobotParams.paper(losses=Losses(tau_c=LOSSES.tau_c, b=LOSSES.b, d=d[i]))
        np.testing.assert_allclose(via_vmap[i], dynamics.forward_dynamics(one, jnp.ones(4), jnp.zeros(4), model="paper"),
                                   rtol=1e-12)


def test_zero_losses_change_nothing_and_float32():
    tau = jnp.full((50, 4), 0.05)
    plain = mecjax.rollout(mecjax.RobotParams.paper(), mecjax.State.zeros(), tau, 1e-3)
    zero = mecjax.rollout(mecjax.RobotParams.paper(losses=Losses()), mecjax.State.zeros(), tau, 1e-3)
    np.testing.assert_allclose(zero.pose, plain.pose, rtol=1e-14, atol=1e-16)
    s32 = mecjax.State(*(jnp.zeros(n, jnp.float32) for n in (3, 4, 4)))
    traj = mecjax.rollout(PARAMS, s32, tau.astype(jnp.float32), 1e-3)
    assert traj.pose.dtype == jnp.float32
    ref = mecjax.rollout(PARAMS, mecjax.State.zeros(), tau, 1e-3)
    np.testing.assert_allclose(traj.pose[-1], ref.pose[-1], rtol=1e-4, atol=1e-7)
    assert mecjax.step(PARAMS, mecjax.State.zeros(), jnp.full(4, 0.05), 0.0, 1e-3).pose.shape == (3,)


def test_stable_dt_counts_the_viscous_losses():
    """Rigid, f = 0, wheel viscous b only: |lambda| = max(4 b / (rho^2 m_e), 4 b L^2 / (rho^2 I_e)) (hand)."""
    b = 0.05
    p = mecjax.RobotParams.paper(f=0.0, losses=Losses(b=b))
    rho, L = p.rho, p.L
    m_e, I_e = p.m_pc + 4 * p.I_k / rho**2, p.I_pc + 4 * p.I_k * L**2 / rho**2
    lam = max(4 * b / (rho**2 * m_e), 4 * b * L**2 / (rho**2 * I_e))
    assert stable_dt(p, "rigid", "rk4") == pytest.approx(2.78 / lam, rel=1e-10)
    assert stable_dt(p, "paper", "euler") == pytest.approx(2.0 / (b / p.I_k), rel=1e-10)  # n: M n = I_k n
    with pytest.warns(StepSizeWarning):
        mecjax.rollout(p, mecjax.State.zeros(), jnp.zeros((3, 4)), 1.2 * 2.78 / lam)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        mecjax.rollout(p, mecjax.State.zeros(), jnp.zeros((3, 4)), 0.8 * 2.78 / lam)


@pytest.mark.parametrize("kw, words", [
    (dict(b=-0.1), ["Losses.b", "non-negative", "wheel 1"]),
    (dict(d=[1.0, float("nan"), 0.0]), ["Losses.d", "d_y"]),
    (dict(tau_c=[0.1, 0.2, 0.3]), ["Losses.tau_c", "shape (4,)"]),
    (dict(d="x"), ["Losses.d", "real numbers"]),
])
def test_bad_losses_are_refused_by_name(kw, words):
    with pytest.raises((ValueError, TypeError)) as err:
        Losses(**kw)
    for w in words:
        assert w in str(err.value)


def test_robot_params_refuses_other_losses():
    with pytest.raises(TypeError, match="RobotParams.losses"):
        mecjax.RobotParams.paper(losses={"b": 0.1})
