"""Mapping files: which topics or columns of a log feed which recording fields.

A mapping is a TOML or YAML file (``.toml``; ``.yaml``/``.yml``, read with
PyYAML) of this shape (TOML shown; every key is explained in
``docs/your-robot.md``)::

    input = "duty"                      # tau | current | duty (duty needs fields.voltage)

    [time]
    base = "input"                      # input: the input's own sample times; rate: a uniform grid
    # rate = 50.0                       # [Hz], with base = "rate"
    stamp = "header"                    # bags: header.stamp, or "receive" (the bag's log time)
    column = "t"                        # CSV: the time column ...
    unit = "s"                          # ... and its unit (s, ms, us, ns)

    [wheels]                            # wheel k = 1..4: front-left, front-right, rear-left, rear-right
    joints = ["fl", "fr", "rl", "rr"]   # bags: JointState names of wheels 1..4
    signs = [1, -1, 1, -1]              # multiplies every per-wheel field (+1: the paper's convention)

    [fields.duty]
    topic = "/wheels/joint_states"      # bags: the topic; CSV: columns = ["d1", "d2", "d3", "d4"]
    member = "effort"                   # JointState: position | velocity | effort
    unit = "percent"

    [fields.voltage]
    topic = "/battery"                  # sensor_msgs/BatteryState, std_msgs/Float32 or Float64

    [fields.pose]
    topic = "/odom"                     # nav_msgs/Odometry or geometry_msgs/PoseStamped
    [fields.twist]
    topic = "/odom"                     # nav_msgs/Odometry (twist in the body frame, child_frame_id)
    [fields.yaw_rate]
    topic = "/imu"                      # sensor_msgs/Imu (angular_velocity.z) or nav_msgs/Odometry

    [geometry]
    rolling_radius = 24.0               # or R and r; plus s_x, s_y, g
    s_x = 115.0
    s_y = 135.0
    unit = "mm"                         # the unit of the lengths above (default m)

    [motor]
    gear_ratio = 19.2
    k_t = 0.0213                        # [N m/A]; leave a constant out (or null in YAML) for unknown
    zero_power = "brake"                # brake | coast

    [meta]                              # free metadata, copied into the recording's meta
    robot = "competition chassis"

:func:`parse` checks a mapping and returns a :class:`Mapping`; every error
is one line naming the file and the key (``map.toml: fields.phi.unit:
unknown unit 'degree' ...``).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

from .. import recording
from . import units
from .table import utf8_text

__all__ = ["Mapping", "FieldMap", "load", "parse", "FIELDS", "PER_WHEEL"]

# The recording fields a map may feed (their columns: mecjax.recording.CSV_COLUMNS).
FIELDS = ("tau", "current", "duty", "voltage", "phi", "phi_dot", "pose", "twist", "yaw_rate")
PER_WHEEL = ("tau", "current", "duty", "phi", "phi_dot")
_TOP_KEYS = ("input", "time", "wheels", "fields", "geometry", "motor", "meta")
_TIME_KEYS = ("base", "rate", "stamp", "column", "unit")
_WHEEL_KEYS = ("joints", "signs")
_FIELD_KEYS = ("topic", "member", "columns", "unit", "counts_per_rev", "signs", "unwrap")
_GEOMETRY_KEYS = recording.GEOMETRY_KEYS + recording.KINEMATIC_KEYS + ("rolling_radius", "unit")
_JOINT_MEMBERS = ("position", "velocity", "effort")
_DEFAULT_MEMBER = {"phi": "position", "phi_dot": "velocity", "tau": "effort", "current": "effort", "duty": "effort"}


@dataclasses.dataclass(frozen=True)
class FieldMap:
    """Where one recording field comes from.

    Attributes:
        name: the recording field (one of :data:`FIELDS`).
        topic: the bag topic, or ``None`` (CSV).
        member: for a ``sensor_msgs/JointState`` topic, ``position``,
            ``velocity`` or ``effort``.
        columns: the CSV columns, one per column of the field, or ``None`` (bag).
        factors: per column, the factor to SI (unit conversion).
        signs: per column, +1 or -1 (per-wheel fields: the wheels' signs).
        unwrap: unwrap the wheel angles (joints that report an angle wrapped to
            (-pi, pi]) before use; a pose's heading is always unwrapped.
        units: per column, the unit as written in the map.
    """

    name: str
    topic: str | None
    member: str | None
    columns: tuple | None
    factors: tuple
    signs: tuple
    unwrap: bool
    units: tuple


@dataclasses.dataclass(frozen=True)
class Mapping:
    """A checked mapping file.

    Attributes:
        input_kind: ``"tau"``, ``"current"`` or ``"duty"``.
        fields: recording field -> :class:`FieldMap`.
        time_base: ``"input"`` or ``"rate"``.
        rate: the grid's rate [Hz] with ``time_base == "rate"``, else ``None``.
        stamp: bags: ``"header"`` or ``"receive"``.
        time_column: CSV: the time column's name.
        time_factor: CSV: the time column's factor to seconds.
        joints: bags: the JointState names of wheels 1..4, or ``None``.
        geometry: the geometry in SI (``R, r, s_x, s_y, g`` or ``rolling_radius``).
        motor: the motor constants (:data:`mecjax.recording.MOTOR_KEYS`).
        meta: free metadata.
        raw: the mapping as read (for provenance).
    """

    input_kind: str
    fields: dict
    time_base: str
    rate: float | None
    stamp: str
    time_column: str
    time_factor: float
    joints: tuple | None
    geometry: dict
    motor: dict
    meta: dict
    raw: dict

    @property
    def topics(self) -> tuple:
        """The bag topics the mapping reads, in field order."""
        out = []
        for f in self.fields.values():
            if f.topic is not None and f.topic not in out:
                out.append(f.topic)
        return tuple(out)


def _read(path: Path) -> dict:
    suffix = path.suffix.lower()
    if path.exists() and not path.is_file():
        raise ValueError(f"{path}: is not a file")
    text = utf8_text(path, "mapping file")
    if suffix == ".toml":
        try:
            import tomllib
        except ModuleNotFoundError:  # Python 3.10
            try:
                import tomli as tomllib
            except ModuleNotFoundError:
                raise ValueError(f"{path}: reading TOML on Python 3.10 needs `pip install tomli`") from None
        try:
            return tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ValueError(f"{path}: not valid TOML ({exc})") from None
    if suffix in (".yaml", ".yml"):
        try:
            import yaml
        except ModuleNotFoundError:
            raise ValueError(f"{path}: reading YAML needs PyYAML (`pip install mecjax[yaml]`); or write the map as TOML") from None
        try:
            content = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise ValueError(f"{path}: not valid YAML ({' '.join(str(exc).split())})") from None
        return {} if content is None else content
    raise ValueError(f"{path}: a mapping file must end in .toml, .yaml or .yml")


def load(path) -> Mapping:
    """Read and check a mapping file (TOML, or YAML with PyYAML).

    Args:
        path: the ``.toml``, ``.yaml`` or ``.yml`` file.

    Returns:
        The :class:`Mapping`.

    Raises:
        FileNotFoundError: no such file.
        ValueError: unreadable, or a bad key or value (one line naming the file and the key).
    """
    path = Path(path)
    content = _read(path)
    try:
        return parse(content)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None


def _table(content, key, allowed) -> dict:
    value = content.get(key, {}) if isinstance(content, dict) else None
    if value is None:
        value = {}
    if not isinstance(value, dict):
        raise ValueError(f"{key}: must be a table (an object of keys), got {type(value).__name__}")
    unknown = [k for k in value if k not in allowed]
    if unknown:
        raise ValueError(f"{key}: unknown key {unknown[0]!r}; expected some of {', '.join(allowed)}")
    return value


def _number(value, where, *, positive=True, allow_none=False):
    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{where}: must be a number, got {value!r}")
    if positive and value <= 0:
        raise ValueError(f"{where}: must be positive, got {value!r}")
    return float(value)


def _signs(value, where, width=4) -> tuple:
    if not isinstance(value, list) or len(value) != width or any(v not in (1, -1) or isinstance(v, bool) for v in value):
        raise ValueError(f"{where}: must be a list of {width} signs, each 1 or -1, got {value!r}")
    return tuple(float(v) for v in value)


def _field(name, spec, wheel_signs, where) -> FieldMap:
    if not isinstance(spec, dict):
        raise ValueError(f"{where}: must be a table with 'topic' (bags) or 'columns' (CSV), got {spec!r}")
    unknown = [k for k in spec if k not in _FIELD_KEYS]
    if unknown:
        raise ValueError(f"{where}: unknown key {unknown[0]!r}; expected some of {', '.join(_FIELD_KEYS)}")
    cols = recording.CSV_COLUMNS[name]
    width = len(cols)
    topic, columns = spec.get("topic"), spec.get("columns")
    if (topic is None) == (columns is None):
        raise ValueError(f"{where}: give exactly one of 'topic' (a bag topic) or 'columns' (CSV columns)")
    if topic is not None and (not isinstance(topic, str) or not topic):
        raise ValueError(f"{where}.topic: must be a topic name such as '/odom', got {topic!r}")
    if columns is not None:
        if isinstance(columns, str) and width == 1:
            columns = [columns]
        if not isinstance(columns, list) or len(columns) != width or not all(isinstance(c, str) and c for c in columns):
            order = " (wheels 1..4)" if name in PER_WHEEL else f" ({', '.join(cols)})"
            raise ValueError(f"{where}.columns: must be a list of {width} column names{order}, got {columns!r}")
        columns = tuple(columns)
    member = spec.get("member")
    if member is not None:
        if name not in PER_WHEEL:
            raise ValueError(f"{where}.member: only per-wheel fields read a JointState member")
        if member not in _JOINT_MEMBERS:
            raise ValueError(f"{where}.member: must be one of {', '.join(_JOINT_MEMBERS)}, got {member!r}")
    elif topic is not None and name in PER_WHEEL:
        member = _DEFAULT_MEMBER[name]
    unit = spec.get("unit")
    # Each column's dimension: pose and twist by column (x, y, beta; v_x, v_y, beta_dot), others by field.
    dims = [units.DIMENSIONS[c] for c in cols] if name in ("pose", "twist") else [units.DIMENSIONS[name]] * width
    if unit is None:
        unit_list = [units.SI[d] for d in dims]
    elif isinstance(unit, str):
        if len(set(dims)) > 1:
            raise ValueError(
                f"{where}.unit: {name} mixes {' and '.join(sorted(set(dims)))}; give a list of {width} units "
                f"({', '.join(cols)}), e.g. {[units.SI[d] for d in dims]}"
            )
        unit_list = [unit] * width
    elif isinstance(unit, list) and len(unit) == width:
        unit_list = unit
    else:
        raise ValueError(f"{where}.unit: must be a unit name or a list of {width}, got {unit!r}")
    cpr = spec.get("counts_per_rev")
    factors = tuple(
        units.factor(u, d, counts_per_rev=cpr, where=f"{where}.unit") for u, d in zip(unit_list, dims)
    )
    if cpr is not None and not any("ticks" in str(u) for u in unit_list):
        raise ValueError(f"{where}.counts_per_rev: given, but no unit of this field is 'ticks'")
    if "signs" in spec:
        if name not in PER_WHEEL:
            raise ValueError(f"{where}.signs: only per-wheel fields ({', '.join(PER_WHEEL)}) take signs")
        signs = _signs(spec["signs"], f"{where}.signs")
    else:
        signs = wheel_signs if name in PER_WHEEL else (1.0,) * width
    unwrap = spec.get("unwrap", False)
    if not isinstance(unwrap, bool):
        raise ValueError(f"{where}.unwrap: must be true or false, got {unwrap!r}")
    if unwrap and name != "phi":
        raise ValueError(f"{where}.unwrap: only phi takes it (wrapped joint angles); pose's heading is always unwrapped")
    return FieldMap(name=name, topic=topic, member=member, columns=columns, factors=factors, signs=signs,
                    unwrap=unwrap, units=tuple(unit_list))


def parse(content) -> Mapping:
    """Check a mapping given as a dict (a parsed TOML or YAML file).

    Args:
        content: the mapping (see the module docstring).

    Returns:
        The :class:`Mapping`.

    Raises:
        ValueError: a bad key or value, naming it (``fields.phi.unit: ...``).
    """
    if not isinstance(content, dict):
        raise ValueError(f"a mapping must be a table of keys {', '.join(_TOP_KEYS)}, got {type(content).__name__}")
    unknown = [k for k in content if k not in _TOP_KEYS]
    if unknown:
        raise ValueError(f"unknown key {unknown[0]!r}; expected some of {', '.join(_TOP_KEYS)}")
    kind = content.get("input")
    if kind not in recording.INPUT_KINDS:
        raise ValueError(f"input: must be one of {', '.join(recording.INPUT_KINDS)}, got {kind!r}")

    time = _table(content, "time", _TIME_KEYS)
    base = time.get("base", "input")
    if base not in ("input", "rate"):
        raise ValueError(f"time.base: must be 'input' (the input's sample times) or 'rate' (a uniform grid), got {base!r}")
    rate = None
    if base == "rate":
        if "rate" not in time:
            raise ValueError("time.rate: required with time.base = 'rate' (the grid's rate [Hz])")
        rate = _number(time["rate"], "time.rate")
    elif "rate" in time:
        raise ValueError("time.rate: given, but time.base is 'input'; set time.base = 'rate' to resample")
    stamp = time.get("stamp", "header")
    if stamp not in ("header", "receive"):
        raise ValueError(f"time.stamp: must be 'header' (header.stamp) or 'receive' (the bag's log time), got {stamp!r}")
    column = time.get("column", "t")
    if not isinstance(column, str) or not column:
        raise ValueError(f"time.column: must be a column name, got {column!r}")
    time_factor = units.factor(time.get("unit", "s"), "time", where="time.unit")

    wheels = _table(content, "wheels", _WHEEL_KEYS)
    joints = wheels.get("joints")
    if joints is not None:
        if not isinstance(joints, list) or len(joints) != 4 or not all(isinstance(j, str) and j for j in joints):
            raise ValueError(f"wheels.joints: must be a list of 4 joint names (wheels 1..4), got {joints!r}")
        if len(set(joints)) != 4:
            raise ValueError(f"wheels.joints: the 4 names must differ, got {joints!r}")
        joints = tuple(joints)
    wheel_signs = _signs(wheels["signs"], "wheels.signs") if "signs" in wheels else (1.0,) * 4

    fields_in = content.get("fields")
    if not isinstance(fields_in, dict) or not fields_in:
        raise ValueError("fields: required, a table of recording field -> its topic or columns")
    fields = {}
    for name, spec in fields_in.items():
        if name not in FIELDS:
            raise ValueError(f"fields: unknown field {name!r}; expected some of {', '.join(FIELDS)}")
        fields[name] = _field(name, spec, wheel_signs, f"fields.{name}")
    need = recording.INPUT_KINDS[kind]
    for name in need:
        if name not in fields:
            raise ValueError(f"fields.{name}: required by input = {kind!r}")
    for name in ("tau", "current", "duty", "voltage"):
        if name in fields and name not in need:
            raise ValueError(f"fields.{name}: given, but input is {kind!r} (a recording has one input kind)")
    if not any(g in fields for g in ("phi", "phi_dot", "pose", "twist")):
        raise ValueError("fields: no motion field; give some of phi, phi_dot, pose, twist (yaw_rate alone does not determine the motion)")
    bag = [f.name for f in fields.values() if f.topic is not None]
    csv = [f.name for f in fields.values() if f.columns is not None]
    if bag and csv:
        raise ValueError(f"fields: {bag[0]} has a topic but {csv[0]} has columns; a map is for a bag or a CSV, not both")
    if bag and joints is None and any(fields[n].topic is not None for n in fields if n in PER_WHEEL):
        raise ValueError("wheels.joints: required to read per-wheel fields from JointState topics")

    geometry_in = _table(content, "geometry", _GEOMETRY_KEYS)
    g_factor = units.factor(geometry_in.get("unit", "m"), "length", where="geometry.unit")
    geometry = {}
    for key, value in geometry_in.items():
        if key == "unit":
            continue
        v = _number(value, f"geometry.{key}", positive=key != "r")
        if key == "r" and v < 0:
            raise ValueError(f"geometry.r: must be non-negative, got {value!r}")
        geometry[key] = v if key in ("g", "lateral_gain", "n_rollers") else v * g_factor  # [m/s^2], [-], count
    if "rolling_radius" in geometry and ("R" in geometry or "r" in geometry):
        raise ValueError("geometry: give either rolling_radius or R and r, not both")

    motor_in = _table(content, "motor", tuple(recording.MOTOR_KEYS))
    motor = recording._check_motor(motor_in, "motor")  # its messages name motor['key']
    meta = content.get("meta", {})
    if not isinstance(meta, dict):
        raise ValueError(f"meta: must be a table, got {type(meta).__name__}")
    return Mapping(input_kind=kind, fields=fields, time_base=base, rate=rate, stamp=stamp, time_column=column,
                   time_factor=time_factor, joints=joints, geometry=geometry, motor=motor, meta=dict(meta),
                   raw=content)
