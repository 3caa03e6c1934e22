"""Real-robot-like simulated logs (``mecjax simulate --input/--jitter/--stale/--delay``,
:mod:`mecjax.robot_logs`), each option checked against an independent computation:
the jitter's distribution, the stale rows' count and content, the delayed duty through
the DC motor equation by hand against the paper model's inverse dynamics (3.28), and the
odometry twist against the pose's finite differences rotated into the body frame."""

import json
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mecjax
from mecjax import dynamics, robot_logs
from mecjax.cli import main
from mecjax.recording import Recording, load, stale_rows
from mecjax.sensors import SensorNoise, apply_noise

# One simulated log (one compilation): 13 kg robot, duty at 12 V through the paper model, logged at a nominal
# 250 Hz with +-20 % jitter on a 1 kHz integration grid, input delay 20 ms, inputs ramped between rows,
# gearbox Coulomb and viscous friction, and one 0.3 s stop (zero duty: the motors brake) in the middle.
DELAY = 0.02
TAU_C, B = 0.05, np.array([0.003, 0.002, 0.003, 0.004])  # [N m], [N m s/rad]
LOG = ["--preset", "competition", "--model", "paper", "--input", "duty", "--duration", "2", "--rate", "250",
       "--integration-rate", "1000", "--jitter", "0.2", "--delay", str(DELAY), "--input-hold", "linear",
       "--record", "phi_dot,pose,twist,yaw_rate", "--seed", "4", "--gearbox-coulomb", str(TAU_C),
       "--gearbox-viscous", ",".join(map(str, B)), "--stops", "1", "--stop-length", "0.3"]


@pytest.fixture(scope="module")
def duty_log(tmp_path_factory):
    out = tmp_path_factory.mktemp("log") / "robot.csv"
    assert main(["simulate", "--out", str(out), *LOG]) == 0
    return load(out), out


def _derivative(t, f):
    """Second-order three-point derivative on a non-uniform grid (interior points)."""
    hm = (t[1:-1] - t[:-2])[:, None]
    hp = (t[2:] - t[1:-1])[:, None]
    f = f.reshape(len(t), -1)
    return (hm**2 * f[2:] - hp**2 * f[:-2] + (hp**2 - hm**2) * f[1:-1]) / (hm * hp * (hm + hp))


def test_duty_log_times_and_sidecar(duty_log):
    rec, out = duty_log
    steps = rec.t * 1000.0
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-9)  # on the 1 ms grid
    intervals = np.round(np.diff(steps))
    assert intervals.min() >= 3 and intervals.max() <= 5  # 4 ms +-20 %, rounded to 1 ms
    assert len(set(intervals)) == 3  # jittered, not uniform
    assert rec.input_kind == "duty" and rec.motion_groups == ("phi_dot", "pose", "twist", "yaw_rate")
    np.testing.assert_array_equal(rec.voltage, 12.0)
    # goBILDA 5203 312 rpm datasheet by hand: R_a = V / I_stall, k_t = T_stall / (G I_stall),
    # k_e = (V - R_a I_0) / (G omega_0).
    R_a = 12.0 / 9.2
    side = json.loads(out.with_suffix(".json").read_text())
    assert side["motor"].pop("zero_power") == "brake"
    assert side["motor"] == pytest.approx(dict(gear_ratio=19.2, k_t=24.3 * 0.0980665 / (19.2 * 9.2),
                                               k_e=(12.0 - R_a * 0.25) / (19.2 * 312 * 2 * np.pi / 60),
                                               resistance=R_a), rel=1e-12)
    assert side["meta"]["delay"] == DELAY and side["meta"]["jitter"] == 0.2
    assert side["meta"]["losses"] == {"tau_c": [TAU_C] * 4, "b": B.tolist(), "d": [0.0] * 3}
    assert side["meta"]["stops"] == [[0.85, 1.15]]
    in_stop = (rec.t >= 0.85) & (rec.t < 1.15)
    assert in_stop.sum() > 50 and np.all(rec.duty[in_stop] == 0)
    assert np.all(rec.duty[1:][~in_stop[1:]] != 0)  # elsewhere the design (at rest at t = 0)
    header = out.read_text().splitlines()[0]
    assert header == "t,duty1,duty2,duty3,duty4,voltage,phi_dot1,phi_dot2,phi_dot3,phi_dot4,x,y,beta,v_x,v_y,beta_dot,yaw_rate"


def _away_from_the_stop(rec):
    """The interior rows whose 3-point stencil is clear of the torque's steps at the stop's edges."""
    keep = np.all([np.abs(rec.t[1:-1] - (edge + DELAY)) > 0.015 for edge in (0.85, 1.15)], axis=0)
    assert keep.sum() > 470
    return keep


def _hand_torque(rec, delay):
    """tau = G k_t (u(t - delay) V - G k_e phi_dot) / R_a, the duty ramped between rows (by hand)."""
    m = rec.motor
    u = np.column_stack([np.interp(rec.t - delay, rec.t, rec.duty[:, j]) for j in range(4)])
    G = m["gear_ratio"]
    return G * m["k_t"] * (u * rec.voltage[:, None] - G * m["k_e"] * rec.phi_dot) / m["resistance"]


def test_delayed_duty_through_the_motor_equation_by_hand(duty_log):
    rec, _ = duty_log
    p = mecjax.RobotParams.competition()  # without the gearbox friction: added by hand below
    phi_ddot = _derivative(rec.t, rec.phi_dot)
    inverse = np.asarray(jax.vmap(lambda v, a: dynamics.inverse_dynamics(p, v, a, model="paper"))(
        jnp.asarray(rec.phi_dot[1:-1]), jnp.asarray(phi_ddot)))
    # the gearbox: tau_c sgn(phi_dot) with the smooth sign (4.2) tanh(10 phi_dot / 2), and b phi_dot
    phi_dot = rec.phi_dot[1:-1]
    inverse = inverse + TAU_C * np.tanh(5.0 * phi_dot) + B * phi_dot
    # The finite differences cannot follow the torque's step at the stop's edges (seen DELAY late): those rows
    # are left out; elsewhere they straddle the ramped duty's kinks (between rows): an RMS error.
    keep = _away_from_the_stop(rec)
    inverse = inverse[keep]
    rms = np.sqrt(np.mean(inverse**2))
    assert rms > 0.05  # [N m] the robot is driven
    err = {d: np.sqrt(np.mean((_hand_torque(rec, d)[1:-1][keep] - inverse) ** 2)) / rms
           for d in (DELAY, DELAY - 0.005, 0.0)}
    assert err[DELAY] < 3e-3, err
    assert err[DELAY - 0.005] > 5 * err[DELAY] and err[0.0] > 10 * err[DELAY], err  # the delay is 20 ms


def test_twist_is_the_pose_rate_in_the_body_frame(duty_log):
    rec, _ = duty_log
    world = _derivative(rec.t, rec.pose)
    beta = rec.pose[1:-1, 2]
    c, s = np.cos(beta), np.sin(beta)
    body = np.column_stack([c * world[:, 0] + s * world[:, 1], -s * world[:, 0] + c * world[:, 1], world[:, 2]])
    speed = np.abs(rec.twist).max(axis=0)
    assert speed.min() > 0.02  # every component moves (by far more than the tolerance below)
    keep = _away_from_the_stop(rec)
    np.testing.assert_allclose(body[keep], rec.twist[1:-1][keep], atol=2e-3 * speed.max())
    np.testing.assert_array_equal(rec.yaw_rate, rec.twist[:, 2])


def test_log_times_jitter_statistics():
    rng = np.random.default_rng(0)
    idx = robot_logs.log_times(400_000, 40.0, 1e-3, 0.2, rng)  # 400 s at a nominal 40 Hz, 1 ms grid
    d = np.diff(idx)
    assert idx[0] == 0 and idx[-1] <= 400_000 and d.min() >= 20 and d.max() <= 30
    # round(25 + 5 U), U uniform: 21..29 each with probability 1/10, 20 and 30 with 1/20.
    values, counts = np.unique(d, return_counts=True)
    expected = np.where((values == 20) | (values == 30), 0.05, 0.1) * d.size
    assert list(values) == list(range(20, 31))
    assert np.all(np.abs(counts - expected) < 5 * np.sqrt(expected))
    assert abs(d.mean() - 25) < 5 * d.std() / np.sqrt(d.size)
    # No jitter: every period exactly; a period off the grid is refused.
    np.testing.assert_array_equal(robot_logs.log_times(100, 40.0, 1e-3), [0, 25, 50, 75, 100])
    with pytest.raises(ValueError, match="whole number of integration steps"):
        robot_logs.log_times(100, 30.0, 1e-3)
    with pytest.raises(ValueError, match="shrink below one integration step"):
        robot_logs.log_times(100, 400.0, 1e-3, 0.9, rng)
    with pytest.raises(ValueError, match="less than half an integration step"):
        robot_logs.log_times(100, 100.0, 1e-2, 0.2, rng)  # the log rate is the integration rate


def test_held_input_zoh_linear_and_delay():
    times = jnp.array([0.0, 0.1, 0.25])
    values = jnp.array([[1.0], [3.0], [-2.0]])
    zoh = robot_logs.HeldInput(times, values, jnp.asarray(0.02), "zoh")
    lin = robot_logs.HeldInput(times, values, jnp.asarray(0.02), "linear")
    # (t, zoh, linear) by hand: the input seen at t is the log's at t - 0.02 s.
    for t, z, l in [(0.0, 1, 1), (0.019, 1, 1), (0.07, 1, 1 + 2 * 0.05 / 0.1), (0.119, 1, 1 + 2 * 0.099 / 0.1),
                    (0.121, 3, 3 - 5 * 0.001 / 0.15), (0.3, -2, -2)]:
        assert float(zoh(t)[0]) == z, t
        assert float(lin(t)[0]) == pytest.approx(l, rel=1e-12), t


def _log_rec(n=200):
    rng = np.random.default_rng(1)
    t = np.arange(n) * 0.025
    return Recording(t, duty=rng.uniform(-0.5, 0.5, (n, 4)), voltage=np.full(n, 12.0),
                     pose=np.cumsum(rng.normal(0, 0.01, (n, 3)), axis=0), twist=rng.normal(0, 0.1, (n, 3)),
                     yaw_rate=rng.normal(0, 0.1, n), geometry=dict(R=0.038, r=0.01, s_x=0.115, s_y=0.135, g=9.81))


def test_stale_rows_repeat_the_motion_while_the_inputs_change():
    rec = _log_rec()
    stale, rows = robot_logs.mark_stale(rec, 0.1, np.random.default_rng(3))
    assert rows.size == round(0.1 * 199) and rows.min() >= 1
    for r in rows:
        for g in ("pose", "twist", "yaw_rate"):
            np.testing.assert_array_equal(getattr(stale, g)[r], getattr(stale, g)[r - 1])
    fresh = np.setdiff1d(np.arange(rec.n), rows)
    np.testing.assert_array_equal(stale.pose[fresh], rec.pose[fresh])
    np.testing.assert_array_equal(stale.duty, rec.duty)
    np.testing.assert_array_equal(stale_rows(stale), rows)  # the recording's own detector finds them all
    assert stale.meta["stale_rows"] == rows.tolist()


def test_odometry_and_motor_noise_levels():
    rec = _log_rec(20_000)
    noise = SensorNoise(twist_sd=(0.01, 0.02, 0.03), yaw_rate_sd=0.004, voltage_sd=0.05, pose_sd=0.001)
    noisy = apply_noise(rec, noise, 7)
    for got, sd in [(noisy.twist - rec.twist, [0.01, 0.02, 0.03]), (noisy.yaw_rate - rec.yaw_rate, 0.004),
                    (noisy.voltage - rec.voltage, 0.05), (noisy.pose - rec.pose, 0.001)]:
        np.testing.assert_allclose(got.std(axis=0), sd, rtol=0.03)
    np.testing.assert_array_equal(noisy.duty, rec.duty)  # commanded: logged exactly
    # The older channels' realisations are unchanged by the new ones.
    old = apply_noise(rec, SensorNoise(pose_sd=0.001), 7)
    np.testing.assert_array_equal(old.pose, noisy.pose)
    with pytest.raises(ValueError, match="apply to torque readings, but this recording's input is duty"):
        apply_noise(rec, SensorNoise(torque_sd=0.1), 0)


def test_design_inputs_invert_the_actuators():
    motor = mecjax.params.MotorParams.gobilda_5203_312rpm()
    rng = np.random.default_rng(2)
    tau, phi_dot = rng.normal(0, 0.5, (5, 4)), rng.normal(0, 10, (5, 4))
    i = robot_logs.design_inputs("current", tau, motor=motor)
    np.testing.assert_allclose(i * 19.2 * motor.k_t, tau, rtol=1e-12)
    u = robot_logs.design_inputs("duty", tau, phi_dot, motor, 14.0)
    by_hand = 19.2 * motor.k_t * (u * 14.0 - 19.2 * motor.k_e * phi_dot) / motor.resistance
    np.testing.assert_allclose(by_hand, tau, rtol=1e-10, atol=1e-12)
    duty = robot_logs.actuator_for("duty", motor, 14.0, "coast")
    np.testing.assert_allclose(duty.torque(jnp.asarray(u), jnp.asarray(phi_dot)), tau, rtol=1e-10, atol=1e-12)
    assert float(jnp.abs(duty.torque(jnp.zeros(4), jnp.full(4, 5.0))).max()) == 0.0  # coasting: no torque


def test_stale_rows_from_the_command_line(tmp_path):
    out = tmp_path / "run.npz"
    # Torque logged at the integration rate: the compilation of tests/test_cli_simulate.py.
    assert main(["simulate", "--out", str(out), "--duration", "3", "--rate", "100", "--stale", "0.05",
                 "--record", "pose,twist,yaw_rate"]) == 0
    rec = load(out)
    rows = np.asarray(rec.meta["stale_rows"])
    assert rows.size == 15
    np.testing.assert_array_equal(stale_rows(rec), rows)
    np.testing.assert_array_equal(rec.twist[rows], rec.twist[rows - 1])


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--input", "torque", "--voltage", "12"], "--voltage applies to --input duty, not --input torque"),
        (["--input", "current", "--zero-power", "coast"], "--zero-power applies to --input duty"),
        (["--motor-json", "{d}/motor.json"], "--motor-json applies to --input current or duty"),
        (["--input", "duty", "--voltage", "-3"], "--voltage must be a positive number of volts"),
        (["--input", "duty", "--torque-noise-sd", "0.1"], "--torque-noise-sd applies to --input torque"),
        (["--input", "duty", "--current-noise", "0.1"], "--current-noise applies to --input current"),
        (["--input", "duty", "--input-hold", "function"], "--input-hold function needs --input torque or current"),
        (["--jitter", "1.0"], r"--jitter must be a fraction of the sample period in \[0, 1\)"),
        (["--stale", "-0.1"], r"--stale must be a fraction of the rows in \[0, 1\)"),
        (["--delay", "-0.01"], "--delay must be a non-negative number of seconds"),
        (["--integration-rate", "0"], "--integration-rate must be a positive number"),
        (["--rate", "30", "--integration-rate", "1000"], "must be a whole multiple of --rate"),
        (["--rate", "40", "--integration-rate", "1000", "--duration", "1.0005"], "not a whole number of integration steps"),
        (["--input", "current", "--motor-json", "{d}/bad_motor.json"], r"unknown field\(s\) \['kt'\]"),
        (["--input", "current", "--motor-json", "{d}/neg_motor.json"], "'k_t' must be positive"),
        (["--twist-noise", "1,2"], "--twist-noise must be one number or v_x,v_y,beta_dot"),
        (["--stops", "-1"], "--stops must be a non-negative number"),
        (["--stops", "1", "--stop-length", "0"], "--stop-length must be a positive number"),
        (["--input", "current", "--stops", "2", "--stop-length", "0.5"], r"--stops 2 of --stop-length 0.5 s do not fit"),
        (["--stops", "1", "--input-hold", "function"], "--stops need a held input"),
        (["--gearbox-coulomb", "0.1,0.1"], r"--gearbox-coulomb must be one non-negative number or 4 \(tau_c1"),
        (["--gearbox-viscous", "0.1,-1,0,0"], r"--gearbox-viscous must be .*got -1 \(column 2, b2\)"),
        (["--body-damping", "x"], r"--body-damping must be one non-negative number or 3 \(d_x,d_y,d_beta\)"),
        (["--record", "yaw_rate"], "yaw_rate alone gives only the heading rate"),
        (LOG + ["--voltage", "1"], r"needs a duty of .* outside \[-1, 1\]"),  # the fixture's compilation
    ],
)
def test_log_option_errors(tmp_path, capsys, extra, message):
    (tmp_path / "motor.json").write_text('{"k_t": 0.01}')
    (tmp_path / "bad_motor.json").write_text('{"kt": 0.01}')
    (tmp_path / "neg_motor.json").write_text('{"k_t": -0.01}')
    before = set(tmp_path.iterdir())
    args = [a.format(d=tmp_path) for a in extra]
    if "--duration" not in args:
        args += ["--duration", "1"]
    rc = main(["simulate", "--out", str(tmp_path / "run.npz"), *args])
    err = capsys.readouterr().err
    assert rc == 1, err
    assert err.splitlines()[-1].startswith("mecjax simulate: error:")
    assert len(err.strip().splitlines()[-1]) < 300 and re.search(message, err), err
    assert set(tmp_path.iterdir()) == before
