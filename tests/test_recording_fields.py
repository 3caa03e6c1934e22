"""Recording fields of real logs (issue 13): current and duty/voltage inputs,
odometry twist and gyro yaw rate, the sidecar's motor constants and
rolling radius, irregular time bases and stale rows."""

import json

import numpy as np
import pytest

import mecjax
from mecjax import kinematics, recording
from mecjax.recording import Recording, describe_rows, load, save, sidecar_path, stale_rows

GEOMETRY = dict(R=0.024, r=0.0, s_x=0.115, s_y=0.135, g=9.81)
MOTOR = dict(gear_ratio=19.2, k_t=None, k_e=0.0213, resistance=None, zero_power="brake")


def odometry_log(n=40, seed=0, **changes):
    """A duty-cycle log with jittered times, odometry pose and twist and a gyro."""
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.8, 1.2, n) * 0.025)  # 40 Hz, +-20 % jitter
    kwargs = dict(
        t=t,
        duty=rng.uniform(-0.9, 0.9, (n, 4)),
        voltage=12.6 - 0.01 * np.arange(n),
        pose=np.cumsum(rng.normal(size=(n, 3)) * 0.01, axis=0),
        twist=rng.normal(size=(n, 3)) * 0.3,
        yaw_rate=rng.normal(size=n) * 0.3,
        geometry=dict(GEOMETRY),
        motor=dict(MOTOR),
        meta={"notes": "odometry"},
    )
    kwargs.update(changes)
    return Recording(**kwargs)


def test_duty_odometry_recording_properties():
    rec = odometry_log()
    assert rec.input_kind == "duty"
    assert rec.motion_groups == ("pose", "twist", "yaw_rate")
    assert rec.groups == ("pose",)  # what the estimators read today
    assert rec.inputs.shape == (40, 5)
    assert rec.tau is None
    assert not rec.is_uniform()  # irregular times are accepted as they are
    assert rec.sample_rate == pytest.approx(39 / (rec.t[-1] - rec.t[0]))
    assert rec.motor == MOTOR
    assert "input=duty" in repr(rec)
    part = rec.slice(5, 20)
    np.testing.assert_array_equal(part.voltage, rec.voltage[5:20])
    assert part.motor == rec.motor


@pytest.mark.parametrize("suffix", [".npz", ".csv"])
def test_new_fields_round_trip(tmp_path, suffix):
    rec = odometry_log()
    path = tmp_path / f"run{suffix}"
    save(rec, path)
    back = load(path)
    for name in ("t", "duty", "voltage", "pose", "twist", "yaw_rate"):
        np.testing.assert_array_equal(getattr(back, name), getattr(rec, name), err_msg=name)
    assert back.motor == MOTOR and back.geometry == GEOMETRY
    side = json.loads(sidecar_path(path).read_text())
    assert side["motor"]["k_t"] is None and side["motor"]["zero_power"] == "brake"
    if suffix == ".csv":
        header = path.read_text().splitlines()[0].split(",")
        assert header == ["t", "duty1", "duty2", "duty3", "duty4", "voltage", "x", "y", "beta",
                          "v_x", "v_y", "beta_dot", "yaw_rate"]
    else:
        with np.load(path) as data:
            assert sorted(data.files) == ["duty", "pose", "t", "twist", "voltage", "yaw_rate"]


def test_current_recording_csv_columns(tmp_path):
    n = 5
    path = tmp_path / "cur.csv"
    cols = ["t", "current1", "current2", "current3", "current4", "phi_dot1", "phi_dot2", "phi_dot3", "phi_dot4"]
    rows = [[k * 1e-3] + [0.5 * k] * 4 + [0.1 * k] * 4 for k in range(n)]
    path.write_text(",".join(cols) + "\n" + "\n".join(",".join(map(str, r)) for r in rows) + "\n")
    rec = load(path)
    assert rec.input_kind == "current"
    np.testing.assert_array_equal(rec.current[:, 2], 0.5 * np.arange(n))


@pytest.mark.parametrize(
    "changes, pattern",
    [
        (dict(duty=None, voltage=None), r"needs one input: tau .* current .* duty .*; got none"),
        (dict(voltage=None), r"Recording\.duty needs Recording\.voltage"),
        (dict(tau=np.zeros((40, 4))), r"more than one input kind \(tau, duty\)"),
        (dict(pose=None, twist=None), r"at least one motion group: .* got only yaw_rate"),
        (dict(voltage=np.full(40, 12.0)[:, None]), r"Recording\.voltage must have shape \(N,\) = \(40,\)"),
        (dict(twist=np.zeros((40, 2))), r"Recording\.twist must have shape \(N, 3\)"),
        (dict(geometry=dict(rolling_radius=0.024, R=0.024)), r"either 'rolling_radius' or 'R' and 'r'"),
        (dict(motor=dict(k_t=-0.1)), r"motor\['k_t'\] must be a positive number \[N m/A\] or null"),
        (dict(motor=dict(kt=0.1)), r"motor has an unknown key 'kt'"),
        (dict(motor=dict(zero_power="float")), r"zero_power'\] must be 'brake', 'coast' or null"),
    ],
)
def test_bad_new_fields(changes, pattern):
    with pytest.raises(ValueError, match=pattern):
        odometry_log(**changes)


def test_unit_errors_are_named_with_1_based_rows():
    rec = odometry_log()
    duty = np.array(rec.duty)
    duty[6, 2] = 45.0  # percent
    with pytest.raises(ValueError, match=r"Recording\.duty: row 7, column 3 \(duty3\) is 45\.0: .*\[-1, 1\]"):
        rec.replace(duty=duty)
    with pytest.raises(ValueError, match=r"Recording\.voltage: row 1 is 12600\.0 V.*not millivolts"):
        rec.replace(voltage=rec.voltage * 1000)
    twist = np.array(rec.twist)
    twist[3, 1] = 300.0  # mm/s
    with pytest.raises(ValueError, match=r"Recording\.twist: row 4, column 2 \(v_y\) is 300 m/s"):
        rec.replace(twist=twist)
    with pytest.raises(ValueError, match=r"Recording\.yaw_rate: row \d+ is .* rad/s .*not deg/s"):
        rec.replace(yaw_rate=np.rad2deg(rec.yaw_rate) * 10)


def test_bad_sidecar_motor_and_rolling_radius(tmp_path):
    path = tmp_path / "run.npz"
    save(odometry_log(), path)
    side = sidecar_path(path)
    side.write_text(json.dumps({"rolling_radius": 0.024, "s_x": 0.115, "s_y": 0.135, "motor": {"k_t": "big"}}))
    with pytest.raises(ValueError, match=r"run\.json: 'motor'\['k_t'\] must be a positive number"):
        load(path)
    side.write_text(json.dumps({"rolling_radius": 0.024, "r": 0.01}))
    with pytest.raises(ValueError, match=r"run\.json: .*either 'rolling_radius' or 'R' and 'r'"):
        load(path)
    side.write_text(json.dumps({"rolling_radius": 0.024, "s_x": 0.115, "s_y": 0.135, "g": 9.81}))
    assert load(path).geometry == dict(R=0.024, r=0.0, s_x=0.115, s_y=0.135, g=9.81)


def test_rolling_radius_gives_the_same_kinematics():
    """R = rho, r = 0 is the same robot as any R, r with R + r = rho: the
    kinematic matrix (2.13) written out by hand depends on rho only."""
    rho, s_x, s_y = 0.05, 0.095, 0.158
    rec = odometry_log(geometry=dict(rolling_radius=rho, s_x=s_x, s_y=s_y))
    assert rec.geometry["R"] == rho and rec.geometry["r"] == 0.0
    L = s_x + s_y
    by_hand = np.array([[1, -1, -L], [1, 1, L], [1, 1, -L], [1, -1, L]]) / rho
    for R, r in ((rec.geometry["R"], rec.geometry["r"]), (0.035, 0.015)):
        p = mecjax.RobotParams.paper(R=R, r=r, s_x=s_x, s_y=s_y)
        np.testing.assert_allclose(np.asarray(kinematics.J(p)), by_hand, rtol=1e-12)


def test_stale_rows_hand_cases():
    n = 12
    t = np.arange(n) * 0.02
    duty = np.zeros((n, 4))
    duty[:, 0] = np.linspace(0, 0.5, n)  # the inputs change every row
    pose = np.cumsum(np.full((n, 3), 0.01), axis=0)
    pose[4] = pose[3]  # a repeated row while driven: stale
    pose[5] = pose[3]  # still repeated: stale
    pose[9] = pose[8]
    rec = Recording(t, duty=duty, voltage=np.full(n, 12.0), pose=pose)
    np.testing.assert_array_equal(stale_rows(rec), [4, 5, 9])
    assert describe_rows(stale_rows(rec)) == "3 stale rows: rows 5, 6, 10"
    assert describe_rows([]) == "no stale rows"
    # At rest under constant inputs the motion repeats too: not stale.
    rest = Recording(t, tau=np.zeros((n, 4)), pose=np.zeros((n, 3)), twist=np.zeros((n, 3)))
    assert stale_rows(rest).size == 0
    # Constant inputs, but the repeated twist says the robot moves while its pose stands still: stale.
    twist = np.tile([0.2, 0.0, 0.0], (n, 1))
    moving = Recording(t, tau=np.ones((n, 4)), pose=pose, twist=twist)
    np.testing.assert_array_equal(stale_rows(moving), [4, 5, 9])


def test_require_refuses_unsupported_kinds_by_name():
    rec = odometry_log()
    with pytest.raises(ValueError, match=r"least squares: supported input kind\(s\) tau \(wheel torques\); "
                                         r"this recording's input is duty with voltage"):
        rec.require("least squares")
    tau_rec = odometry_log(duty=None, voltage=None, tau=np.zeros((40, 4)), pose=None)
    with pytest.raises(ValueError, match=r"output error: motion group\(s\) read phi, phi_dot, pose; this recording has only twist"):
        tau_rec.require("output error")
    odometry_log(duty=None, voltage=None, tau=np.zeros((40, 4))).require("least squares")  # pose: accepted


def test_contract_names():
    assert recording.CSV_COLUMNS["duty"] == ("duty1", "duty2", "duty3", "duty4")
    assert recording.CSV_COLUMNS["current"] == ("current1", "current2", "current3", "current4")
    assert recording.CSV_COLUMNS["twist"] == ("v_x", "v_y", "beta_dot")
    assert recording.INPUT_KINDS == {"tau": ("tau",), "current": ("current",), "duty": ("duty", "voltage")}
    assert {"gear_ratio", "k_t", "k_e", "resistance", "zero_power"} <= set(recording.MOTOR_KEYS)  # the contract
    assert set(recording.MOTOR_KEYS) - {"gear_ratio", "k_t", "k_e", "resistance", "zero_power"} == {"efficiency"}


def test_competition_preset_and_its_motor_in_the_sidecar(tmp_path):
    """RobotParams.competition(): 13 kg, 96 mm wheels, 0.23 m x 0.27 m; the goBILDA 5203 312 rpm
    motor's constants reproduce its datasheet's stall torque and no-load speed (hand values)."""
    from mecjax.params import MotorParams

    p = mecjax.RobotParams.competition()
    assert float(p.m_pc) == pytest.approx(13.0)
    assert float(p.rho) == pytest.approx(0.048) and 2 * p.s_x == pytest.approx(0.23) and 2 * p.s_y == pytest.approx(0.27)
    assert mecjax.RobotParams.competition(m_p=14.0).m_p == 14.0
    with pytest.raises(TypeError, match="unknown RobotParams field"):
        mecjax.RobotParams.competition(mass=13.0)
    m = MotorParams.gobilda_5203_312rpm()
    stall = m.gear_ratio * m.k_t * m.voltage / m.resistance  # [N m] at the wheel, u = 1, phi_dot = 0
    assert stall == pytest.approx(24.3 * 0.0980665, rel=1e-12)  # 24.3 kg cm
    # No load: V = R_a I_0 + G k_e omega_0, with I_0 = 0.25 A and omega_0 = 312 rpm.
    assert (12.0 - m.resistance * 0.25) / (m.gear_ratio * m.k_e) == pytest.approx(312 * 2 * np.pi / 60, rel=1e-12)
    assert m.resistance == pytest.approx(12.0 / 9.2) and m.k_t < m.k_e
    rec = odometry_log(motor={**m.to_sidecar(), "zero_power": "coast"})
    save(rec, tmp_path / "run.npz")
    assert load(tmp_path / "run.npz").motor == {**m.to_sidecar(), "zero_power": "coast"}


def test_output_error_reads_an_odometry_twist_only_recording():
    """``groups`` stays the encoder and motion-capture groups (phi, phi_dot, pose); output error reads the twist
    and the yaw rate too (tests/test_output_error_twist.py fits them), so a torque recording with only odometry is
    prepared with weights on those channels; least squares differentiates the twist (tests/test_ls_actuators.py)."""
    from identification import differentiation
    from identification.output_error.data import _prepare
    from identification.output_error.states import _GROUPS

    rec = odometry_log(duty=None, voltage=None, tau=np.ones((40, 4)), pose=None, t=np.arange(40) * 0.02)
    assert rec.groups == () and rec.motion_groups == ("twist", "yaw_rate")
    assert differentiation.wheel_motion(rec).source == "twist"
    r = _prepare(rec, 0, "rigid", 1, None, mecjax.RobotParams.competition())
    w = r.w[0, :40]
    assert np.all(w[:, _GROUPS["twist"]].any(axis=1) | np.isin(np.arange(40), stale_rows(rec)))
    assert not w[:, _GROUPS["pose"]].any() and not w[:, _GROUPS["phi"]].any()


def test_a_duty_recording_has_no_torque_hold():
    """A duty recording's torque hold is refused by its input kind: its inputs reach the wheels through a motor
    model (both estimators take them so: tests/test_ls_actuators.py, tests/test_output_error_actuators.py)."""
    rec = odometry_log(t=np.arange(40) * 0.02, phi=np.zeros((40, 4)))
    pattern = (r"the torque hold .*: supported input kind\(s\) tau \(wheel torques\); "
               r"this recording's input is duty with voltage .*through a motor model")
    with pytest.raises(ValueError, match=pattern):
        rec.torque_hold


def test_slow_encoders_repeat_their_count_without_being_stale():
    """4096-count encoders of a wheel slower than one count per sample read the same count on consecutive
    rows while the torques change: the encoder's resolution, not a stale logger. A logger's repeat of a fast
    wheel's row (a jump of several counts at the next row) still is stale."""
    q = 2 * np.pi / 4096
    t = np.arange(400) * 1e-3
    speed = np.where(t < 0.2, 0.5, 8.0)  # [rad/s]: 0.33 counts per sample, then 5.2
    phi = np.floor(np.cumsum(speed * 1e-3)[:, None] * np.array([1.0, -1.0, 1.0, -1.0]) / q) * q
    tau = np.sin(40 * t)[:, None] * np.ones(4)
    rec = Recording(t, tau=tau, phi=phi, geometry=dict(R=0.03, r=0.005, s_x=0.1, s_y=0.1))
    assert stale_rows(rec).size == 0
    logged = phi.copy()
    logged[300] = logged[299]  # the logger repeated a row of the fast wheel
    np.testing.assert_array_equal(stale_rows(rec.replace(phi=logged)), [300])
    # float angles (no quantisation) repeated while driven stay stale, as before
    smooth = np.cumsum((speed + np.sin(30 * t)) * 1e-3)[:, None] * np.array([1.0, -1.0, 1.0, -1.0])
    smooth[100] = smooth[99]
    np.testing.assert_array_equal(stale_rows(rec.replace(phi=smooth)), [100])


def test_slow_encoders_beside_motion_capture_are_not_stale():
    """The project's MuJoCo roller logs: 4096-count encoders at 1 kHz of wheels turning 0.5-1.3 rad/s (at most
    one count per sample, so each wheel's change is 0 or 1 count and its count repeats on most rows) beside a
    motion-capture pose, torques changing every row. No row is a logger's repeat (none was made), so none may
    be stale: not with the pose (moving while the counts repeat), not without it (the only motion group, the
    counts repeat on whole rows), and not with a quantised pose (0.5 mm, 5e-4 rad) whose readings repeat on
    whole rows too. A logger's repeat of a whole row in the same recording still is stale: the pose, not
    quantised, moved over it."""
    q = 2 * np.pi / 4096
    t = np.arange(600) * 1e-3
    speed = 0.9 + 0.4 * np.sin(2 * np.pi * 3 * t)[:, None] * np.array([1.0, -0.5, 0.8, 0.3])  # [rad/s]
    phi = np.floor((np.cumsum(speed * 1e-3, axis=0) + 0.3) / q) * q
    assert set(np.unique(np.round(np.abs(np.diff(phi, axis=0)) / q))) == {0.0, 1.0}
    pose = np.column_stack([0.05 * t + 0.01 * np.sin(5 * t), 0.02 * np.sin(3 * t), 0.1 * t])
    tau = 0.05 * np.sin(40 * t)[:, None] * np.ones(4)
    geometry = dict(R=0.035, r=0.015, s_x=0.095, s_y=0.158)
    rec = Recording(t, tau=tau, phi=phi, pose=pose, geometry=geometry)
    assert stale_rows(rec).size == 0
    assert stale_rows(rec.replace(pose=None)).size == 0
    coarse = np.round(pose / 5e-4) * 5e-4
    whole = rec.replace(pose=coarse)
    repeated = np.all(phi[1:] == phi[:-1], axis=1) & np.all(coarse[1:] == coarse[:-1], axis=1)
    assert repeated.sum() >= 10  # whole rows repeated by the sensors' resolution
    assert stale_rows(whole).size == 0
    logged_phi, logged_pose = phi.copy(), pose.copy()
    logged_phi[300], logged_pose[300] = phi[299], pose[299]  # the logger repeated row 300 (1-based) as row 301
    np.testing.assert_array_equal(stale_rows(rec.replace(phi=logged_phi, pose=logged_pose)), [300])
