"""The closed-loop examples at a small size (docs/examples/policy_learning.ipynb, docs/examples/mpc.ipynb).

A policy that tracks a figure-eight while the platform turns, under a torque
limit, held per step (``at="step"``, a 50 Hz digital controller) and reading
the pose (the body-frame errors turn with the heading): its tracking loss's
gradient against central differences (tests/test_controls.py checks the
gradient of a wheel-speed servo evaluated at the stage times); and, trained
with optax on a model a few per cent off, it beats the tuned PD it starts
from on the true robot.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest
from jax.flatten_util import ravel_pytree

import mecjax
from mecjax import controls, kinematics

TAU_MAX = 0.05  # [N m]
DT = 0.02  # [s]
N_STEPS = 250  # 5 s
OMEGA = 2 * np.pi / 10.0  # one lap in 10 s [rad/s]
A = 0.6  # [m]
W_PD = 17.5  # PD bandwidth [rad/s]: the best of 10, 12.5, ..., 30 rad/s on this task


def reference(t):
    s = OMEGA * t
    return jnp.stack([A * jnp.sin(s), 0.5 * A * jnp.sin(2 * s), s], axis=-1)


reference_velocity = jax.jacfwd(reference)
reference_acceleration = jax.jacfwd(reference_velocity)


def wrap(angle):
    return jnp.arctan2(jnp.sin(angle), jnp.cos(angle))


class Policy(controls.AbstractFeedback):
    """Body-frame PD gains per axis, feedforward of the reference, a friction term; ``tau_max tanh`` limit."""

    log_kp: jax.Array
    log_kd: jax.Array
    ff_acc: jax.Array
    ff_vel: jax.Array
    ff_friction: jax.Array
    params: mecjax.RobotParams
    at: str = eqx.field(static=True, default="step")

    def __call__(self, t, state):
        c, s = jnp.cos(state.pose[2]), jnp.sin(state.pose[2])

        def to_body(w):
            return jnp.array([c * w[0] + s * w[1], -s * w[0] + c * w[1], w[2]])

        e = reference(t) - state.pose
        e = to_body(e.at[2].set(wrap(e[2])))
        v_ref = to_body(reference_velocity(t))
        e_dot = v_ref - kinematics.forward(self.params, state.phi_dot)
        a = (jnp.exp(self.log_kp) * e + jnp.exp(self.log_kd) * e_dot + self.ff_acc * to_body(reference_acceleration(t))
             + self.ff_vel * v_ref)
        m = self.params.m_p + 4 * self.params.m_k
        inertia = jnp.array([m, m, self.params.I_pzp + 4 * self.params.I_kzp])
        tau = kinematics.J_od(self.params).T @ (inertia * a)
        tau = tau + self.ff_friction * jnp.tanh(kinematics.inverse(self.params, v_ref) / 0.5)
        return TAU_MAX * jnp.tanh(tau / TAU_MAX)


TRUE = mecjax.RobotParams.paper()
MODEL = TRUE.replace(m_p=1.05 * TRUE.m_p, I_pzp=0.93 * TRUE.I_pzp, I_k=1.04 * TRUE.I_k, f=1.10 * TRUE.f)


def pd_theta(w):
    return {"log_kp": jnp.full(3, np.log(w**2)), "log_kd": jnp.full(3, np.log(2 * w)), "ff_acc": jnp.zeros(3),
            "ff_vel": jnp.zeros(3), "ff_friction": jnp.zeros(())}


def start():
    t0 = jnp.asarray(0.0)
    s = mecjax.State.from_world(TRUE, reference(t0), reference_velocity(t0))
    return s._replace(pose=s.pose + jnp.array([0.05, -0.03, 0.1]))


def loss(theta, params):
    """Mean squared pose error [m^2] of the closed loop on the robot ``params``."""
    traj = mecjax.rollout(params, start(), Policy(**theta, params=MODEL), DT, n_steps=N_STEPS)
    e = reference(traj.t) - traj.pose
    return jnp.mean(e[:, 0] ** 2 + e[:, 1] ** 2 + (TRUE.L * wrap(e[:, 2])) ** 2)


value_and_grad = jax.jit(jax.value_and_grad(loss))  # one compilation for every test here


def loss_jit(theta, params):
    return value_and_grad(theta, params)[0]


def test_tracking_loss_gradient_matches_central_differences():
    # away from the PD's symmetric point, so that every parameter acts differently
    theta = pd_theta(W_PD)
    theta = {**theta, "log_kp": theta["log_kp"] + jnp.array([0.1, -0.2, 0.05]), "ff_acc": jnp.array([0.8, 1.1, 0.3]),
             "ff_vel": jnp.array([0.1, -0.2, 0.3]), "ff_friction": jnp.array(0.01, dtype=float)}
    _, g = value_and_grad(theta, TRUE)
    flat, unravel = ravel_pytree(theta)
    g_flat, _ = ravel_pytree(g)
    assert np.all(np.isfinite(g_flat)) and np.abs(g_flat).max() > 1e-6
    h = 1e-6
    fd = np.empty(flat.size)
    for i in range(flat.size):
        e = jnp.zeros_like(flat).at[i].set(h)
        fd[i] = (loss_jit(unravel(flat + e), TRUE) - loss_jit(unravel(flat - e), TRUE)) / (2 * h)
    # the heading's acceleration is zero along this reference: its feedforward cannot act
    heading = int(np.argmax(ravel_pytree({**jax.tree_util.tree_map(jnp.zeros_like, theta),
                                          "ff_acc": jnp.array([0.0, 0.0, 1.0])})[0]))
    assert fd[heading] == 0.0 and g_flat[heading] == 0.0
    np.testing.assert_allclose(g_flat, fd, rtol=1e-5, atol=1e-9 * np.abs(fd).max())


@pytest.fixture(scope="module")
def trained():
    """40 Adam iterations on the model (never on the true robot), from the PD's gains."""
    opt = optax.adam(0.05)
    theta = pd_theta(W_PD)
    state = opt.init(theta)
    for _ in range(40):
        _, g = value_and_grad(theta, MODEL)
        updates, state = opt.update(g, state, theta)
        theta = optax.apply_updates(theta, updates)
    return theta


def test_trained_policy_beats_the_hand_tuned_pd_on_the_true_robot(trained):
    pd, learned = float(loss_jit(pd_theta(W_PD), TRUE)), float(loss_jit(trained, TRUE))
    assert np.sqrt(learned) < 0.9 * np.sqrt(pd), (np.sqrt(pd), np.sqrt(learned))
    # and W_PD beats the PD's bandwidths either side (a tuned PD, not a strawman)
    for w in (12.5, 25.0):
        assert float(loss_jit(pd_theta(w), TRUE)) > pd
