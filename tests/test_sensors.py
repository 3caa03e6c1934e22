"""Sensor models: quantisation step, noise statistics, reproducibility, zero noise."""

import math

import jax
import numpy as np
import pytest

from mecjax.recording import Recording
from mecjax.sensors import SensorNoise, apply_noise, make_rng, quantize_angle


def clean(n=20000, seed=1):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 1e-3
    tau = rng.normal(0.0, 0.3, size=(n, 4))
    phi = np.cumsum(rng.uniform(0.0, 0.02, size=(n, 4)), axis=0)
    phi_dot = rng.normal(0.0, 5.0, size=(n, 4))
    pose = rng.normal(size=(n, 3))
    return Recording(t, tau, phi=phi, phi_dot=phi_dot, pose=pose, geometry=dict(R=0.035), meta={"a": 1})


def test_zero_noise_leaves_data_unchanged():
    rec = clean(100)
    out = apply_noise(rec, SensorNoise(), 0)
    for name in ("t", "tau", "phi", "phi_dot", "pose"):
        np.testing.assert_array_equal(getattr(out, name), getattr(rec, name))
    assert out.geometry == rec.geometry
    assert out.meta["a"] == 1 and out.meta["noise"]["torque_sd_total"] == 0.0
    assert SensorNoise().is_zero and not SensorNoise.realistic().is_zero


@pytest.mark.parametrize("counts", [4096, 1000, 7])
def test_quantisation_step_is_two_pi_over_counts(counts):
    rec = clean(3000)
    out = apply_noise(rec, SensorNoise(encoder_counts=counts), 0)
    step = 2 * math.pi / counts
    k = out.phi / step
    np.testing.assert_allclose(k, np.round(k), atol=1e-9)  # on the lattice of counts
    err = out.phi - rec.phi
    assert np.abs(err).max() <= step / 2 + 1e-12  # nearest count
    # The error fills the quantisation interval (uniform, sd = step / sqrt(12)).
    assert np.std(err) == pytest.approx(step / math.sqrt(12), rel=0.05)
    # Consecutive distinct readings differ by whole counts, the smallest by one count.
    d = np.abs(np.diff(out.phi[:, 0]))
    assert d[d > step / 2].min() == pytest.approx(step, rel=1e-9)
    # Only phi changed.
    np.testing.assert_array_equal(out.tau, rec.tau)


def test_quantize_angle_by_hand():
    step = 2 * math.pi / 8
    np.testing.assert_allclose(quantize_angle([0.0, 0.4 * step, 0.6 * step, -1.4 * step, 3.0], 8), [0, 0, step, -step, 4 * step])


def test_torque_noise_statistics_absolute_and_relative():
    rec = clean()
    rms = np.sqrt(np.mean(rec.tau**2))
    for noise, sd in [
        (SensorNoise(torque_sd=0.01), 0.01),
        (SensorNoise(torque_sd_rel=0.02), 0.02 * rms),
        (SensorNoise(torque_sd=0.01, torque_sd_rel=0.02), math.hypot(0.01, 0.02 * rms)),
    ]:
        out = apply_noise(rec, noise, 3)
        e = out.tau - rec.tau
        # 80 000 samples: the sample sd is within ~0.5 % of sd; allow 2 %.
        assert np.std(e) == pytest.approx(sd, rel=0.02)
        assert abs(np.mean(e)) < 4 * sd / math.sqrt(e.size)
        assert out.meta["noise"]["torque_sd_total"] == pytest.approx(sd, rel=1e-12)
        np.testing.assert_array_equal(out.phi, rec.phi)


def test_speed_and_pose_noise_statistics():
    rec = clean()
    out = apply_noise(rec, SensorNoise(speed_sd=0.05, pose_sd=(1e-3, 2e-3, 5e-3)), 4)
    assert np.std(out.phi_dot - rec.phi_dot) == pytest.approx(0.05, rel=0.02)
    np.testing.assert_allclose(np.std(out.pose - rec.pose, axis=0), [1e-3, 2e-3, 5e-3], rtol=0.03)
    # Independent channels: speed and pose errors uncorrelated.
    c = np.corrcoef((out.phi_dot - rec.phi_dot)[:, 0], (out.pose - rec.pose)[:, 0])[0, 1]
    assert abs(c) < 0.05
    np.testing.assert_array_equal(out.tau, rec.tau)


def test_reproducible_with_a_seed():
    rec = clean(500)
    noise = SensorNoise(torque_sd=0.1, speed_sd=0.1, pose_sd=0.01, encoder_counts=64)
    a, b, c = (apply_noise(rec, noise, s) for s in (7, 7, 8))
    np.testing.assert_array_equal(a.tau, b.tau)
    np.testing.assert_array_equal(a.pose, b.pose)
    assert not np.array_equal(a.tau, c.tau)
    # Changing one channel's level leaves another channel's realisation as it was.
    d = apply_noise(rec, SensorNoise(torque_sd=0.1, speed_sd=0.3, pose_sd=0.01), 7)
    np.testing.assert_array_equal(a.tau, d.tau)
    np.testing.assert_allclose(d.phi_dot - rec.phi_dot, 3 * (a.phi_dot - rec.phi_dot), rtol=1e-9, atol=1e-12)
    # numpy Generators and jax keys work as seeds, reproducibly.
    g1 = apply_noise(rec, noise, np.random.default_rng(5))
    g2 = apply_noise(rec, noise, np.random.default_rng(5))
    np.testing.assert_array_equal(g1.tau, g2.tau)
    k1 = apply_noise(rec, noise, jax.random.key(5))
    k2 = apply_noise(rec, noise, jax.random.PRNGKey(5))
    np.testing.assert_array_equal(k1.tau, k2.tau)
    assert len(make_rng(0, 3)) == 3


@pytest.mark.parametrize(
    "kwargs, pattern",
    [
        (dict(torque_sd=-1.0), "torque_sd must be non-negative"),
        (dict(torque_sd_rel=math.nan), "torque_sd_rel must be a finite number"),
        (dict(encoder_counts=0), "encoder_counts must be a positive integer"),
        (dict(encoder_counts=10.5), "encoder_counts must be a positive integer"),
        (dict(pose_sd=(1.0, 2.0)), r"pose_sd must be one number or \(x"),
        (dict(pose_sd=(1.0, -2.0, 0.0)), r"pose_sd\[1\] must be finite and non-negative"),
        (dict(speed_sd="big"), "speed_sd must be a finite number"),
        (dict(torque_sd=10**400), "torque_sd must be a finite number"),
        (dict(pose_sd="abc"), r"pose_sd\[0\] must be finite and non-negative, got 'abc'"),
        (dict(pose_sd=(0.1, None, 0.1)), r"pose_sd\[1\] must be finite and non-negative, got None"),
        (dict(encoder_counts="4096"), "encoder_counts must be a positive integer"),
        (dict(n_rollers=float("nan")), "n_rollers must be a positive integer"),
    ],
)
def test_bad_settings(kwargs, pattern):
    with pytest.raises(ValueError, match=pattern):
        SensorNoise(**kwargs)


def test_dict_round_trip_and_bad_seed():
    noise = SensorNoise(torque_sd=0.1, encoder_counts=128, pose_sd=0.002)
    assert SensorNoise.from_dict(noise.to_dict()) == noise
    with pytest.raises(ValueError, match="seed must be"):
        apply_noise(clean(10), noise, "seven")
    with pytest.raises(ValueError, match="seed must be a non-negative integer, got -1"):
        apply_noise(clean(10), noise, -1)


@pytest.mark.parametrize("kwargs, field", [(dict(pose_sd=1e308), "pose_sd"), (dict(torque_sd=1e308), "torque_sd")])
def test_noise_too_large_for_float64_is_named(kwargs, field):
    # 1e308 is a finite sd, but sd * N(0, 1) overflows for about a third of the samples
    with pytest.raises(ValueError, match=rf"SensorNoise: the noise on \w+ is not finite: .*{field}.* too large"):
        apply_noise(clean(50), SensorNoise(**kwargs), 0)


def test_roller_ripple_amplitude_and_order():
    rec = clean(4000)
    A, n = 0.02, 8
    out = apply_noise(rec, SensorNoise(roller_ripple=A, n_rollers=n), 2)
    e = out.tau - rec.tau
    for i in range(4):
        basis = np.column_stack([np.sin(n * rec.phi[:, i]), np.cos(n * rec.phi[:, i])])
        c, *_ = np.linalg.lstsq(basis, e[:, i], rcond=None)
        assert math.hypot(*c) == pytest.approx(A, rel=1e-10)
        np.testing.assert_allclose(basis @ c, e[:, i], atol=1e-12)  # nothing else added
    np.testing.assert_array_equal(out.phi, rec.phi)  # the motion does not feel it
    # Adding ripple leaves the white torque noise's realisation unchanged.
    white = apply_noise(rec, SensorNoise(torque_sd=0.01), 2).tau - rec.tau
    both = apply_noise(rec, SensorNoise(torque_sd=0.01, roller_ripple=A, n_rollers=n), 2).tau - rec.tau
    np.testing.assert_allclose(both - e, white, atol=1e-12)


def test_roller_ripple_needs_wheel_angles():
    rec = clean(10)
    no_phi = Recording(rec.t, rec.tau, pose=rec.pose)
    with pytest.raises(ValueError, match="roller_ripple needs the wheel angles phi"):
        apply_noise(no_phi, SensorNoise(roller_ripple=0.01), 0)
    with pytest.raises(ValueError, match="n_rollers must be a positive integer"):
        SensorNoise(n_rollers=0)
