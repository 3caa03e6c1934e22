"""A held, delayed input of ``simulate_log`` switches exactly at ``t_k + delay`` (issue 13), checked against
two independent references: the wheel momentum of a frictionless straight run (the torque's integral, which
RK4 integrates exactly) and a rollout cut by hand into one-step pieces, each driven by the row that integer
arithmetic on the grid indices assigns to it, the DC motor's back-EMF at the stage times."""

import jax.numpy as jnp
import numpy as np
import pytest

import mecjax
from mecjax import actuators, controls, robot_logs
from mecjax.params import MotorParams

H = 1e-3  # integration step [s]
DELAY = 0.02


def test_the_switch_time_from_the_momentum_of_a_straight_run():
    # No friction, equal torques on all four wheels: the robot runs straight (beta_dot = 0) and the wheel
    # speed grows as c * (integral of the torque), exactly, under RK4 with a torque held per step.
    p = mecjax.RobotParams.paper().replace(f=0.0)
    a, b = 0.05, 0.2  # [N m] before and after the design's step at t = 0.05 s (row 3 of 5, 40 Hz)

    def speed(design):
        rec = robot_logs.simulate_log(p, design, mecjax.State.zeros(), 0.1, input_kind="tau", rate=40.0,
                                      delay=DELAY, record=("phi_dot",))
        return rec.phi_dot[-1, 0]

    c = speed(lambda t: jnp.full(4, 1.0)) / 0.1  # [rad/s per N m s]
    w = speed(lambda t: jnp.where(t < 0.05, a, b) * jnp.ones(4))
    switch = (c * b * 0.1 - w) / (c * (b - a))  # a s + b (T - s) = w / c
    assert abs(switch - (0.05 + DELAY)) < 1e-9, switch - 0.07  # before the fix: 1.7e-4 s early (h / 6)


def _hand_cut(p, rec, motor, state0):
    """The logged inputs, row k over the grid steps j with idx_k + d <= j < idx_k+1 + d (d = delay / h, the
    first row's before), one rollout step at a time, the DC motor a feedback at RK4's stage times."""
    idx = np.rint(rec.t / H).astype(int)
    d = int(round(DELAY / H))
    n = idx[-1]
    motor_ = actuators.DCMotor(G=motor.gear_ratio, k_t=motor.k_t, k_e=motor.k_e, R_a=motor.resistance, V=12.0)
    state, states = state0, [state0]
    for j in range(n):
        k = max(int(np.sum(idx + d <= j)) - 1, 0)
        traj = mecjax.rollout(p, state, actuators.drive(motor_, jnp.asarray(rec.duty[k])), H, t0=j * H, n_steps=1)
        state = mecjax.State(traj.pose[-1], traj.phi[-1], traj.phi_dot[-1])
        states.append(state)
    return np.array([np.asarray(states[i].phi_dot) for i in idx]), np.array([np.asarray(states[i].pose) for i in idx])


def test_duty_log_with_jitter_and_delay_matches_a_rollout_cut_at_the_switches_by_hand():
    p = mecjax.RobotParams.competition()
    motor = MotorParams.gobilda_5203_312rpm()

    def design(t):
        return jnp.where(t < 0.08, 0.3, -0.2) * jnp.array([1.0, 0.5, -0.5, 1.0]) + 0.2 * jnp.sin(20 * t)

    rec = robot_logs.simulate_log(p, design, mecjax.State.zeros(), 0.15, input_kind="duty", motor=motor,
                                  rate=40.0, jitter=0.2, delay=DELAY, record=("phi_dot", "pose"), seed=3)
    assert len(set(np.diff(np.rint(rec.t / H)).tolist())) > 1  # jittered rows
    phi_dot, pose = _hand_cut(p, rec, motor, mecjax.State.zeros())
    np.testing.assert_allclose(rec.phi_dot, phi_dot, rtol=0, atol=1e-12)
    np.testing.assert_allclose(rec.pose, pose, rtol=0, atol=1e-13)
    assert np.abs(rec.phi_dot[-1]).max() > 1.0  # the wheels do move


def test_step_inputs_and_the_checks():
    # rows at 0, 3 and 7 ms, delay 2 ms, 1 ms steps: row 0 over steps 0..4, row 1 over 5..8, row 2 from 9
    rows = robot_logs.step_inputs([0.0, 0.003, 0.007], np.array([[1.0], [2.0], [3.0]]), 0.002, 12, H)
    assert rows[:, 0].tolist() == [1, 1, 1, 1, 1, 2, 2, 2, 2, 3, 3, 3]
    p = mecjax.RobotParams.paper()
    with pytest.raises(ValueError, match=r"delay of a zero-order-held input .*\(0.0205 s\) must be a whole number"):
        robot_logs.simulate_log(p, lambda t: jnp.zeros(4), mecjax.State.zeros(), 0.1, delay=0.0205)
    driven = actuators.drive(actuators.Torque(), controls.Samples(jnp.zeros((10, 4))))
    with pytest.raises(ValueError, match="drive 10 steps"):
        mecjax.rollout(p, mecjax.State.zeros(), driven, H, n_steps=11)
    with pytest.raises(TypeError, match="held per integration step"):
        driven(0.0, mecjax.State.zeros())
