"""``mecjax import``: ROS 2 bags (sqlite3 and MCAP) and CSV logs to recordings.

Each check compares against something independent of the importer: the
simulated recording a bag was written from, a hand-converted CSV in SI,
an analytic signal sampled at another rate, hashlib on the source's bytes.
"""

import hashlib
import json
import math

import jax
import numpy as np
import pytest

pytest.importorskip("rosbags", reason="the bag tests need the rosbags library (pip install 'mecjax[ros]')")

import mecjax
from mecjax import cli, excitation, kinematics, recording
from mecjax.cli import importer
from mecjax.io import import_log, mapping
from mecjax.io.bag_writer import DEFAULT_JOINTS, write_bag
from mecjax.simulation import simulate_excitation


JOINTS = list(DEFAULT_JOINTS)


@pytest.fixture(scope="module")
def sim():
    """2 s of the paper robot at 100 Hz, torques held (zero-order), all motion groups."""
    return simulate_excitation(mecjax.RobotParams.paper(), excitation.default_excitation(2.0), 0.01, torque_hold="zoh")


def run_cli(monkeypatch, capsys, *argv):
    """``mecjax import ...`` through :func:`mecjax.cli.main` (with ``importer`` in COMMANDS)."""
    if "importer" not in cli.COMMANDS:
        monkeypatch.setattr(cli, "COMMANDS", cli.COMMANDS + ("importer",))
    status = cli.main(["import", *map(str, argv)])
    out, err = capsys.readouterr()
    return status, out, err


def toml(d: dict) -> str:
    """A tiny TOML writer for the maps of these tests (tables of scalars and lists)."""
    def value(v):
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        return repr(v)

    lines = [f"{k} = {value(v)}" for k, v in d.items() if not isinstance(v, dict)]

    def tables(prefix, d):
        for k, v in d.items():
            if isinstance(v, dict):
                scalars = {a: b for a, b in v.items() if not isinstance(b, dict)}
                lines.append(f"\n[{prefix}{k}]")
                lines.extend(f"{a} = {value(b)}" for a, b in scalars.items())
                tables(f"{prefix}{k}.", v)

    tables("", d)
    return "\n".join(lines) + "\n"


def bag_map(rec, **extra):
    m = {
        "input": "tau",
        "wheels": {"joints": JOINTS},
        "fields": {
            "tau": {"topic": "/wheels/joint_states", "member": "effort"},
            "phi": {"topic": "/wheels/joint_states"},
            "phi_dot": {"topic": "/wheels/joint_states"},
            "pose": {"topic": "/mocap/pose"},
        },
        "geometry": dict(rec.geometry),
    }
    m.update(extra)
    return m


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_bag_round_trips_to_the_simulated_recording(tmp_path, monkeypatch, capsys, sim, storage):
    bag = write_bag(sim, tmp_path / "run", storage=storage, mocap=True)
    map_path = tmp_path / "robot.toml"
    map_path.write_text(toml(bag_map(sim)))
    out = tmp_path / "rec.npz"
    status, stdout, err = run_cli(monkeypatch, capsys, bag, "--map", map_path, "--out", out, "--quiet")
    assert status == 0, err
    assert f"from rosbag2 ({storage})" in stdout
    rec = recording.load(out)
    # Stamps are integer nanoseconds: t to 1 ns; JointState is float64: exact; the
    # heading goes through a quaternion: to rounding.
    np.testing.assert_allclose(rec.t, sim.t, rtol=0, atol=1e-9)
    for name in ("tau", "phi", "phi_dot"):
        np.testing.assert_array_equal(getattr(rec, name), getattr(sim, name), err_msg=name)
    np.testing.assert_allclose(rec.pose, sim.pose, rtol=0, atol=1e-12)
    assert rec.geometry == sim.geometry and rec.input_kind == "tau"
    assert rec.torque_hold == "zoh"
    # Provenance: the source's bytes hashed (independently here), the map as read.
    imp = rec.meta["import"]
    files = sorted(p for p in bag.iterdir() if p.is_file())
    digests = [hashlib.sha256(p.read_bytes()).hexdigest() for p in files]
    assert [f["sha256"] for f in imp["files"]] == digests
    combined = hashlib.sha256("".join(f"{p.name}\0{d}\n" for p, d in zip(files, digests)).encode()).hexdigest()
    assert imp["sha256"] == combined
    assert imp["map"]["fields"]["pose"] == {"topic": "/mocap/pose"}
    assert imp["format"] == f"rosbag2 ({storage})" and imp["stale_rows"] == []
    assert imp["time_base"].startswith("the tau samples' own times")
    assert imp["t0"] == 1_765_000_000_000_000_000 and imp["t0_unit"] == "ns"
    assert rec.meta["provenance"]["command_line"].startswith("mecjax import")


def odometry_recording(sim, n_jitter_seed=0):
    """A duty-cycle log of the simulated motion: odometry pose and twist, a gyro, jittered times."""
    params = mecjax.RobotParams.paper()
    twist = np.asarray(jax.vmap(lambda w: kinematics.forward(params, w))(sim.phi_dot))
    rng = np.random.default_rng(n_jitter_seed)
    t = sim.t + rng.uniform(-0.002, 0.002, sim.n) * (np.arange(sim.n) > 0)
    duty = np.clip(sim.tau / 0.5, -1, 1)
    return recording.Recording(t=t, duty=duty, voltage=12.0 - 0.2 * sim.t, pose=sim.pose, twist=twist,
                               yaw_rate=twist[:, 2].copy(), geometry=sim.geometry,
                               motor=dict(gear_ratio=19.2, k_t=None, k_e=None, resistance=None, zero_power="brake"))


def test_odometry_imu_battery_bag_with_jittered_times(tmp_path, sim):
    rec = odometry_recording(sim)
    assert not rec.is_uniform()
    bag = write_bag(rec, tmp_path / "odo", storage="mcap")
    m = mapping.parse({
        "input": "duty",
        "wheels": {"joints": JOINTS},
        "fields": {"duty": {"topic": "/wheels/joint_states"}, "voltage": {"topic": "/battery"},
                   "pose": {"topic": "/odom"}, "twist": {"topic": "/odom"}, "yaw_rate": {"topic": "/imu"}},
        "geometry": {"rolling_radius": 0.05, "s_x": 0.095, "s_y": 0.158},
        "motor": {"gear_ratio": 19.2, "zero_power": "brake"},
    })
    back, report = import_log(bag, m)
    np.testing.assert_allclose(back.t, rec.t - rec.t[0], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(back.duty, rec.duty)
    np.testing.assert_allclose(back.voltage, rec.voltage, rtol=1e-7)  # BatteryState.voltage is float32
    np.testing.assert_allclose(back.pose, rec.pose, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(back.twist, rec.twist)
    np.testing.assert_array_equal(back.yaw_rate, rec.yaw_rate)
    assert back.geometry["R"] == 0.05 and back.geometry["r"] == 0.0
    assert back.motor == {"gear_ratio": 19.2, "zero_power": "brake"}
    assert back.input_kind == "duty" and back.motion_groups == ("pose", "twist", "yaw_rate")
    assert report["topics"]["/odom"] == {"type": "nav_msgs/msg/Odometry", "messages": sim.n}


def test_topics_at_different_rates_share_the_input_time_base(tmp_path):
    """Motion at 1 kHz, inputs at about 40 Hz with jitter, starting before and ending after the motion:
    the motion is interpolated linearly onto the input times (error <= h^2/8 max|x''|, here 1.25e-7 m),
    input samples outside the motion's span are dropped, not extrapolated."""
    fast_t = np.arange(0.1, 2.0 + 1e-9, 1e-3)
    pose = np.column_stack([np.sin(fast_t), 0.5 * np.cos(fast_t), 0.3 * fast_t])
    motion = recording.Recording(t=fast_t, tau=np.zeros((fast_t.size, 4)), pose=pose)
    rng = np.random.default_rng(1)
    slow_t = np.cumsum(rng.uniform(0.8, 1.2, 90) * 0.025)  # 0.025 .. about 2.25 s
    tau = rng.normal(size=(slow_t.size, 4))
    inputs = recording.Recording(t=slow_t, tau=tau, phi=np.zeros((slow_t.size, 4)))
    write_bag(motion, tmp_path / "m", mocap=True)
    write_bag(inputs, tmp_path / "i")
    # One bag of both: copy the input topic in under its own name.
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag2 import Writer, StoragePlugin

    with Writer(tmp_path / "both", version=9, storage_plugin=StoragePlugin.MCAP) as w:
        for src in ("m", "i"):
            with AnyReader([tmp_path / src]) as r:
                for c in r.connections:
                    if src == "m" and c.topic != "/mocap/pose":
                        continue
                    conn = w.add_connection(c.topic, c.msgtype, msgdef=c.msgdef.data, rihs01=c.digest)
                    for _, ns, raw in r.messages(connections=[c]):
                        w.write(conn, ns, raw)
    m = mapping.parse({"input": "tau", "wheels": {"joints": JOINTS},
                       "fields": {"tau": {"topic": "/wheels/joint_states"}, "pose": {"topic": "/mocap/pose"}}})
    rec, report = import_log(tmp_path / "both", m)
    inside = (slow_t >= fast_t[0] - 1e-9) & (slow_t <= fast_t[-1] + 1e-9)
    assert report["dropped_samples"] == int((~inside).sum()) > 0
    t_abs = slow_t[inside]
    np.testing.assert_allclose(rec.t, t_abs - t_abs[0], rtol=0, atol=2e-9)
    np.testing.assert_array_equal(rec.tau, tau[inside])
    exact = np.column_stack([np.sin(t_abs), 0.5 * np.cos(t_abs), 0.3 * t_abs])
    np.testing.assert_allclose(rec.pose, exact, rtol=0, atol=2e-7)


def test_rate_time_base_holds_inputs_and_interpolates_motion(tmp_path):
    n = 200
    t = np.arange(n) * 0.01
    tau = np.repeat(np.arange(n, dtype=float)[:, None], 4, axis=1)
    pose = np.column_stack([2 * t, -t, 0.1 * t])
    rec = recording.Recording(t=t, tau=tau, pose=pose)
    write_bag(rec, tmp_path / "b", mocap=True)
    m = mapping.parse({"input": "tau", "wheels": {"joints": JOINTS}, "time": {"base": "rate", "rate": 40.0},
                       "fields": {"tau": {"topic": "/wheels/joint_states"}, "pose": {"topic": "/mocap/pose"}}})
    back, report = import_log(tmp_path / "b", m)
    grid = np.arange(back.n) / 40.0
    np.testing.assert_allclose(back.t, grid, atol=1e-12)
    assert back.t[-1] <= t[-1] + 1e-12 and back.n == 80
    np.testing.assert_allclose(back.pose, np.column_stack([2 * grid, -grid, 0.1 * grid]), atol=1e-12)
    np.testing.assert_array_equal(back.tau[:, 0], np.floor(grid / 0.01 + 1e-9))  # the latest sample at or before
    assert "uniform 40 Hz grid" in report["time_base"]


# ----------------------------------------------------------------------
# CSV logs in other units


def csv_write(path, columns: dict):
    names = list(columns)
    table = np.column_stack([columns[c] for c in names])
    np.savetxt(path, table, delimiter=",", header=",".join(names), comments="", fmt="%.17g")


def test_csv_in_inches_and_degrees_gives_the_si_recording(tmp_path, sim):
    rec = odometry_recording(sim)
    phi = sim.phi
    si = {"time": rec.t}
    si.update({f"d{k}": rec.duty[:, k] for k in range(4)})
    si["vbat"] = rec.voltage
    si.update({f"enc{k}": phi[:, k] for k in range(4)})
    si.update(x=rec.pose[:, 0], y=rec.pose[:, 1], heading=rec.pose[:, 2],
              vx=rec.twist[:, 0], vy=rec.twist[:, 1], wz=rec.twist[:, 2], gyro=rec.yaw_rate)
    csv_write(tmp_path / "si.csv", si)
    si_map = {"input": "duty", "time": {"column": "time"},
              "fields": {"duty": {"columns": ["d0", "d1", "d2", "d3"]}, "voltage": {"columns": ["vbat"]},
                         "phi": {"columns": ["enc0", "enc1", "enc2", "enc3"]},
                         "pose": {"columns": ["x", "y", "heading"]}, "twist": {"columns": ["vx", "vy", "wz"]},
                         "yaw_rate": {"columns": "gyro"}},
              "geometry": {"R": 0.035, "r": 0.015, "s_x": 0.095, "s_y": 0.158, "g": 9.81}}
    (tmp_path / "si.toml").write_text(toml(si_map))
    # The same log as a hobby robot writes it: ms, percent, mV, encoder ticks (537.7 per wheel
    # revolution) with wheels in another order and two of them mounted mirrored, inches and degrees.
    cpr = 537.7
    order = [2, 0, 3, 1]  # column j of the file holds wheel order[j] + 1
    signs = np.array([1, -1, 1, -1])  # per wheel 1..4: the file's sign times the paper's
    other = {"ms": rec.t * 1e3}
    for j, w in enumerate(order):
        other[f"duty_{j}"] = rec.duty[:, w] * signs[w] * 100
    other["mv"] = rec.voltage * 1e3
    for j, w in enumerate(order):
        other[f"ticks_{j}"] = phi[:, w] * signs[w] * cpr / (2 * math.pi)
    other.update(x_in=rec.pose[:, 0] / 0.0254, y_in=rec.pose[:, 1] / 0.0254, yaw_deg=np.rad2deg(rec.pose[:, 2]),
                 vx_ips=rec.twist[:, 0] / 0.0254, vy_ips=rec.twist[:, 1] / 0.0254, w_dps=np.rad2deg(rec.twist[:, 2]),
                 gyro_dps=np.rad2deg(rec.yaw_rate))
    csv_write(tmp_path / "in.csv", other)
    cols = lambda prefix: [f"{prefix}_{order.index(w)}" for w in range(4)]  # noqa: E731 - wheel k's column
    in_map = {"input": "duty", "time": {"column": "ms", "unit": "ms"},
              "wheels": {"signs": [int(s) for s in signs]},
              "fields": {"duty": {"columns": cols("duty"), "unit": "percent"}, "voltage": {"columns": ["mv"], "unit": "mV"},
                         "phi": {"columns": cols("ticks"), "unit": "ticks", "counts_per_rev": cpr},
                         "pose": {"columns": ["x_in", "y_in", "yaw_deg"], "unit": ["in", "in", "deg"]},
                         "twist": {"columns": ["vx_ips", "vy_ips", "w_dps"], "unit": ["in/s", "in/s", "deg/s"]},
                         "yaw_rate": {"columns": ["gyro_dps"], "unit": "deg/s"}},
              "geometry": {"R": 35.0, "r": 15.0, "s_x": 95.0, "s_y": 158.0, "g": 9.81, "unit": "mm"}}
    (tmp_path / "in.toml").write_text(toml(in_map))
    a, _ = import_log(tmp_path / "si.csv", tmp_path / "si.toml")
    b, _ = import_log(tmp_path / "in.csv", tmp_path / "in.toml")
    for name in ("t", "duty", "voltage", "phi", "pose", "twist", "yaw_rate"):
        np.testing.assert_allclose(getattr(b, name), getattr(a, name), rtol=1e-12, atol=1e-12, err_msg=name)
        np.testing.assert_allclose(getattr(a, name), getattr(rec, name) if name != "phi" else phi,
                                   rtol=0, atol=1e-15 if name != "t" else 1e-15, err_msg=name)
    for k in a.geometry:
        assert b.geometry[k] == pytest.approx(a.geometry[k], rel=1e-12)


def test_yaml_map_reads_like_toml(tmp_path, sim):
    yaml = pytest.importorskip("yaml")
    m = bag_map(sim, motor={"gear_ratio": 19.2, "k_t": None, "zero_power": None})
    (tmp_path / "m.yaml").write_text(yaml.safe_dump(m))
    (tmp_path / "m.toml").write_text(toml({k: v for k, v in m.items() if k != "motor"} | {"motor": {"gear_ratio": 19.2}}))
    a, b = mapping.load(tmp_path / "m.yaml"), mapping.load(tmp_path / "m.toml")
    assert a.fields == b.fields and a.geometry == b.geometry and a.joints == b.joints
    assert a.motor == {"gear_ratio": 19.2, "k_t": None, "zero_power": None} and b.motor == {"gear_ratio": 19.2}


def test_stale_rows_are_reported_and_kept(tmp_path, monkeypatch, capsys, sim):
    rec = odometry_recording(sim)
    pose, twist = np.array(rec.pose), np.array(rec.twist)
    for k in (40, 41, 120):  # the logger repeated the previous motion sample
        pose[k], twist[k] = pose[k - 1], twist[k - 1]
    cols = {"t": rec.t, **{f"u{k}": rec.duty[:, k] for k in range(4)}, "v": rec.voltage,
            "x": pose[:, 0], "y": pose[:, 1], "b": pose[:, 2], "vx": twist[:, 0], "vy": twist[:, 1], "w": twist[:, 2]}
    csv_write(tmp_path / "log.csv", cols)
    (tmp_path / "m.toml").write_text(toml({"input": "duty", "fields": {
        "duty": {"columns": ["u0", "u1", "u2", "u3"]}, "voltage": {"columns": ["v"]},
        "pose": {"columns": ["x", "y", "b"]}, "twist": {"columns": ["vx", "vy", "w"]}}}))
    status, out, err = run_cli(monkeypatch, capsys, tmp_path / "log.csv", "--map", tmp_path / "m.toml",
                               "--out", tmp_path / "rec.csv", "--quiet")
    assert status == 0, err
    assert "warning:" in err and "3 stale rows: rows 41, 42, 121" in err
    back = recording.load(tmp_path / "rec.csv")
    assert back.n == rec.n  # kept, not removed
    assert back.meta["import"]["stale_rows"] == [41, 42, 121]
    assert "irregular" in out
    # Resampled to a grid, the stale rows are still counted in the file, before resampling.
    text = (tmp_path / "m.toml").read_text()
    (tmp_path / "rate.toml").write_text(text.replace('input = "duty"', 'input = "duty"\n\n[time]\nbase = "rate"\nrate = 40.0'))
    grid, report = import_log(tmp_path / "log.csv", tmp_path / "rate.toml")
    assert grid.is_uniform() and report["stale_rows"] == [41, 42, 121]
    assert "before resampling" in report["stale_rows_of"]
    # read_recording: a recording file, or a log with its map.
    from mecjax.io import read_recording

    np.testing.assert_array_equal(read_recording(tmp_path / "rec.csv").pose, back.pose)
    np.testing.assert_array_equal(read_recording(tmp_path / "log.csv", tmp_path / "rate.toml").t, grid.t)


# ----------------------------------------------------------------------
# Bad maps and bad logs: one line naming the key, topic or column


def _bad_map_cases():
    def edit(fn):
        def change(m):
            m = json.loads(json.dumps(m))
            fn(m)
            return m
        return change

    return [
        ("top key", edit(lambda m: m.update(robot="x")), r"m\.toml: unknown key 'robot'"),
        ("input kind", edit(lambda m: m.update(input="pwm")), r"input: must be one of tau, current, duty, got 'pwm'"),
        ("field name", edit(lambda m: m["fields"].update(speed={"topic": "/x"})), r"fields: unknown field 'speed'"),
        ("field key", edit(lambda m: m["fields"]["phi"].update(unitt="deg")), r"fields\.phi: unknown key 'unitt'"),
        ("unit", edit(lambda m: m["fields"]["phi"].update(unit="degree")), r"fields\.phi\.unit: unknown unit 'degree'"),
        ("unit kind", edit(lambda m: m["fields"]["phi"].update(unit="mm")), r"fields\.phi\.unit: 'mm' is a unit of length"),
        ("ticks", edit(lambda m: m["fields"]["phi"].update(unit="ticks")), r"fields\.phi\.unit: unit 'ticks' needs counts_per_rev"),
        ("pose unit", edit(lambda m: m["fields"]["pose"].update(unit="in")), r"fields\.pose\.unit: pose mixes angle and length"),
        ("missing input", edit(lambda m: m["fields"].pop("tau")), r"fields\.tau: required by input = 'tau'"),
        ("two inputs", edit(lambda m: m["fields"].update(current={"topic": "/c"})), r"fields\.current: given, but input is 'tau'"),
        ("signs", edit(lambda m: m["wheels"].update(signs=[1, -1, 1])), r"wheels\.signs: must be a list of 4 signs"),
        ("joints", edit(lambda m: m["wheels"].update(joints=["a", "a", "b", "c"])), r"wheels\.joints: the 4 names must differ"),
        ("geometry", edit(lambda m: m["geometry"].update(mass=3.0)), r"geometry: unknown key 'mass'"),
        ("rate", edit(lambda m: m.update(time={"base": "rate"})), r"time\.rate: required with time\.base = 'rate'"),
        ("motor", edit(lambda m: m.update(motor={"k_t": -1.0})), r"motor\['k_t'\] must be a positive number"),
        ("topic and columns", edit(lambda m: m["fields"]["phi"].update(columns=["a", "b", "c", "d"])),
         r"fields\.phi: give exactly one of 'topic' .* or 'columns'"),
    ]


@pytest.mark.parametrize("case", _bad_map_cases(), ids=lambda c: c[0])
def test_bad_maps_give_one_line_naming_the_key(tmp_path, monkeypatch, capsys, sim, case):
    _, change, pattern = case
    bag = tmp_path / "run"
    if not bag.exists():
        write_bag(sim.slice(0, 5), bag, mocap=True)
    (tmp_path / "m.toml").write_text(toml(change(bag_map(sim))))
    status, out, err = run_cli(monkeypatch, capsys, bag, "--map", tmp_path / "m.toml", "--out", tmp_path / "r.npz")
    assert status == 1
    lines = err.strip().splitlines()
    assert lines[-1].startswith("mecjax import: error: ") and len(lines[-1].split("\n")) == 1
    import re

    assert re.search(pattern, lines[-1]), lines[-1]
    assert not (tmp_path / "r.npz").exists()


def test_bad_bags_name_the_topic(tmp_path, sim):
    short = sim.slice(0, 5)
    write_bag(short, tmp_path / "b", mocap=True, skip_wheels=("effort",))
    base = bag_map(short)

    def check(m, pattern, source=tmp_path / "b"):
        with pytest.raises(ValueError, match=pattern) as info:
            import_log(source, mapping.parse(m))
        assert "\n" not in str(info.value)

    m = json.loads(json.dumps(base))
    m["fields"]["pose"]["topic"] = "/vicon/pose"
    check(m, r"topic '/vicon/pose' \(fields\.pose\.topic\) is not in the bag; it has /mocap/pose "
             r"\(geometry_msgs/msg/PoseStamped\), /wheels/joint_states \(sensor_msgs/msg/JointState\)")
    m = json.loads(json.dumps(base))
    m["fields"]["pose"]["topic"] = "/wheels/joint_states"
    check(m, r"topic '/wheels/joint_states' is sensor_msgs/msg/JointState; fields\.pose reads geometry_msgs")
    check(base, r"topic '/wheels/joint_states', message 1: JointState\.effort is empty")
    m = json.loads(json.dumps(base))
    m["fields"].pop("tau")
    m["input"] = "current"
    m["fields"]["current"] = {"topic": "/wheels/joint_states", "member": "velocity"}
    m["wheels"]["joints"] = ["fl", *JOINTS[1:]]
    check(m, r"topic '/wheels/joint_states', message 1: no joint 'fl' \(wheels\.joints\)")
    m = json.loads(json.dumps(base))
    m["time"] = {"column": "t"}
    check(m, r"time\.column: only for CSV logs")
    (tmp_path / "junk.mcap").write_bytes(b"not an mcap file at all")
    check(base, r"junk\.mcap: cannot read as a ROS 2 bag", source=tmp_path / "junk.mcap")


def test_bad_csv_logs_name_the_column(tmp_path):
    csv_write(tmp_path / "log.csv", {"t": np.arange(5.0), "a": np.zeros(5), "x": np.zeros(5)})
    m = {"input": "tau", "fields": {"tau": {"columns": ["a", "a", "a", "b"]}, "pose": {"columns": ["x", "x", "x"]}}}
    with pytest.raises(ValueError, match=r"log\.csv: no column 'b' in the header; it has t, a, x"):
        import_log(tmp_path / "log.csv", mapping.parse(m))
    (tmp_path / "log.csv").write_text("t,a,x\n0,1,2\n1,oops,2\n")
    m["fields"]["tau"]["columns"] = ["a"] * 4
    with pytest.raises(ValueError, match=r"log\.csv: line 3, column 'a': cannot read 'oops' as a number"):
        import_log(tmp_path / "log.csv", mapping.parse(m))
    (tmp_path / "log.csv").write_text("t,a,x\n0,1,2\n0,1,2\n")
    with pytest.raises(ValueError, match=r"column 't' must be strictly increasing: row 2 \(line 3\)"):
        import_log(tmp_path / "log.csv", mapping.parse(m))
    m["time"] = {"stamp": "receive"}
    with pytest.raises(ValueError, match=r"time\.stamp: only for ROS 2 bags; .*log\.csv is a CSV file"):
        import_log(tmp_path / "log.csv", mapping.parse(m))
    m["fields"]["tau"] = {"topic": "/x"}
    m["wheels"] = {"joints": JOINTS}
    with pytest.raises(ValueError, match=r"fields: tau has a topic but pose has columns"):
        mapping.parse(m)


def test_the_parser_registers_import():
    import argparse

    parser = argparse.ArgumentParser(prog="mecjax")
    sub = parser.add_subparsers(dest="command")
    importer.add_parser(sub)
    args = parser.parse_args(["import", "bag/", "--map", "m.toml", "--out", "r.npz"])
    assert args.func is importer.run and args.source == "bag/" and not args.overwrite


def test_a_topic_without_messages_is_named(tmp_path, sim):
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    with Writer(tmp_path / "b", version=9, storage_plugin=StoragePlugin.SQLITE3) as w:
        w.add_connection("/wheels/joint_states", "sensor_msgs/msg/JointState", typestore=ts)
        w.add_connection("/mocap/pose", "geometry_msgs/msg/PoseStamped", typestore=ts)
    with pytest.raises(ValueError, match=r"topic '/wheels/joint_states' has no messages"):
        import_log(tmp_path / "b", mapping.parse(bag_map(sim)))


@pytest.mark.parametrize(
    "unit, dimension, cpr, si",
    [
        ("in", "length", None, 0.0254),
        ("mm", "length", None, 1e-3),
        ("deg", "angle", None, math.pi / 180),
        ("ticks", "angle", 537.7, 2 * math.pi / 537.7),
        ("rpm", "angular rate", None, 2 * math.pi / 60),
        ("ticks/s", "angular rate", 2048, 2 * math.pi / 2048),
        ("deg/ms", "angular rate", None, math.pi / 180 * 1000),
        ("in/s", "speed", None, 0.0254),
        ("us", "time", None, 1e-6),
        ("ns", "time", None, 1e-9),
        ("percent", "duty", None, 0.01),
        ("mV", "voltage", None, 1e-3),
        ("N mm", "torque", None, 1e-3),
    ],
)
def test_unit_factors_by_hand(unit, dimension, cpr, si):
    from mecjax.io import units

    assert units.factor(unit, dimension, counts_per_rev=cpr) == pytest.approx(si, rel=1e-15)


def test_list_shows_topics_types_and_joint_names(tmp_path, monkeypatch, capsys, sim):
    write_bag(sim.slice(0, 7), tmp_path / "b", storage="sqlite3", mocap=True)
    status, out, err = run_cli(monkeypatch, capsys, tmp_path / "b", "--list")
    assert status == 0, err
    assert out.splitlines() == [
        "/mocap/pose  geometry_msgs/msg/PoseStamped  7 messages",
        "/wheels/joint_states  sensor_msgs/msg/JointState  7 messages  joints " + ", ".join(JOINTS),
    ]
    status, out, err = run_cli(monkeypatch, capsys, tmp_path / "b", "--out", tmp_path / "r.npz")
    assert status == 2 and "--map required (or --list" in err
