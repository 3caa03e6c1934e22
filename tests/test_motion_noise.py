"""Errors in the variables of least squares (identification.motion_noise), against independent references."""

import jax
import numpy as np
import pytest

jax.config.update("jax_enable_x64", True)

from identification import least_squares, motion_noise  # noqa: E402


def test_white_noise_sd_on_irregular_times_with_stale_rows():
    # a smooth 1 Hz signal plus known white noise on jittered 40 Hz times; every 50th row repeats the last
    rng = np.random.default_rng(3)
    dt = 0.025 * (1.0 + 0.2 * rng.uniform(-1, 1, 4000))
    t = np.cumsum(dt)
    sd = np.array([0.01, 0.02, 0.005])
    x = np.column_stack([np.sin(2 * np.pi * t), 0.5 * np.cos(2 * np.pi * 0.7 * t), t**2 / 100])
    y = x + rng.standard_normal(x.shape) * sd
    stale = np.arange(10, 4000, 50)
    y[stale] = y[stale - 1]
    fresh = np.ones(t.size, bool)
    fresh[stale] = False
    est = motion_noise.white_noise_sd(t, y, fresh)
    # the sd of a variance estimate from ~4000 differences is a few per cent
    np.testing.assert_allclose(est, sd, rtol=0.06)
    # noise-free samples of a smooth signal: well below the noise (a 1 Hz unit sine at 40 Hz leaks 6e-4)
    assert np.all(motion_noise.white_noise_sd(t, x, fresh) < 0.1 * sd)


def test_compensated_rows_remove_the_attenuation_of_a_noisy_regressor():
    # y = 2 x + 0.5 z with x measured with noise of known variance: OLS attenuates by var(x) / (var(x) + s^2),
    # the compensated normal equations (A^T A - n s^2 e e^T) theta = A^T y do not
    rng = np.random.default_rng(0)
    n, s = 200_000, 0.5
    x, z = rng.standard_normal(n), rng.standard_normal(n)
    y = 2.0 * x + 0.5 * z + 0.1 * rng.standard_normal(n)
    A = np.column_stack([x + s * rng.standard_normal(n), z])
    ols = np.linalg.lstsq(A, y, rcond=None)[0]
    assert ols[0] == pytest.approx(2.0 / (1.0 + s**2), rel=0.02)  # the textbook attenuation: 1.6
    S_AA = np.diag([n * s**2, 0.0])
    C, c = least_squares.compensated_rows(A, y, S_AA, np.zeros(2))
    np.testing.assert_allclose(C.T @ C, A.T @ A - S_AA, rtol=1e-10)
    np.testing.assert_allclose(C.T @ c, A.T @ y, rtol=1e-10)
    theta = np.linalg.lstsq(C, c, rcond=None)[0]
    np.testing.assert_allclose(theta, [2.0, 0.5], rtol=0.01)


def test_perturbation_moments_of_a_linear_map_are_its_gram_matrix():
    # rows linear in the perturbed samples: x = G v, so E[dx^T dx] = s^2 G^T G (summed over rows)
    from mecjax.recording import Recording

    t = np.arange(200) * 0.01
    twist = np.zeros((200, 3))
    rec = Recording(t, tau=np.zeros((200, 4)), twist=twist, geometry={"R": 0.05, "r": 0.01, "s_x": 0.1, "s_y": 0.1})
    G = np.random.default_rng(1).standard_normal((3, 2))

    def rows_of(r):
        return (np.asarray(r.twist) @ G)[:, None, :]  # (n, 1, 2)

    sd = np.array([0.3, 0.3, 0.3])
    S = motion_noise.perturbation_moments(rec, "twist", sd, rows_of, rows_of(rec), n_draws=40)
    np.testing.assert_allclose(S, 200 * 0.09 * G.T @ G, rtol=0.08, atol=0.08 * 200 * 0.09)


def test_odometry_twist_noise_no_longer_attenuates_the_fit(duty_log_noisy):
    """A 1 kHz current log with twist noise: ordinary least squares is biased low in m_e (I_k), the
    default (bias-compensated) fit is not, against the simulation's truth."""
    rec, truth = duty_log_noisy
    fixed = {"m_pc": truth["m_pc"]}
    ols = least_squares.fit_least_squares(rec, fixed=fixed, motion_noise="none", friction="coulomb")
    bc = least_squares.fit_least_squares(rec, fixed=fixed, friction="coulomb", noise_draws=8)
    m_e = truth["m_pc"] + 4 * truth["I_k"] / (truth["R"] + truth["r"]) ** 2
    e_ols = ols.base_values[0] / m_e - 1
    e_bc = bc.base_values[0] / m_e - 1
    assert e_ols < -0.005  # the attenuation (-0.9 % here)
    assert abs(e_bc) < 0.4 * abs(e_ols)  # -0.28 % (the rest is this short log's scatter)
    rep = bc.fit["recordings"][0]["motion_noise"]
    assert rep["corrected"] and rep["source"] == "twist"
    np.testing.assert_allclose(rep["sd"], [0.02, 0.02, 0.04], rtol=0.05)


@pytest.fixture(scope="module")
def duty_log_noisy():
    """5 s of the competition robot driven by currents at 1 kHz, odometry twist with 0.02 m/s noise."""
    import mecjax
    from mecjax import excitation
    from mecjax.params import MotorParams
    from mecjax.robot_logs import simulate_log
    from mecjax.sensors import SensorNoise

    params = mecjax.RobotParams.competition()
    exc = excitation.default_excitation(5.0)
    rec = simulate_log(params, exc.torques(params), exc.initial_state(params), 5.0, input_kind="current",
                       motor=MotorParams.gobilda_5203_312rpm(), rate=1000.0, integration_rate=1000.0,
                       record=("twist",), noise=SensorNoise(twist_sd=(0.02, 0.02, 0.04)), seed=1)
    truth = dict(rec.meta["truth"])
    truth["m_pc"] = float(params.m_pc)
    return rec, truth
