"""Model-free noise levels (identification/noise_level.py), against signals of known noise:
white noise of a given sd on a known smooth signal (uniform and jittered time), quantised
encoders (count / sqrt(12)), and the failure modes it must name instead of returning a level."""

import math

import numpy as np
import pytest

from identification.noise_level import difference_sd, noise_level, quantisation_step, recording_noise
from mecjax.recording import Recording
from mecjax.sensors import quantize_angle

N = 3000


def _smooth(t):
    """Three channels of a robot-like smooth motion (0.7-3 Hz), [m, m, rad]."""
    return np.column_stack([0.3 * np.sin(2 * np.pi * 0.7 * t) + 0.1 * np.sin(2 * np.pi * 2.3 * t + 1),
                            0.5 * t + 0.2 * np.cos(2 * np.pi * 1.5 * t), np.sin(2 * np.pi * 3 * t)])


@pytest.mark.parametrize("rate", [1000.0, 40.0])
@pytest.mark.parametrize("jitter", [0.0, 0.2])
def test_white_noise_of_known_sd_on_a_smooth_signal(rate, jitter):
    """Recovered within 5 % (3000 samples: the estimate scatters by about 2 %), on a uniform grid and on
    one jittered by +-20 % of the interval."""
    rng = np.random.default_rng(int(rate) + int(10 * jitter))
    h = 1.0 / rate
    t = np.arange(N) * h + (rng.uniform(-jitter, jitter, N) * h if jitter else 0.0)
    sd = np.array([2e-3, 1e-3, 4e-3])
    level = noise_level(t, _smooth(t) + rng.normal(size=(N, 3)) * sd)
    assert level.ok.all() and level.method == ("differences",) * 3
    np.testing.assert_allclose(level.sd, sd, rtol=0.05)


def test_uniform_grid_differences_are_the_binomial_formula():
    """On a uniform grid s_k is sd(Delta^k y) / sqrt(binom(2k, k)) (the formula by hand); a grid uniform but
    for 1e-7 of jitter takes the general divided-difference path and must agree with it."""
    rng = np.random.default_rng(3)
    t = np.arange(500) * 0.01
    y = np.sin(t) + rng.normal(size=500) * 1e-3
    s = difference_sd(t, y, max_order=5)[:, 0]
    for k in range(1, 6):
        d = np.diff(y, n=k)
        assert s[k - 1] == pytest.approx(np.std(d) / math.sqrt(math.comb(2 * k, k)), rel=1e-9)
    tj = t + rng.uniform(-1e-9, 1e-9, 500)
    np.testing.assert_allclose(difference_sd(tj, y, max_order=5)[:, 0], s, rtol=1e-4)


@pytest.mark.parametrize("counts", [4096, 1000])
def test_quantised_encoders_are_count_over_sqrt12(counts):
    """A moving wheel (several counts per sample) and a nearly still one (mostly the same count: the
    rounding errors are correlated, the differences alone would underestimate them): both count / sqrt(12)."""
    t = np.arange(2000) * 1e-3
    phi = np.column_stack([20 * t + 10 * np.sin(2 * np.pi * 0.5 * t), 0.1 * np.sin(t)])
    q = 2 * math.pi / counts
    level = noise_level(t, quantize_angle(phi, counts))
    assert level.method == ("quantisation", "quantisation")
    np.testing.assert_allclose(level.quantum, q, rtol=1e-9)
    np.testing.assert_allclose(level.sd, q / math.sqrt(12), rtol=1e-9)
    assert math.isnan(quantisation_step(np.sin(t)))  # a continuous signal has no step


def test_noise_above_the_quantisation_is_measured():
    """White noise of 5 counts before a 4096-count quantisation: sqrt(sd^2 + q^2 / 12) (within 5 %)."""
    rng = np.random.default_rng(5)
    t = np.arange(N) * 1e-3
    q = 2 * math.pi / 4096
    y = quantize_angle(20 * t + rng.normal(size=N) * 5 * q, 4096)
    level = noise_level(t, y)
    assert level.method == ("differences",)
    assert level.sd[0] == pytest.approx(math.hypot(5 * q, q / math.sqrt(12)), rel=0.05)


def _fails(t, y, said):
    level = noise_level(t, y)
    assert not level.ok[0] and math.isnan(level.sd[0])
    assert said in level.note[0], level.note[0]


def test_failure_modes_are_named():
    rng = np.random.default_rng(7)
    t = np.arange(2000) * 1e-3
    # noise-free: the differences fall to the float resolution
    _fails(t, np.sin(2 * np.pi * t), "no measurable noise")
    # sampled too slowly: a 3 Hz motion at 20 Hz under 1 mm of noise never reaches a noise floor
    t20 = np.arange(600) / 20.0
    _fails(t20, np.sin(2 * np.pi * 3 * t20) + rng.normal(size=600) * 1e-3, "still falling")
    # a random walk (not smooth at any scale) and noise correlated in time (AR(1), 20 samples) look like
    # noise of one interval but grow with the interval: refused
    _fails(t, np.cumsum(rng.normal(size=2000)) * 1e-3, "changes with the sampling interval")
    a = math.exp(-1 / 20)
    e = np.zeros(2000)
    w = rng.normal(size=2000) * 1e-3
    for k in range(1, 2000):
        e[k] = a * e[k - 1] + w[k]
    _fails(t, np.sin(t) + e, "changes with the sampling interval")
    _fails(t, np.full(2000, 0.3), "never changes")
    _fails(t[:20], rng.normal(size=20), "too few samples")


def test_recording_leaves_out_stale_rows_and_unwraps_the_heading():
    """A spinning robot's pose (heading wrapped to (-pi, pi]) with 1 mm / 2 mrad of noise, 5 % of its rows
    repeated by the logger while the torques change: the levels are the noise's (within 6 %; with the
    repeated rows kept, the heading's came out 2.3 times too high)."""
    rng = np.random.default_rng(11)
    n = N
    t = np.arange(n) * 0.01
    true = np.column_stack([0.2 * np.sin(t), 0.1 * np.cos(0.7 * t), 2.0 * t])
    sd = np.array([1e-3, 1e-3, 2e-3])
    pose = true + rng.normal(size=(n, 3)) * sd
    pose[:, 2] = np.angle(np.exp(1j * pose[:, 2]))  # wrapped
    stale = np.sort(rng.choice(np.arange(1, n), n // 20, replace=False))
    stale = stale[np.diff(stale, prepend=-5) > 1]  # single repeated rows
    pose[stale] = pose[stale - 1]
    tau = rng.normal(size=(n, 4))  # the inputs change at every row: a repeated pose is stale
    rec = Recording(t, tau, pose=pose)
    level = recording_noise(rec)["pose"]
    assert level.ok.all()
    np.testing.assert_allclose(level.sd, sd, rtol=0.06)
