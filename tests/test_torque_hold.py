"""Zero-order-hold torque logs: least squares re-centres them on the sample times."""

import numpy as np

import mecjax
from identification.base_parameters import base_parameters
from identification.least_squares import centre_held_torques, fit_least_squares
from mecjax import excitation, simulation


def test_centre_held_torques_is_the_mean_of_neighbours():
    tau = np.arange(12.0).reshape(3, 4) ** 2
    out = centre_held_torques(tau)
    np.testing.assert_array_equal(out[0], tau[0])
    np.testing.assert_array_equal(out[1:], 0.5 * (tau[1:] + tau[:-1]))


def test_recording_torque_hold_from_meta():
    t = np.arange(3) * 0.1
    z = np.zeros((3, 4))
    assert mecjax.Recording(t, z, phi=z).torque_hold == "zoh"
    assert mecjax.Recording(t, z, phi=z, meta={"hold": None}).torque_hold == "linear"
    assert mecjax.Recording(t, z, phi=z, meta={"hold": "linear"}).torque_hold == "linear"


def test_zoh_centring_removes_the_half_sample_bias():
    # Noise-free encoder angles of a zero-order-hold simulation at 200 Hz: reading
    # the torques as if they acted at their time stamps biases the fit by about a
    # half-sample delay; the re-centred torques do not.
    p = mecjax.RobotParams.paper()
    rec = simulation.simulate_excitation(
        p, excitation.default_excitation(duration=8.0), dt=5e-3, model="rigid", torque_hold="zoh", record=("phi",)
    )
    assert rec.torque_hold == "zoh"
    truth = np.asarray(base_parameters("rigid").base_from_physical(p))
    err_raw = np.abs(fit_least_squares(rec, model="rigid", hold="linear").base_values / truth - 1)
    err_auto = np.abs(fit_least_squares(rec, model="rigid").base_values / truth - 1)
    assert err_auto.max() < 0.2 * err_raw.max()
