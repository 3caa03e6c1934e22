"""Read the topics a mapping names from a ROS 2 bag (sqlite3 or MCAP), with ``rosbags``.

No ROS install is needed: ``rosbags`` (``pip install mecjax[ros]``) reads
rosbag2 folders (``metadata.yaml`` with ``.db3`` or ``.mcap`` files) and
single ``.db3`` / ``.mcap`` files, using the message definitions the bag
carries (or the ROS 2 Humble ones for a bag without them).

Messages read, per recording field:

=============  ===========================================================
field          message type (what is read)
=============  ===========================================================
tau, current,  ``sensor_msgs/msg/JointState`` (``position``, ``velocity`` or
duty, phi,     ``effort``, by ``wheels.joints`` name); ``std_msgs/msg/
phi_dot        Float64MultiArray`` / ``Float32MultiArray`` (``data[0:4]``, wheels 1..4)
pose           ``nav_msgs/msg/Odometry`` (``pose.pose``), ``geometry_msgs/msg/
               PoseStamped`` (``pose``), ``PoseWithCovarianceStamped``:
               ``x, y`` and the yaw of the orientation quaternion
twist          ``nav_msgs/msg/Odometry`` (``twist.twist``: ``linear.x, linear.y,
               angular.z``, in the body frame ``child_frame_id``, REP 105)
yaw_rate       ``sensor_msgs/msg/Imu`` (``angular_velocity.z``), ``nav_msgs/msg/
               Odometry`` (``twist.twist.angular.z``)
voltage        ``sensor_msgs/msg/BatteryState`` (``voltage``), ``std_msgs/msg/
               Float64`` / ``Float32`` (``data``)
=============  ===========================================================

Times are ``header.stamp`` (``time.stamp = "header"``, the default) or the
bag's receive time (``"receive"``), in integer nanoseconds.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

__all__ = ["read", "READERS", "yaw_from_quaternion", "is_bag"]

JOINT_STATE = "sensor_msgs/msg/JointState"
ODOMETRY = "nav_msgs/msg/Odometry"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
POSE_COV = "geometry_msgs/msg/PoseWithCovarianceStamped"
IMU = "sensor_msgs/msg/Imu"
BATTERY = "sensor_msgs/msg/BatteryState"
F64, F32 = "std_msgs/msg/Float64", "std_msgs/msg/Float32"
F64_ARRAY, F32_ARRAY = "std_msgs/msg/Float64MultiArray", "std_msgs/msg/Float32MultiArray"



def _open(path: Path):
    """An opened ``rosbags`` reader of the bag at ``path`` (sqlite3 or MCAP, ROS 2 Humble message types).

    Raises:
        ValueError: rosbags is not installed, or the bag cannot be read (naming it).
        FileNotFoundError: nothing at ``path``.
    """
    try:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
    except ModuleNotFoundError:
        raise ValueError("reading ROS 2 bags needs the rosbags library: pip install 'mecjax[ros]'") from None
    if not path.exists():
        raise FileNotFoundError(f"no such bag: {str(path)!r}")
    try:
        reader = AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        reader.open()
    except Exception as exc:  # rosbags raises its own errors, OSError, sqlite3, yaml ...
        raise ValueError(f"{path}: cannot read as a ROS 2 bag ({type(exc).__name__}: {' '.join(str(exc).split())})") from None
    return reader

def yaw_from_quaternion(x, y, z, w) -> float:
    """The yaw (rotation about z) [rad] in (-pi, pi] of a unit quaternion ``(x, y, z, w)``."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _pose(p) -> list:
    q = p.orientation
    return [p.position.x, p.position.y, yaw_from_quaternion(q.x, q.y, q.z, q.w)]


def _wheels(field, msg, joints, where):
    arr = getattr(msg, field.member)
    if len(arr) == 0:
        raise ValueError(f"{where}: JointState.{field.member} is empty (this log has no {field.member} for {field.name})")
    names = list(msg.name)
    out = []
    for j in joints:
        try:
            k = names.index(j)
        except ValueError:
            raise ValueError(f"{where}: no joint {j!r} (wheels.joints); the message names {names}") from None
        if k >= len(arr):
            raise ValueError(f"{where}: JointState.{field.member} has {len(arr)} values for {len(names)} names")
        out.append(float(arr[k]))
    return out


def _array4(field, msg, joints, where):
    data = list(msg.data)
    if len(data) < 4:
        raise ValueError(f"{where}: {len(data)} values in data, expected 4 (wheels 1..4)")
    return [float(v) for v in data[:4]]


# (field, message type) -> reader(field map, message, joints, where) -> list of values.
READERS = {
    **{(f, JOINT_STATE): _wheels for f in ("tau", "current", "duty", "phi", "phi_dot")},
    **{(f, t): _array4 for f in ("tau", "current", "duty", "phi", "phi_dot") for t in (F64_ARRAY, F32_ARRAY)},
    ("pose", ODOMETRY): lambda f, m, j, w: _pose(m.pose.pose),
    ("pose", POSE_STAMPED): lambda f, m, j, w: _pose(m.pose),
    ("pose", POSE_COV): lambda f, m, j, w: _pose(m.pose.pose),
    ("twist", ODOMETRY): lambda f, m, j, w: [m.twist.twist.linear.x, m.twist.twist.linear.y, m.twist.twist.angular.z],
    ("yaw_rate", ODOMETRY): lambda f, m, j, w: [m.twist.twist.angular.z],
    ("yaw_rate", IMU): lambda f, m, j, w: [m.angular_velocity.z],
    ("voltage", BATTERY): lambda f, m, j, w: [m.voltage],
    ("voltage", F64): lambda f, m, j, w: [m.data],
    ("voltage", F32): lambda f, m, j, w: [m.data],
}
_HEADERLESS = (F64, F32, F64_ARRAY, F32_ARRAY)


def is_bag(path) -> bool:
    """Whether ``path`` looks like a ROS 2 bag: a folder with ``metadata.yaml``, or a ``.db3`` / ``.mcap`` file."""
    path = Path(path)
    if path.is_dir():
        return (path / "metadata.yaml").exists()
    return path.suffix.lower() in (".db3", ".mcap")


def read(path, mapping) -> tuple[dict, dict]:
    """The mapped fields' stamped samples from the bag at ``path``.

    Args:
        path: a rosbag2 folder, or a ``.db3`` / ``.mcap`` file.
        mapping: the :class:`~mecjax.io.mapping.Mapping`.

    Returns:
        ``(samples, info)``: ``samples`` maps each mapped field to
        ``(stamps, values)``, ``stamps`` (M,) int64 [ns] as in the bag,
        ``values`` (M, k) float64 as logged (no units, signs or order
        applied yet); ``info`` gives ``storage`` (``"sqlite3"``/``"mcap"``)
        and per topic its ``type`` and ``messages``.

    Raises:
        ValueError: an unreadable bag, a missing or empty topic, a topic of
            a type the field cannot read, a missing joint, an empty
            JointState member or unset header stamps (naming the topic).
    """
    path = Path(path)
    reader = _open(path)
    try:
        return _read_open(reader, path, mapping)
    finally:
        reader.close()


def _read_open(reader, path, mapping):
    conns = {}
    for c in reader.connections:
        conns.setdefault(c.topic, []).append(c)
    present = ", ".join(f"{t} ({cs[0].msgtype})" for t, cs in sorted(conns.items())) or "no topics"
    by_topic = {}
    for f in mapping.fields.values():
        if f.topic not in conns:
            raise ValueError(f"{path}: topic {f.topic!r} (fields.{f.name}.topic) is not in the bag; it has {present}")
        msgtype = conns[f.topic][0].msgtype
        if (f.name, msgtype) not in READERS:
            types = sorted(t for (n, t) in READERS if n == f.name)
            raise ValueError(
                f"{path}: topic {f.topic!r} is {msgtype}; fields.{f.name} reads {', '.join(types)}"
            )
        if msgtype in _HEADERLESS and mapping.stamp == "header":
            raise ValueError(
                f"{path}: topic {f.topic!r} is {msgtype}, which has no header stamp; set time.stamp = 'receive'"
            )
        by_topic.setdefault(f.topic, []).append(f)
    stamps = {name: [] for name in mapping.fields}
    values = {name: [] for name in mapping.fields}
    counts = dict.fromkeys(by_topic, 0)
    wanted = [c for t in by_topic for c in conns[t]]
    try:
        for conn, log_ns, raw in reader.messages(connections=wanted):
            k = counts[conn.topic]
            counts[conn.topic] = k + 1
            where = f"{path}: topic {conn.topic!r}, message {k + 1}"
            try:
                msg = reader.deserialize(raw, conn.msgtype)
            except Exception as exc:
                raise ValueError(f"{where}: cannot decode ({type(exc).__name__}: {exc})") from None
            if mapping.stamp == "header":
                st = msg.header.stamp
                ns = int(st.sec) * 1_000_000_000 + int(st.nanosec)
                if ns == 0:
                    raise ValueError(f"{where}: header.stamp is zero (unset); set time.stamp = 'receive'")
            else:
                ns = int(log_ns)
            for f in by_topic[conn.topic]:
                values[f.name].append(READERS[(f.name, conn.msgtype)](f, msg, mapping.joints, where))
                stamps[f.name].append(ns)
    except ValueError:
        raise
    except Exception as exc:
        raise ValueError(f"{path}: cannot read the bag's messages ({type(exc).__name__}: {exc})") from None
    for topic, n in counts.items():
        if n == 0:
            raise ValueError(f"{path}: topic {topic!r} has no messages")
    samples = {
        name: (np.asarray(stamps[name], dtype=np.int64), np.asarray(values[name], dtype=np.float64))
        for name in mapping.fields
    }
    storage = "mcap" if any(p.suffix == ".mcap" for p in _files(path)) else "sqlite3"
    info = {"storage": storage,
            "topics": {t: {"type": conns[t][0].msgtype, "messages": counts[t]} for t in by_topic}}
    return samples, info


def _files(path: Path) -> list:
    return sorted(p for p in path.iterdir() if p.is_file()) if path.is_dir() else [path]


def describe(path) -> list[dict]:
    """What a bag holds, to write its map: per topic its ``topic``, ``type``,
    ``messages`` and, for a ``sensor_msgs/msg/JointState`` topic, the joint
    ``names`` of its first message.

    Args:
        path: a rosbag2 folder, or a ``.db3`` / ``.mcap`` file.

    Returns:
        One dict per topic, in name order.

    Raises:
        ValueError: an unreadable bag (naming it).
    """
    path = Path(path)
    reader = _open(path)
    try:
        out = {}
        for c in reader.connections:
            entry = out.setdefault(c.topic, {"topic": c.topic, "type": c.msgtype, "messages": 0})
            entry["messages"] += c.msgcount
            if c.msgtype == JOINT_STATE and "names" not in entry:
                for conn, _, raw in reader.messages(connections=[c]):
                    entry["names"] = list(reader.deserialize(raw, conn.msgtype).name)
                    break
        return [out[t] for t in sorted(out)]
    finally:
        reader.close()
