"""set_torques returns a pytree control: robots of the same shapes share one
compilation of the rollout, and their parameters reach it as data (a false
match would replay another robot's baked-in constants)."""

import numpy as np

import mecjax
from mecjax.trajectories import StraightLine, set_torques


def test_rollouts_of_different_robots_are_not_mixed_up():
    # Two robots one after the other: the second must not reuse the first's
    # compiled constants.
    s0 = mecjax.State.zeros()
    p1 = mecjax.RobotParams.paper()
    p2 = p1.replace(m_p=3.0)
    line = StraightLine()
    tau1 = set_torques(p1, line.pose)
    tau2 = set_torques(p2, line.pose)
    assert not np.allclose(tau1(3.0), tau2(3.0))  # a heavier robot needs more torque
    r1 = mecjax.rollout(p1, s0, tau1, 1e-2, n_steps=50)
    r2 = mecjax.rollout(p1, s0, tau2, 1e-2, n_steps=50)
    assert not np.allclose(r1.phi_dot, r2.phi_dot)
    # and an equal function reproduces the same result
    r1b = mecjax.rollout(p1, s0, set_torques(mecjax.RobotParams.paper(), StraightLine().pose), 1e-2, n_steps=50)
    np.testing.assert_array_equal(r1.phi_dot, r1b.phi_dot)
