"""simulate_recording and friends against independent computations: a hand
solution of straight-line motion, and the kinematic integration of an
excitation's designed body velocity."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mecjax
from mecjax import excitation, trajectories
from mecjax.params import FIELDS
from mecjax.recording import load, save
from mecjax.sensors import SensorNoise, apply_noise
from mecjax.simulation import _check_finite_trajectory, simulate_excitation, simulate_recording, simulate_set_trajectory

DT = 1e-2


def m_e(p):
    """Effective mass of pure translation: kinetic energy 1/2 (m_pc + 4 I_k / rho^2) v^2."""
    return p.m_pc + 4 * p.I_k / p.rho**2


def test_constant_torque_matches_the_hand_solution():
    # (The paper's model gives the same motion; its physics is tested with the
    # core, and both models run through simulate_excitation below.)
    model = "rigid"
    # f = 0 and equal torques c on all wheels: pure forward acceleration
    # 4 c / (rho m_e), so x(t) = 2 c t^2 / (rho m_e), phi = x / rho.
    p = mecjax.RobotParams.paper(f=0.0)
    c, n = 0.05, 40  # 40 rows, as below: one compilation
    rec = simulate_recording(p, np.full((n, 4), c), DT, model=model)
    assert rec.n == n  # zoh: the n states at which the n torques were applied
    t = np.arange(n) * DT
    np.testing.assert_allclose(rec.t, t, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(rec.tau, np.full((n, 4), c))
    x = 2 * c * t**2 / (p.rho * m_e(p))
    np.testing.assert_allclose(rec.pose[:, 0], x, rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(rec.pose[:, 1:], 0, atol=1e-14)
    np.testing.assert_allclose(rec.phi, np.repeat(x[:, None] / p.rho, 4, axis=1), rtol=1e-10, atol=1e-13)
    np.testing.assert_allclose(rec.phi_dot[:, 0], 4 * c * t / (p.rho**2 * m_e(p)), rtol=1e-10, atol=1e-13)
    # Geometry and truth from the parameters.
    assert rec.geometry == dict(R=p.R, r=p.r, s_x=p.s_x, s_y=p.s_y, g=p.g, lateral_gain=1.0)  # the ideal wheel, stated
    assert set(rec.meta["truth"]) == set(FIELDS)
    assert rec.meta["truth"]["m_k"] == p.m_k
    assert rec.meta["model"] == model and rec.meta["dt"] == DT and rec.meta["noise"] is None


def test_sampling_options_and_float32():
    p = mecjax.RobotParams.paper()
    tau = 0.05 * np.sin(np.arange(40)[:, None] * 0.3 + np.arange(4))
    full = simulate_recording(p, tau, DT)
    every = simulate_recording(p, tau, DT, sample_every=4, record=("pose",))
    np.testing.assert_array_equal(every.t, full.t[::4])
    np.testing.assert_array_equal(every.pose, full.pose[::4])
    np.testing.assert_array_equal(every.tau, tau[::4])
    assert every.groups == ("pose",) and every.sample_rate == pytest.approx(25.0)
    lin = simulate_recording(p, tau, DT, hold="linear")
    assert lin.n == 40  # 40 samples, 39 steps, 40 states
    # float32 in, float32 computed (dtype follows the inputs), close to float64.
    f32 = simulate_recording(p, tau.astype(np.float32), DT)
    np.testing.assert_allclose(f32.pose, full.pose, rtol=1e-4, atol=1e-6)


def test_torque_function_records_tau_at_sample_times():
    # The excitation's torque function is a pytree control: this rollout
    # shares its compilation with the next test's.
    p = mecjax.RobotParams.paper()
    exc = excitation.default_excitation(3.0)
    tau = exc.torques(p, "rigid")
    rec = simulate_recording(p, tau, DT, n_steps=300, state0=exc.initial_state(p), record=("phi_dot",))
    assert rec.n == 301 and rec.groups == ("phi_dot",)
    np.testing.assert_allclose(rec.tau[77], jax.jit(lambda t: tau(t))(77 * DT), rtol=1e-12)
    np.testing.assert_allclose(rec.tau[[0, -1]], 0.0, atol=1e-3)  # from rest to rest (friction only)
    assert np.abs(rec.tau).max() > 0.01


def test_excitation_is_followed_by_both_models():
    # Torques from the inverse dynamics drive the forward simulation; the
    # motion must follow the design, compared with an independent
    # kinematic integration of the designed body velocity.
    p = mecjax.RobotParams.paper()
    exc = excitation.default_excitation(3.0)
    t = np.arange(301) * DT
    pose = np.asarray(exc.pose(t))
    phi_dot = np.asarray(jax.jit(jax.vmap(lambda s: exc.wheel_motion(p, s)[0]))(t))
    assert np.abs(phi_dot).max() > 4.0  # a real motion
    for model in ("rigid", "paper"):
        rec = simulate_excitation(p, exc, DT, model=model)
        assert rec.n == 301
        np.testing.assert_allclose(rec.pose, pose, atol=1e-6)
        np.testing.assert_allclose(rec.phi_dot, phi_dot, atol=1e-4)
        assert rec.meta["excitation"]["duration"] == 3.0
        assert rec.meta["model"] == model
    # It starts and ends at rest.
    np.testing.assert_allclose(rec.phi_dot[[0, -1]], 0.0, atol=1e-4)


def test_set_trajectory_and_noise_round_trip(tmp_path):
    p = mecjax.RobotParams.paper()
    line = trajectories.StraightLine(t_r=0.5, c=10.0)
    clean = simulate_set_trajectory(p, line.pose, 1.0, DT, model="rigid")
    set_pose = np.asarray(jax.jit(jax.vmap(line.pose))(jnp.asarray(clean.t)))
    assert set_pose[-1, 0] > 0.1
    np.testing.assert_allclose(clean.pose, set_pose, atol=1e-6)
    noise = SensorNoise(torque_sd_rel=0.02, encoder_counts=4096, pose_sd=1e-3)
    rec = apply_noise(clean, noise, 3)
    assert np.std(rec.tau - clean.tau) == pytest.approx(0.02 * np.sqrt(np.mean(clean.tau**2)), rel=0.2)
    np.testing.assert_allclose(rec.phi, clean.phi, atol=np.pi / 4096 + 1e-12)
    assert rec.meta["noise"]["encoder_counts"] == 4096 and rec.meta["noise_seed"] == 3
    assert rec.meta["truth"] == clean.meta["truth"]
    save(rec, tmp_path / "line.npz")
    back = load(tmp_path / "line.npz")
    np.testing.assert_array_equal(back.tau, rec.tau)
    assert back.meta["truth"] == rec.meta["truth"]


def test_noise_argument_is_applied():
    p = mecjax.RobotParams.paper()
    tau = np.full((40, 4), 0.05)
    a = simulate_recording(p, tau, DT, noise=SensorNoise(torque_sd=0.01), seed=1)
    b = simulate_recording(p, tau, DT)
    np.testing.assert_array_equal(a.tau - b.tau, apply_noise(b, SensorNoise(torque_sd=0.01), 1).tau - b.tau)
    np.testing.assert_array_equal(a.pose, b.pose)  # the robot felt the true torques


def test_errors():
    p = mecjax.RobotParams.paper()
    tau = np.zeros((5, 4))
    with pytest.raises(ValueError, match="unknown motion group 'speed'"):
        simulate_recording(p, tau, DT, record=("speed",))
    with pytest.raises(ValueError, match="at least one motion group"):
        simulate_recording(p, tau, DT, record=())
    with pytest.raises(ValueError, match="sample_every must be a positive integer"):
        simulate_recording(p, tau, DT, sample_every=0)
    with pytest.raises(ValueError, match="noise must be a SensorNoise"):
        simulate_recording(p, tau, DT, noise=0.1)
    with pytest.raises(ValueError, match="one robot at a time"):
        simulate_recording(mecjax.RobotParams.paper(m_p=np.array([1.0, 2.0])), tau, DT)
    with pytest.raises(ValueError, match="I_k must be positive for model='paper'"):
        simulate_recording(p.replace(I_k=0.0), tau, DT, model="paper")
    with pytest.raises(ValueError, match="whole number of steps"):
        simulate_excitation(p, excitation.default_excitation(3.0), 0.007)


def test_divergence_is_reported():
    n = 5
    pose = np.zeros((n, 3))
    pose[3, 1] = np.nan
    traj = mecjax.Trajectory(np.arange(n) * DT, pose, np.zeros((n, 4)), np.zeros((n, 4)), np.zeros((n, 3)))
    with pytest.raises(ValueError, match=r"simulation diverged: pose is not finite from step 3 \(t = 0.03 s\)"):
        _check_finite_trajectory(traj, DT)


def test_held_torque_samples_replay_exactly():
    # torque_hold="zoh": the recording is what rollout(hold="zoh") of its own
    # torques gives, the model an output-error fit replays.
    p = mecjax.RobotParams.paper()
    exc = excitation.default_excitation(3.0)
    rec = simulate_excitation(p, exc, DT, torque_hold="zoh")
    assert rec.n == 301 and rec.meta["torque_hold"] == "zoh" and rec.meta["hold"] == "zoh"
    # (All 301 torques: one step more than recorded, the same compilation.)
    replay = mecjax.rollout(p, exc.initial_state(p), rec.tau, DT, model="rigid", hold="zoh")
    np.testing.assert_allclose(replay.pose[:-1], rec.pose, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(replay.phi_dot[:-1], rec.phi_dot, rtol=1e-13, atol=1e-13)
    # Zero-order hold is first order: close to the function-driven motion, not equal.
    exact = np.asarray(exc.pose(np.asarray(rec.t)))
    err = np.abs(rec.pose - exact).max()
    assert 1e-7 < err < 1e-2
    with pytest.raises(ValueError, match="torque_hold must be one of"):
        simulate_excitation(p, exc, DT, torque_hold="cubic")
    with pytest.raises(ValueError, match="give torque_hold"):
        simulate_excitation(p, exc, DT, hold="zoh")
