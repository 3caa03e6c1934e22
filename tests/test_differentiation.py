"""Zero-phase filtering and differentiation of sampled motion."""

import math

import numpy as np
import pytest

from identification import differentiation as d

FS = 1000.0
DT = 1e-3


def _t(duration=8.0):
    return np.arange(0.0, duration, DT)


def test_derivatives_of_a_sine_to_stated_accuracy():
    """phi = sin(w t) at 1 kHz, 0.8 Hz, ending mid-swing: phi_dot and phi_ddot to 3e-5 of their
    amplitude outside the filter's start-up (0.8 s at each end).

    Budget: central differences (w dt)^2/6 = 4e-6 per derivative, filter gain 1 - (0.8/5)^8 = 1 - 4e-7,
    the rest of the start-up transient ~1e-5.
    """
    t = _t()
    w = 2 * math.pi * 0.8
    phi = np.sin(w * t)[:, None] * np.ones(4)
    spec = d.FilterSpec()
    v = d.derivative(d.lowpass(phi, FS, spec), DT)
    a = d.derivative(v, DT)
    e = d.edge_samples(FS, spec)
    s = slice(e, -e)
    assert np.max(np.abs(v[s] - w * np.cos(w * t[s])[:, None])) / w < 3e-5
    assert np.max(np.abs(a[s] + w**2 * np.sin(w * t[s])[:, None])) / w**2 < 3e-5
    # and the error is mostly the central difference's (w dt)^2 / 6, not the filter's
    v_raw = d.derivative(phi, DT)
    assert np.max(np.abs(v_raw[1:-1, 0] - w * np.cos(w * t[1:-1]))) / w == pytest.approx((w * DT) ** 2 / 6, rel=0.01)


def test_roller_ripple_is_attenuated_as_predicted():
    """A 20 Hz ripple (8 rollers at 15.7 rad/s) on a slow signal: removed by the predicted gain."""
    t = _t()
    f_roll = float(d.ripple_frequency(15.7, n_rollers=8))
    assert f_roll == pytest.approx(8 * 15.7 / (2 * math.pi))
    slow = np.sin(2 * math.pi * 0.5 * t)
    ripple = 0.1 * np.sin(2 * math.pi * f_roll * t)
    y = d.lowpass(slow + ripple, FS)
    e = d.edge_samples(FS)
    left = (y - d.lowpass(slow, FS))[e:-e]  # what is left of the ripple (the filter is linear)
    mid = left[e:-e]  # away from the start-up of the ripple itself
    gain = float(d.attenuation(f_roll))
    assert gain == pytest.approx(1 / (1 + (f_roll / 5.0) ** 8))
    assert np.max(np.abs(mid)) == pytest.approx(0.1 * gain, rel=0.05)
    assert np.max(np.abs(left)) < 1e-5  # > 80 dB down everywhere but the ends
    # the slow signal passes: gain 1 - (0.5/5)^8 = 1 - 1e-8
    assert np.max(np.abs(d.lowpass(slow, FS) - slow)[e:-e]) < 1e-6


@pytest.mark.parametrize("method", ["butterworth", "savgol"])
def test_no_phase_lag(method):
    """The filtered 1 Hz sine is not shifted in time (a causal filter would lag by ~ms)."""
    t = _t()
    x = np.sin(2 * math.pi * 1.0 * t)
    spec = d.FilterSpec(method, 5.0, 4 if method == "butterworth" else 3)
    y = d.lowpass(x, FS, spec)
    e = d.edge_samples(FS, spec)
    # least-squares fit y = a sin + b cos: a phase lag shows up as b != 0
    X = np.column_stack([np.sin(2 * math.pi * t), np.cos(2 * math.pi * t)])[e:-e]
    (a, b), *_ = np.linalg.lstsq(X, y[e:-e], rcond=None)
    lag = -math.atan2(b, a) / (2 * math.pi)  # [s]
    assert abs(lag) < 1e-6
    assert a == pytest.approx(float(d.attenuation(1.0, spec, FS)), rel=1e-3)
    # the causal single pass lags by milliseconds: the test can tell
    from scipy import signal

    sos = signal.butter(4, 5.0, fs=FS, output="sos")
    yc = signal.sosfilt(sos, x)
    (a2, b2), *_ = np.linalg.lstsq(X, yc[e:-e], rcond=None)
    assert -math.atan2(b2, a2) / (2 * math.pi) > 0.02


def test_wheel_motion_from_angles_speeds_and_pose(params):
    """A circle: constant body twist; all three sources give the no-slip wheel speeds J V."""
    import jax.numpy as jnp

    import mecjax
    from mecjax.recording import Recording

    t = _t(4.0)
    v_body = np.array([0.3, 0.1, 0.5])
    w = np.asarray(mecjax.kinematics.inverse(params, jnp.asarray(v_body)))
    phi = t[:, None] * w[None, :]
    # pose of a constant twist: exact SE(2) arc
    beta = v_body[2] * t
    vx, vy, bd = v_body
    x = (vx * np.sin(beta) + vy * (np.cos(beta) - 1)) / bd
    y = (vx * (1 - np.cos(beta)) + vy * np.sin(beta)) / bd
    geom = dict(R=0.035, r=0.015, s_x=0.095, s_y=0.158, g=9.81)
    rec = Recording(t, np.zeros((t.size, 4)), phi=phi, phi_dot=np.tile(w, (t.size, 1)),
                    pose=np.column_stack([x, y, beta]), geometry=geom)
    for source in ("phi", "phi_dot", "pose"):
        m = d.wheel_motion(rec, source=source)
        s = slice(m.edge, -m.edge)
        np.testing.assert_allclose(m.phi_dot[s], np.tile(w, (t.size, 1))[s], atol=1e-6 * np.abs(w).max(), err_msg=source)
        assert np.max(np.abs(m.phi_ddot[s])) < 1e-4, source
    assert d.wheel_motion(rec).source == "phi"


def test_bad_inputs():
    spec = d.FilterSpec(cutoff_hz=600.0)
    with pytest.raises(ValueError, match="Nyquist"):
        d.lowpass(np.zeros(100), FS, spec)
    with pytest.raises(ValueError, match="cutoff_hz"):
        d.FilterSpec(cutoff_hz=-1.0)
    with pytest.raises(ValueError, match="filter method"):
        d.FilterSpec("kalman")
    with pytest.raises(ValueError, match="uniform sampling"):
        d._check_uniform(np.array([0.0, 1e-3, 2e-3, 3.5e-3]))
