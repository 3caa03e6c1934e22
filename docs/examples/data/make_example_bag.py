"""Regenerate the example ROS 2 bag of docs/your-robot.md: ``example_bag/`` (MCAP, zstd chunks).

6 s of the paper's robot (``RobotParams.paper()``) driven by the default
excitation, simulated at 1 kHz and logged at 50 Hz with perfect sensors,
written as a robot would log it:

* ``/wheels/joint_states`` (sensor_msgs/JointState): wheel angles
  (``position``), speeds (``velocity``) and torques (``effort``) under the
  joint names ``wheel_front_left ... wheel_rear_right``, with the right
  wheels' joints mounted mirrored (their signs flipped: ``wheels.signs``
  in the map undoes it);
* ``/odom`` (nav_msgs/Odometry): the pose and the body-frame twist;
* ``/imu`` (sensor_msgs/Imu): the yaw rate.

``example_map.toml`` beside it maps this bag to a recording.
``tests/test_import_example.py`` checks that the shipped bag is what
this script writes and that it imports to the simulated recording.

Usage::

    python docs/examples/data/make_example_bag.py        # rewrites example_bag/
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
BAG = HERE / "example_bag"
MAP = HERE / "example_map.toml"
RATE_HZ = 50.0
DURATION_S = 6.0
MIRRORED = np.array([1.0, -1.0, 1.0, -1.0])  # the right wheels' joints turn the other way


def example_recording():
    """The simulated recording the bag holds (SI, the paper's wheel signs), deterministic
    (in float64: the caller enables it, as :func:`main` does)."""
    import jax

    import mecjax
    from mecjax import excitation, kinematics
    from mecjax.recording import Recording
    from mecjax.simulation import simulate_excitation

    params = mecjax.RobotParams.paper()
    sim = simulate_excitation(params, excitation.default_excitation(DURATION_S), 1e-3,
                              torque_hold="zoh", sample_every=int(round(1e-3 ** -1 / RATE_HZ)))
    twist = np.asarray(jax.vmap(lambda w: kinematics.forward(params, w))(sim.phi_dot))
    return Recording(t=sim.t, tau=sim.tau, phi=sim.phi, phi_dot=sim.phi_dot, pose=sim.pose, twist=twist,
                     yaw_rate=twist[:, 2].copy(), geometry=sim.geometry, meta={"truth": sim.meta["truth"]})


def logged(rec):
    """``rec`` as the robot logs it: the mirrored joints' signs flipped."""
    return rec.replace(tau=rec.tau * MIRRORED, phi=rec.phi * MIRRORED, phi_dot=rec.phi_dot * MIRRORED)


def main(out: Path = BAG) -> Path:
    """Write the bag folder ``out`` (replacing it) and return it."""
    import jax

    from mecjax.io.bag_writer import write_bag

    jax.config.update("jax_enable_x64", True)
    if out.exists():
        shutil.rmtree(out)
    return write_bag(logged(example_recording()), out, storage="mcap", compress=True)


if __name__ == "__main__":
    path = main()
    size = sum(p.stat().st_size for p in path.iterdir())
    print(f"wrote {path} ({size / 1024:.0f} kB)", file=sys.stderr)
