"""Integrators and input holds: convergence orders against exact solutions, conservation of
energy, and the energy balance (work of the torques minus friction losses).

Step sizes are coarse to keep the suite fast on 2 cores; each test states what it uses.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import simpson

import mecjax
from mecjax import dynamics, integrators, trajectories

N_VEC = jnp.array([1.0, 1.0, -1.0, -1.0])


# ---------------------------------------------------------------------------
# The integrators alone, on q'' = -q (exact q = cos t), independent of the robot.
class _Oscillator:
    def qdot(self, q, v):
        return v

    def vdot(self, t, q, v, u):
        return -q + u


def _oscillator_error(integrator, dt, T=2.0):
    q, v = 1.0, 0.0
    n = int(round(T / dt))
    for k in range(n):
        q, v = integrator.step(_Oscillator(), k * dt, q, v, dt, lambda c: 0.0)
    return math.hypot(q - math.cos(T), v + math.sin(T))


@pytest.mark.parametrize("name", ["euler", "semi_implicit_euler", "rk4"])
def test_integrator_order_on_oscillator(name):
    integ = integrators.get(name)
    assert integ.name == name
    e1, e2 = _oscillator_error(integ, 0.02), _oscillator_error(integ, 0.01)
    assert math.log2(e1 / e2) == pytest.approx(integ.order, abs=0.15)


def test_semi_implicit_euler_is_symplectic_explicit_euler_is_not():
    """On the oscillator, symplectic Euler keeps the energy bounded; explicit Euler grows it by (1 + dt^2) per step."""
    dt, n = 0.05, 400
    for name in ("semi_implicit_euler", "euler"):
        q, v = 1.0, 0.0
        for k in range(n):
            q, v = integrators.get(name).step(_Oscillator(), k * dt, q, v, dt, lambda c: 0.0)
        E = 0.5 * (q * q + v * v)
        if name == "euler":
            assert E == pytest.approx(0.5 * (1 + dt**2) ** n, rel=1e-10)
        else:
            assert abs(E - 0.5) < 0.5 * dt  # bounded oscillation, no drift


def test_get_unknown_method():
    with pytest.raises(ValueError, match=r"method must be one of .*'rk4'.*got 'rk5'"):
        integrators.get("rk5")


# ---------------------------------------------------------------------------
# Energy: conservation without torques and friction, balance with them.
@pytest.mark.parametrize("model", ["paper", "rigid"])
def test_energy_conserved_without_torque_and_friction(model):
    """RK4, dt = 1e-2, 10 s, f = 0, tau = 0: 1/2 phi_dot^T M phi_dot constant to 1e-9 relative.

    For the rigid model this is not trivial: the body velocity rotates in the platform frame
    (the Coriolis term), and only the exact dynamics keep |v| constant.
    """
    p = mecjax.RobotParams.paper(f=0.0)
    v0 = jnp.array([0.4, 0.2, 1.0])
    state0 = mecjax.State.from_body(p, jnp.array([0.0, 0.0, 0.3]), v0)
    if model == "paper":  # also spin along n, which the paper's model lets the wheels do freely
        state0 = state0._replace(phi_dot=state0.phi_dot + 3.0 * N_VEC)
    traj = mecjax.rollout(p, state0, jnp.zeros((1000, 4)), 1e-2, model=model)
    E = np.asarray(jax.vmap(lambda w: dynamics.kinetic_energy(p, w, model=model))(traj.phi_dot))
    # Independent energy: (3.6) from the body velocity (and the wheel spins).
    v = np.asarray(traj.v_body)
    w = np.asarray(traj.phi_dot)
    E_36 = 0.5 * 3.6 * (v[:, 0] ** 2 + v[:, 1] ** 2) + 0.5 * 0.0734 * v[:, 2] ** 2 + 0.5 * 0.0005 * (w**2).sum(1)
    np.testing.assert_allclose(E, E_36, rtol=1e-12)
    assert np.max(np.abs(E / E[0] - 1)) < 1e-9
    # Not vacuous: the robot moved and turned; for the rigid model the body velocity rotated.
    assert float(traj.pose[-1, 2] - traj.pose[0, 2]) == pytest.approx(10.0, rel=1e-6)
    if model == "rigid":
        assert np.max(np.abs(v[:, :2] - v[0, :2])) > 0.3


def _smooth_torque(t):
    """A smooth torque history [N m]: the wheel speeds of `_smooth_problem` stay far from zero
    (so the smooth friction sign is not stiff), with a small component along n."""
    u = jnp.array([0.02, 0.015, 0.025, 0.01]) * jnp.sin(2.0 * t + jnp.array([0.0, 1.0, 2.0, 3.0])) + 0.02
    return u - N_VEC * (N_VEC @ u) / 4 + 0.001 * jnp.sin(3.0 * t) * N_VEC


def _smooth_problem():
    p = mecjax.RobotParams.paper()
    state0 = mecjax.State.from_body(p, jnp.array([0.1, -0.2, 0.3]), jnp.array([0.6, 0.1, 0.2]))
    return p, state0


# Every rollout of the order tests has M steps (one compilation per method and hold): with step
# H it reaches T = M H / 4 at index M / 4, with H / 2 at index M / 2, and the reference (RK4 with
# the torque function, step H / 4) at index M.
M, H = 100, 0.04
T_EVAL = M * H / 4  # 1 s


def _rollout(dt, torques="function", method="rk4", model="paper"):
    p, state0 = _smooth_problem()
    if torques == "function":
        return mecjax.rollout(p, state0, _smooth_torque, dt, n_steps=M, method=method, model=model)
    samples = jax.vmap(_smooth_torque)(jnp.arange(M + 1) * dt)
    if torques == "zoh":
        samples = samples[:-1]  # M samples give M steps
    return mecjax.rollout(p, state0, samples, dt, hold=torques, model=model)


@pytest.fixture(scope="module")
def reference():
    traj = _rollout(H / 4)
    assert float(traj.t[-1]) == pytest.approx(T_EVAL)
    return traj


def _error(traj, ref):
    k = int(round(T_EVAL / float(traj.t[1] - traj.t[0])))
    assert float(traj.t[k]) == pytest.approx(T_EVAL)
    return max(
        np.max(np.abs(np.asarray(traj.pose[k] - ref.pose[-1]))),
        0.05 * np.max(np.abs(np.asarray(traj.phi_dot[k] - ref.phi_dot[-1]))),  # rho * phi_dot [m/s]
    )


def _order(e1, e2):
    return math.log2(e1 / e2)


@pytest.mark.parametrize("model", ["paper", "rigid"])
def test_energy_balance_with_torques_and_friction(model, reference):
    """E(T) - E(0) = int tau . phi_dot dt - int N f sgn(phi_dot) . phi_dot dt along the RK4 rollout
    (dt = 1e-2, 1 s, smooth sign, torques with an n-component), with Simpson's rule on its samples."""
    p, state0 = _smooth_problem()
    traj = reference if model == "paper" else _rollout(H / 4, model="rigid")
    t = np.asarray(traj.t)
    w = np.asarray(traj.phi_dot)
    tau = np.asarray(jax.vmap(_smooth_torque)(traj.t))
    # Friction with the printed (4.2) and N = m_pc g / 4, written out here.
    fr = 3.6 * 9.81 / 4 * 0.002 * (2 / (1 + np.exp(-10 * w)) - 1)
    work = simpson(np.sum(tau * w, 1), x=t)
    loss = simpson(np.sum(fr * w, 1), x=t)
    E = np.asarray(jax.vmap(lambda v: dynamics.kinetic_energy(p, v, model=model))(traj.phi_dot))
    scale = abs(work) + loss
    assert E[-1] - E[0] == pytest.approx(work - loss, abs=1e-8 * scale)
    # Not vacuous: the work and the friction loss are each far above the tolerance.
    assert loss > 1e5 * 1e-8 * scale and abs(work) > 1e5 * 1e-8 * scale
    # The same friction power through dynamics.power.
    pw = jax.vmap(lambda v, u: dynamics.power(p, v, u))(traj.phi_dot, jnp.asarray(tau))
    np.testing.assert_allclose(pw[1], np.sum(fr * w, 1), rtol=1e-12, atol=1e-15)


def test_rk4_fourth_order_on_paper_scenario(params):
    """The paper's scenario (set torques (3.28) as a function of time, evaluated at the RK4 stage
    times): its exact solution is the set trajectory itself. Errors at t = 4 s (acceleration and
    cruise) with dt = 0.01 and 0.005 (one compilation: 800 steps each): ratio near 16."""
    scenario = trajectories.StraightLine()
    tau = trajectories.set_torques(params, scenario.pose)
    pose0, pose_dot0, _ = trajectories.pose_derivatives(scenario.pose, 0.0)
    state0 = mecjax.State.from_world(params, pose0, pose_dot0)
    exact = np.asarray(scenario.pose(4.0))
    errs = []
    for dt, k in ((0.01, 400), (0.005, 800)):
        traj = mecjax.rollout(params, state0, tau, dt, n_steps=800)
        assert float(traj.t[k]) == pytest.approx(4.0)
        errs.append(np.max(np.abs(np.asarray(traj.pose[k]) - exact)))
    ratio = errs[0] / errs[1]
    assert 13.0 < ratio < 19.5, (errs, ratio)
    assert errs[1] < 1e-9  # about 2e-10 m


@pytest.mark.parametrize("method", ["euler", "semi_implicit_euler"])
def test_first_order_methods(reference, method):
    """Euler and semi-implicit Euler with the torque function, dt = 0.04 and 0.02: ratio near 2."""
    errs = [_error(_rollout(dt, method=method), reference) for dt in (H, H / 2)]
    assert _order(*errs) == pytest.approx(1.0, abs=0.1), errs


@pytest.mark.parametrize("hold, order", [("zoh", 1.0), ("linear", 2.0)])
def test_sampled_torques_hold_limits_order(reference, hold, order):
    """RK4 on torque samples tau(k dt): a zero-order hold gives first order, a linear hold second
    (dt = 0.04 and 0.02), while the torque function itself keeps RK4 at fourth order."""
    errs = [_error(_rollout(dt, torques=hold), reference) for dt in (H, H / 2)]
    assert _order(*errs) == pytest.approx(order, abs=0.1), errs
    errs_fn = [_error(_rollout(dt), reference) for dt in (H, H / 2)]
    assert errs_fn[1] < 1e-3 * errs[1]
