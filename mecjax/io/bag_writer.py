"""Write a recording as a ROS 2 bag (sqlite3 or MCAP), the messages a robot would log.

For examples and tests of the importer (:mod:`mecjax.io.bag` reads what
this writes), and for handing a simulated log to ROS tools. Each field
goes to one topic (:data:`DEFAULT_TOPICS`), stamped with ``t0_ns + t``
in header and receive time alike:

* ``sensor_msgs/msg/JointState`` on ``/wheels/joint_states``: the
  per-wheel fields (``phi`` as ``position``, ``phi_dot`` as ``velocity``,
  the input ``tau``, ``current`` or ``duty`` as ``effort``);
* ``nav_msgs/msg/Odometry`` on ``/odom``: ``pose`` (yaw as a quaternion)
  and ``twist``;
* ``geometry_msgs/msg/PoseStamped`` on ``/mocap/pose``: ``pose``, when
  ``mocap=True``;
* ``sensor_msgs/msg/Imu`` on ``/imu``: ``yaw_rate``;
* ``sensor_msgs/msg/BatteryState`` on ``/battery``: ``voltage``.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .bag import BATTERY, IMU, JOINT_STATE, ODOMETRY, POSE_STAMPED

__all__ = ["write_bag", "DEFAULT_TOPICS", "DEFAULT_JOINTS"]

DEFAULT_TOPICS = {"wheels": "/wheels/joint_states", "odom": "/odom", "mocap": "/mocap/pose", "imu": "/imu",
                  "battery": "/battery"}
DEFAULT_JOINTS = ("wheel_front_left", "wheel_front_right", "wheel_rear_left", "wheel_rear_right")


def _default(ts, typename: str, **values):
    """A message of ``typename`` with every field zero/empty except ``values``."""
    from rosbags.typesys.store import Nodetype

    _, fields = ts.fielddefs[typename]
    cls = ts.types[typename]
    kwargs = {}
    for name, (kind, spec) in fields:
        if name in values:
            kwargs[name] = values[name]
        elif kind == Nodetype.NAME:
            kwargs[name] = _default(ts, spec)
        elif kind == Nodetype.BASE:
            base = spec[0]
            kwargs[name] = "" if base == "string" else (False if base == "bool" else 0)
            if base.startswith("float"):
                kwargs[name] = 0.0
        elif kind == Nodetype.ARRAY:
            (sub_kind, sub), length = spec
            kwargs[name] = np.zeros(length, dtype=np.float64 if sub[0] == "float64" else sub[0])
        else:  # a sequence
            (sub_kind, sub), _ = spec
            if sub_kind == Nodetype.BASE and sub[0] == "string":
                kwargs[name] = []
            elif sub_kind == Nodetype.BASE:
                kwargs[name] = np.zeros(0, dtype=sub[0])
            else:
                kwargs[name] = []
    return cls(**kwargs)


def write_bag(rec, path, *, storage: str = "mcap", t0_ns: int = 1_765_000_000_000_000_000,
              joints=DEFAULT_JOINTS, mocap: bool = False, topics=None, skip_wheels=(), compress: bool = False):
    """Write ``rec`` as a rosbag2 folder at ``path`` (which must not exist).

    Args:
        rec: the :class:`~mecjax.recording.Recording`.
        path: the bag folder to create.
        storage: ``"mcap"`` or ``"sqlite3"``.
        t0_ns: the stamp of ``t = 0`` [ns since the epoch].
        joints: the JointState names of wheels 1..4.
        mocap: write ``pose`` as PoseStamped on the mocap topic (else in the Odometry).
        topics: overrides of :data:`DEFAULT_TOPICS`.
        skip_wheels: JointState members (``"position"``, ``"velocity"``,
            ``"effort"``) to leave empty, as many drivers do.
        compress: zstd compression (MCAP: of its chunks; sqlite3: of each message).

    Returns:
        The bag's folder (``Path``).
    """
    from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    topics = {**DEFAULT_TOPICS, **(topics or {})}
    plugin = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}[storage]
    path = Path(path)
    stamps = [t0_ns + int(round(float(t) * 1e9)) for t in rec.t]
    inputs = rec.input_kind
    effort = getattr(rec, inputs)

    def header(ns):
        return _default(ts, "std_msgs/msg/Header", stamp=ts.types["builtin_interfaces/msg/Time"](
            sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000), frame_id="odom")

    def pose_msg(p):
        q = ts.types["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(p[2] / 2), w=math.cos(p[2] / 2))
        pos = ts.types["geometry_msgs/msg/Point"](x=float(p[0]), y=float(p[1]), z=0.0)
        return ts.types["geometry_msgs/msg/Pose"](position=pos, orientation=q)

    def vec(x=0.0, y=0.0, z=0.0):
        return ts.types["geometry_msgs/msg/Vector3"](x=float(x), y=float(y), z=float(z))

    writer = Writer(path, version=9, storage_plugin=plugin)
    if compress:
        mode = CompressionMode.STORAGE if storage == "mcap" else CompressionMode.MESSAGE
        writer.set_compression(mode, CompressionFormat.ZSTD)
    with writer:
        conn = {}
        per_wheel = any(getattr(rec, f) is not None for f in ("phi", "phi_dot")) or effort is not None
        if per_wheel:
            conn["wheels"] = writer.add_connection(topics["wheels"], JOINT_STATE, typestore=ts)
        odom = rec.twist is not None or (rec.pose is not None and not mocap)
        if odom:
            conn["odom"] = writer.add_connection(topics["odom"], ODOMETRY, typestore=ts)
        if rec.pose is not None and mocap:
            conn["mocap"] = writer.add_connection(topics["mocap"], POSE_STAMPED, typestore=ts)
        if rec.yaw_rate is not None:
            conn["imu"] = writer.add_connection(topics["imu"], IMU, typestore=ts)
        if rec.voltage is not None:
            conn["battery"] = writer.add_connection(topics["battery"], BATTERY, typestore=ts)
        empty = np.zeros(0)
        for k, ns in enumerate(stamps):
            msgs = []
            if per_wheel:
                member = {"position": rec.phi, "velocity": rec.phi_dot, "effort": effort}
                arrays = {m: (empty if a is None or m in skip_wheels else np.asarray(a[k], dtype=np.float64))
                          for m, a in member.items()}
                msgs.append(("wheels", JOINT_STATE, _default(ts, JOINT_STATE, header=header(ns), name=list(joints),
                                                             **arrays)))
            if odom:
                p = rec.pose[k] if (rec.pose is not None and not mocap) else np.zeros(3)
                tw = rec.twist[k] if rec.twist is not None else np.zeros(3)
                pose = _default(ts, "geometry_msgs/msg/PoseWithCovariance", pose=pose_msg(p))
                twist = _default(ts, "geometry_msgs/msg/TwistWithCovariance", twist=ts.types["geometry_msgs/msg/Twist"](
                    linear=vec(tw[0], tw[1]), angular=vec(z=tw[2])))
                msgs.append(("odom", ODOMETRY, _default(ts, ODOMETRY, header=header(ns), child_frame_id="base_link",
                                                        pose=pose, twist=twist)))
            if "mocap" in conn:
                msgs.append(("mocap", POSE_STAMPED, ts.types[POSE_STAMPED](header=header(ns), pose=pose_msg(rec.pose[k]))))
            if "imu" in conn:
                msgs.append(("imu", IMU, _default(ts, IMU, header=header(ns), angular_velocity=vec(z=rec.yaw_rate[k]))))
            if "battery" in conn:
                msgs.append(("battery", BATTERY, _default(ts, BATTERY, header=header(ns),
                                                          voltage=np.float32(rec.voltage[k]))))
            for key, typename, msg in msgs:
                writer.write(conn[key], ns, ts.serialize_cdr(msg, typename))
    return path
