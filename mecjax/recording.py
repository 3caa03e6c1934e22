"""Recordings of wheel torques and motion: the data that identification consumes.

A :class:`Recording` holds the sample times ``t`` (N,) [s], exactly one
input kind, and motion groups that determine the motion.

Inputs (one kind per recording, :attr:`Recording.input_kind`):

- ``tau`` (N, 4) wheel torques [N m];
- ``current`` (N, 4) motor currents [A] (``tau = G k_t i``);
- ``duty`` (N, 4) duty cycles in [-1, 1] with ``voltage`` (N,) the supply
  voltage [V] (a DC motor driven by ``u V``).

Motion groups: wheel angles ``phi`` (N, 4) [rad] (encoders), wheel speeds
``phi_dot`` (N, 4) [rad/s], the platform pose ``pose`` (N, 3) = ``[x, y,
beta]`` [m, m, rad] (motion capture or odometry), the body-frame twist
``twist`` (N, 3) = ``[v_x, v_y, beta_dot]`` [m/s, m/s, rad/s] (odometry)
and the yaw rate ``yaw_rate`` (N,) [rad/s] (a gyro). At least one of
``phi, phi_dot, pose, twist`` is required: ``yaw_rate`` alone gives only
the heading rate.

The known geometry ``R, r, s_x, s_y`` [m] and ``g`` [m/s^2] travel with
it, the motor constants ``motor`` (``gear_ratio`` [-], ``k_t`` [N m/A],
``k_e`` [V s/rad], ``resistance`` [Ohm], each a number or ``None`` for
unknown, the gearbox ``efficiency`` in (0, 1] of a current input (``None``
or absent: 1), and ``zero_power``: ``"brake"``, ``"coast"`` or ``None``), plus
free metadata. A robot whose wheels are known only by their rolling
radius ``rho`` may give ``rolling_radius`` instead of ``R`` and ``r``: it
is stored as ``R = rho, r = 0``, since the kinematics and both models use
only ``rho = R + r`` (:mod:`mecjax.kinematics`; ``R`` alone only draws
the wheel in :mod:`mecjax.plotting`).

On disk a recording is a data file, ``NAME.npz`` (arrays named as the
fields: ``t, tau, current, duty, voltage, phi, phi_dot, pose, twist,
yaw_rate``) or ``NAME.csv`` (a header row, then one row per sample,
columns ``t``, ``tau1..tau4``, ``current1..current4``, ``duty1..duty4``,
``voltage``, ``phi1..phi4``, ``phi_dot1..phi_dot4``, ``x, y, beta``,
``v_x, v_y, beta_dot``, ``yaw_rate``; an absent field is absent columns),
and a JSON sidecar ``NAME.json`` beside it with the keys ``R, r, s_x, s_y,
g`` (or ``rolling_radius`` for ``R`` and ``r``) and optionally ``"motor"``
and ``"meta"``.

Sample times need not be uniform (real logs jitter), only strictly
increasing. :func:`stale_rows` finds the rows a logger repeated (motion
unchanged while the inputs change); they are reported, not removed.

Validation is strict and never repairs data: rows are never dropped,
reordered or clipped. Errors are ``ValueError`` naming the file (for a
recording read by :func:`load`), the field, the row and, where it applies,
the column, numbered for humans: row ``k`` is the ``k``-th sample (counting
from 1: ``t[k - 1]`` of an array, line ``k + 1`` of a CSV file, whose line 1
is the header), column ``j`` the ``j``-th column of the field (``tau3`` is
column 3 of ``tau``, ``beta`` column 3 of ``pose``).

Wheel angles are checked for plausible units: consecutive samples of one
wheel may differ by at most ``pi`` (a larger jump means degrees logged as
radians, wrapped angles, or a speed the wheel cannot reach at that sample
rate). The heading ``beta`` is not checked this way, since motion-capture
systems often wrap it to ``(-pi, pi]``; :meth:`Recording.unwrapped_pose`
unwraps it.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "Recording",
    "load",
    "save",
    "validate_recording",
    "sidecar_path",
    "GEOMETRY_KEYS",
    "KINEMATIC_KEYS",
    "lateral_gain_of",
    "MOTION_GROUPS",
    "CSV_COLUMNS",
    "MAX_WHEEL_SPEED",
    "INPUT_KINDS",
    "ODOMETRY_GROUPS",
    "ALL_MOTION_GROUPS",
    "MOTOR_KEYS",
    "ZERO_POWER",
    "stale_rows",
    "reading_quantum",
    "describe_rows",
]

GEOMETRY_KEYS = ("R", "r", "s_x", "s_y", "g")
# Optional geometry of the rollers' kinematics: the lateral gain g_y [-] or the roller count it follows from
# (lateral_gain_of), and a measured gain's standard error; accepted in Recording.geometry and the sidecar
# beside GEOMETRY_KEYS.
KINEMATIC_KEYS = ("lateral_gain", "n_rollers", "lateral_gain_sd")
# The motion groups of wheel encoders and motion capture (what the estimators read today).
MOTION_GROUPS = ("phi", "phi_dot", "pose")
# Odometry and gyro groups: body-frame twist [v_x, v_y, beta_dot] and the yaw rate.
ODOMETRY_GROUPS = ("twist", "yaw_rate")
ALL_MOTION_GROUPS = MOTION_GROUPS + ODOMETRY_GROUPS
# Input kind -> the arrays it consists of; a recording has exactly one kind.
INPUT_KINDS = {"tau": ("tau",), "current": ("current",), "duty": ("duty", "voltage")}
INPUTS = ("tau", "current", "duty", "voltage")
ARRAYS = ("t",) + INPUTS + ALL_MOTION_GROUPS
# Width of each (N, k) array; absent: an (N,) array.
WIDTHS = {"tau": 4, "current": 4, "duty": 4, "phi": 4, "phi_dot": 4, "pose": 3, "twist": 3}
# Sidecar "motor": constant -> unit (numbers, or null for unknown), and zero_power's values.
MOTOR_KEYS = {"gear_ratio": "-", "k_t": "N m/A", "k_e": "V s/rad", "resistance": "Ohm", "efficiency": "-",
              "zero_power": None}
ZERO_POWER = ("brake", "coast", None)
# Plausibility limits (a larger value is taken for a unit error).
MAX_VOLTAGE = 1000.0  # [V]; 12000 would be millivolts
MAX_BODY_SPEED = 50.0  # [m/s]; 500 would be mm/s
MAX_YAW_RATE = 100.0  # [rad/s]; 360 would be deg/s
UNITS = {
    "t": "s",
    "tau": "N m",
    "current": "A",
    "duty": "-",
    "voltage": "V",
    "twist": "m/s, m/s, rad/s",
    "yaw_rate": "rad/s",
    "rolling_radius": "m",
    "phi": "rad",
    "phi_dot": "rad/s",
    "pose": "m, m, rad",
    "R": "m",
    "r": "m",
    "s_x": "m",
    "s_y": "m",
    "g": "m/s^2",
    "lateral_gain": "-",
    "n_rollers": "-",
    "lateral_gain_sd": "-",
}
# CSV column names of each array (in the order written).
CSV_COLUMNS = {
    "t": ("t",),
    "tau": ("tau1", "tau2", "tau3", "tau4"),
    "phi": ("phi1", "phi2", "phi3", "phi4"),
    "phi_dot": ("phi_dot1", "phi_dot2", "phi_dot3", "phi_dot4"),
    "pose": ("x", "y", "beta"),
    "current": ("current1", "current2", "current3", "current4"),
    "duty": ("duty1", "duty2", "duty3", "duty4"),
    "voltage": ("voltage",),
    "twist": ("v_x", "v_y", "beta_dot"),
    "yaw_rate": ("yaw_rate",),
}
# Wheel speeds above this [rad/s] (about 95 000 rpm) are taken for a unit error.
MAX_WHEEL_SPEED = 1.0e4
# Geometry above these [m] looks like millimetres.
_MAX_GEOMETRY = {"R": 1.0, "r": 1.0, "s_x": 10.0, "s_y": 10.0}
_MAX_G = 100.0  # [m/s^2]; 9810 would be mm/s^2


def _column_names(field: str) -> tuple[str, ...]:
    return CSV_COLUMNS[field]


def _as_array(name: str, value: Any) -> np.ndarray:
    """A read-only float64 copy of ``value``, which must hold real numbers
    (integers or floats: not text, booleans, complex numbers or objects,
    which a conversion would silently reinterpret or truncate)."""
    try:
        raw = np.asarray(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"Recording.{name} must be an array of numbers: {exc}") from None
    if raw.dtype.kind == "O":  # e.g. a list mixing ints and floats, or holding None
        try:
            raw = raw.astype(np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"Recording.{name} must be an array of numbers, got Python objects") from None
    if raw.dtype.kind not in "iuf":
        raise ValueError(
            f"Recording.{name} must hold real numbers (integers or floats), got an array of dtype {raw.dtype}"
        )
    arr = np.array(raw, dtype=np.float64)  # a copy: the recording owns its data
    arr.setflags(write=False)
    return arr


def _number(x) -> str:
    """A value for a message: a plain float (``0.2``, not ``np.float64(0.2)``), in full precision."""
    return repr(float(x))


@dataclasses.dataclass(frozen=True, eq=False)
class Recording:
    """Inputs and measured motion of one run of one robot.

    Attributes:
        t: (N,) sample times [s], strictly increasing (need not be uniform).
        tau: (N, 4) wheel torques [N m], wheels 1..4 = front-left,
            front-right, rear-left, rear-right, or ``None`` for a recording
            with another input kind.
        phi: (N, 4) wheel angles [rad] (encoders), or ``None``.
        phi_dot: (N, 4) wheel speeds [rad/s], or ``None``.
        pose: (N, 3) ``[x, y, beta]`` [m, m, rad] of the centre S in the
            world frame (motion capture), or ``None``.
        geometry: the known geometry, any of ``R, r, s_x, s_y`` [m] and
            ``g`` [m/s^2]; ``rolling_radius`` [m] is accepted for ``R`` and
            ``r`` and stored as ``R = rolling_radius, r = 0`` (the models use
            only ``rho = R + r``).
        meta: free metadata, e.g. ``"sample_rate_hz"``, ``"notes"``,
            ``"truth"`` (the true :class:`~mecjax.RobotParams` fields of a
            simulated recording), ``"model"``, ``"dt"``, ``"noise"``.

        source: where the recording came from, for messages (the file
            :func:`load` read; ``None`` for one built in memory). Errors
            of a recording with a source start with it.
        current: (N, 4) motor currents [A], or ``None``.
        duty: (N, 4) motor duty cycles in [-1, 1] (with ``voltage``), or ``None``.
        voltage: (N,) supply (battery) voltage [V] (with ``duty``), or ``None``.
        twist: (N, 3) ``[v_x, v_y, beta_dot]`` [m/s, m/s, rad/s], the
            platform velocity in the body frame (odometry), or ``None``.
        yaw_rate: (N,) heading rate [rad/s] (a gyro), or ``None``.
        motor: the motor constants, any of ``gear_ratio`` [-], ``k_t``
            [N m/A], ``k_e`` [V s/rad], ``resistance`` [Ohm] (a positive
            number, or ``None`` for unknown), ``efficiency`` (the gearbox
            efficiency in (0, 1] of a current input; ``None``: 1) and ``zero_power``
            (``"brake"``, ``"coast"`` or ``None``: what the driver does at
            zero duty).

    Arrays are stored as read-only float64 numpy copies. Construction
    validates everything (:func:`validate_recording`); exactly one input
    kind (:data:`INPUT_KINDS`) and at least one motion group that
    determines the motion are required.

    Examples:
        >>> import numpy as np
        >>> t = np.arange(5) * 1e-3
        >>> rec = Recording(t, np.zeros((5, 4)), phi=np.zeros((5, 4)),
        ...                 geometry=dict(R=0.035, r=0.015, s_x=0.095, s_y=0.158, g=9.81))
        >>> rec.n, round(rec.sample_rate)
        (5, 1000)
    """

    t: np.ndarray
    tau: np.ndarray | None = None
    phi: np.ndarray | None = None
    phi_dot: np.ndarray | None = None
    pose: np.ndarray | None = None
    geometry: dict = dataclasses.field(default_factory=dict)
    meta: dict = dataclasses.field(default_factory=dict)
    source: str | None = None
    current: np.ndarray | None = None
    duty: np.ndarray | None = None
    voltage: np.ndarray | None = None
    twist: np.ndarray | None = None
    yaw_rate: np.ndarray | None = None
    motor: dict = dataclasses.field(default_factory=dict)

    def __post_init__(self):
        if self.source is not None:
            object.__setattr__(self, "source", str(self.source))
        try:
            self._init()
        except ValueError as exc:
            if self.source is None:
                raise
            raise ValueError(f"{self.source}: {exc}") from None

    def _init(self):
        for name in ARRAYS:
            value = getattr(self, name)
            if value is not None:
                object.__setattr__(self, name, _as_array(name, value))
        if not isinstance(self.geometry, dict):
            raise ValueError(f"Recording.geometry must be a dict, got {type(self.geometry).__name__}")
        if not isinstance(self.meta, dict):
            raise ValueError(f"Recording.meta must be a dict, got {type(self.meta).__name__}")
        geometry = {}
        for key, value in _split_rolling_radius(self.geometry, "Recording.geometry").items():
            unit = UNITS.get(key, "m")
            if isinstance(value, (bool, str)):
                raise ValueError(f"Recording.geometry[{key!r}] must be a number [{unit}], got {value!r}")
            try:
                geometry[key] = float(value)
            except (TypeError, ValueError):
                raise ValueError(f"Recording.geometry[{key!r}] must be a number [{unit}], got {value!r}") from None
            except OverflowError:
                raise ValueError(f"Recording.geometry[{key!r}] = {value!r} {unit} is too large for a float") from None
        object.__setattr__(self, "geometry", geometry)
        object.__setattr__(self, "meta", dict(self.meta))
        object.__setattr__(self, "motor", _check_motor(self.motor, "Recording.motor"))
        validate_recording(self)

    # ------------------------------------------------------------------
    @property
    def n(self) -> int:
        """Number of samples ``N``."""
        return int(self.t.shape[0])

    @property
    def duration(self) -> float:
        """``t[-1] - t[0]`` [s]."""
        return float(self.t[-1] - self.t[0])

    @property
    def sample_rate(self) -> float:
        """Mean sample rate ``(N - 1) / (t[-1] - t[0])`` [Hz]."""
        return (self.n - 1) / self.duration

    @property
    def dt(self) -> float:
        """Mean sample interval ``1 / sample_rate`` [s]."""
        return self.duration / (self.n - 1)

    @property
    def groups(self) -> tuple[str, ...]:
        """The encoder and motion-capture groups present, in the order ``phi, phi_dot, pose``
        (:data:`MOTION_GROUPS`: what the estimators read today; :attr:`motion_groups`
        adds ``twist`` and ``yaw_rate``)."""
        return tuple(g for g in MOTION_GROUPS if getattr(self, g) is not None)

    @property
    def motion_groups(self) -> tuple[str, ...]:
        """All motion groups present, in the order ``phi, phi_dot, pose, twist, yaw_rate``."""
        return tuple(g for g in ALL_MOTION_GROUPS if getattr(self, g) is not None)

    @property
    def input_kind(self) -> str:
        """The input kind: ``"tau"`` (wheel torques), ``"current"`` (motor
        currents) or ``"duty"`` (duty cycles with the supply voltage)."""
        for kind, names in INPUT_KINDS.items():
            if getattr(self, names[0]) is not None:
                return kind
        raise AssertionError("a validated recording has an input")  # pragma: no cover

    @property
    def inputs(self) -> np.ndarray:
        """The input arrays side by side (N, 4), (N, 4) or (N, 5) (duty, then voltage)."""
        arrays = [getattr(self, name) for name in INPUT_KINDS[self.input_kind]]
        return np.column_stack(arrays)

    def require(self, what: str, inputs=("tau",), groups=MOTION_GROUPS) -> None:
        """Refuse (``ValueError``) a recording that ``what`` cannot use.

        For a consumer that supports only some input kinds or motion groups
        (today's estimators take ``tau`` with ``phi``, ``phi_dot``, ``pose``).

        Args:
            what: the consumer's name, for the message (e.g. ``"least squares"``).
            inputs: the input kinds it supports (keys of :data:`INPUT_KINDS`).
            groups: the motion groups it reads; the recording needs at least
                one of them (others present are ignored by it).

        Raises:
            ValueError: naming the recording's input kind or groups and what ``what`` supports.
        """
        prefix = f"{self.source}: " if self.source else ""
        if self.input_kind not in inputs:
            names = {"tau": "tau (wheel torques)", "current": "current (motor currents)",
                     "duty": "duty with voltage (duty cycles and supply voltage)"}
            raise ValueError(
                f"{prefix}{what}: supported input kind(s) {', '.join(names[k] for k in inputs)}; this recording's "
                f"input is {names[self.input_kind]}"
            )
        if not any(getattr(self, g) is not None for g in groups):
            raise ValueError(
                f"{prefix}{what}: motion group(s) read {', '.join(groups)}; this recording has only "
                f"{', '.join(self.motion_groups)}"
            )

    @property
    def torque_hold(self) -> str:
        """How the logged torques were applied between samples: ``"zoh"`` or ``"linear"``.

        From ``meta["hold"]`` (written by :func:`mecjax.simulation.simulate_recording`:
        ``None`` there means a torque function, whose samples are best read as
        ``"linear"``); a log without it is taken as zero-order hold, which is
        what a motor controller applies and what logs record.

        Only a torque recording has it: for a ``current`` or ``duty``
        recording this raises ``ValueError`` naming its input kind. The
        estimators take those inputs through their motor model instead
        (:mod:`identification.actuation`, output error's actuator in the loop),
        held as ``meta["hold"]`` says.
        """
        if self.tau is None:
            try:
                self.require("the torque hold (Recording.torque_hold)")
            except ValueError as exc:
                raise ValueError(f"{exc}; current and duty inputs reach the wheels through a motor model "
                                 "(mecjax.actuators), not a torque hold") from None
        hold = (self.meta or {}).get("hold", "zoh") if isinstance(self.meta, dict) else "zoh"
        return "linear" if hold is None else str(hold)

    def known_params(self) -> dict:
        """The known geometry (a copy): any of ``R, r, s_x, s_y`` [m], ``g`` [m/s^2]."""
        return dict(self.geometry)

    def is_uniform(self, rtol: float = 1e-6) -> bool:
        """Whether the sample intervals are all equal to within ``rtol``."""
        d = np.diff(self.t)
        return bool(np.all(np.abs(d - d.mean()) <= rtol * d.mean()))

    def unwrapped_pose(self) -> np.ndarray | None:
        """``pose`` with ``beta`` unwrapped (jumps of more than pi removed by
        multiples of 2 pi), or ``None`` without a pose."""
        if self.pose is None:
            return None
        pose = np.array(self.pose)
        pose[:, 2] = np.unwrap(pose[:, 2])
        return pose

    def replace(self, **changes) -> "Recording":
        """A copy with some fields changed (validated like the constructor)."""
        return dataclasses.replace(self, **changes)

    def slice(self, start: int | None = None, stop: int | None = None) -> "Recording":
        """The samples ``start:stop`` (a contiguous part, e.g. a held-out segment)."""
        s = slice(start, stop)
        arrays = {name: (None if getattr(self, name) is None else getattr(self, name)[s]) for name in ARRAYS}
        return Recording(**arrays, geometry=self.geometry, meta=self.meta, source=self.source, motor=self.motor)

    def arrays(self) -> dict:
        """Name -> array of the fields present (``t``, the inputs and the motion groups)."""
        return {name: getattr(self, name) for name in ARRAYS if getattr(self, name) is not None}

    def __repr__(self) -> str:
        groups = ", ".join(self.motion_groups)
        return (f"Recording(n={self.n}, duration={self.duration:g} s, input={self.input_kind}, groups=({groups}), "
                f"geometry={self.geometry})")


def _split_rolling_radius(geometry, where: str) -> dict:
    """``geometry`` with ``rolling_radius`` (if given) replaced by ``R = rolling_radius, r = 0``."""
    if not isinstance(geometry, dict) or "rolling_radius" not in geometry:
        return geometry
    clash = [k for k in ("R", "r") if k in geometry]
    if clash:
        raise ValueError(
            f"{where}: give either 'rolling_radius' or 'R' and 'r', not both (got rolling_radius and {clash})"
        )
    out = {k: v for k, v in geometry.items() if k != "rolling_radius"}
    out["R"], out["r"] = geometry["rolling_radius"], 0.0
    return out


def _check_motor(motor, where: str) -> dict:
    """A copy of ``motor`` with its constants as floats (or ``None``); ``ValueError`` names a bad key."""
    if not isinstance(motor, dict):
        raise ValueError(f"{where} must be an object of motor constants, got {type(motor).__name__}")
    out = {}
    for key, value in motor.items():
        if key not in MOTOR_KEYS:
            raise ValueError(f"{where} has an unknown key {key!r}; expected some of {tuple(MOTOR_KEYS)}")
        if key == "zero_power":
            if value not in ZERO_POWER:
                raise ValueError(f"{where}['zero_power'] must be 'brake', 'coast' or null (unknown), got {value!r}")
            out[key] = value
            continue
        if value is None:
            out[key] = None
            continue
        if key == "efficiency" and not (_finite_number(value) and 0 < value <= 1):
            raise ValueError(f"{where}['efficiency'] (gearbox efficiency of a current input) must be a number in "
                             f"(0, 1] or null (1), got {value!r}")
        if not _finite_number(value) or value <= 0:
            raise ValueError(
                f"{where}[{key!r}] must be a positive number [{MOTOR_KEYS[key]}] or null (unknown), got {value!r}"
            )
        out[key] = float(value)
    return out


# ----------------------------------------------------------------------
# Validation


def _rows(source: str | None):
    """``row(i)``: the human name of the 0-based sample index ``i`` ("row 12", and
    "row 12 (line 13)" for a CSV file, whose line 1 is the header)."""
    csv_file = source is not None and source.lower().endswith(".csv")

    def row(i: int) -> str:
        return f"row {i + 1} (line {i + 2})" if csv_file else f"row {i + 1}"

    return row


def _check_finite(name: str, arr: np.ndarray, row) -> None:
    bad = ~np.isfinite(arr)
    if bad.any():
        idx = np.argwhere(bad)[0]
        i = int(idx[0])
        if arr.ndim == 1:
            raise ValueError(f"Recording.{name}: {row(i)} is {_number(arr[i])} (values must be finite)")
        col = int(idx[1])
        raise ValueError(
            f"Recording.{name}: {row(i)}, column {col + 1} ({_column_names(name)[col]}) is "
            f"{_number(arr[i, col])} (values must be finite)"
        )


def _check_geometry(geometry: dict) -> None:
    for key, value in geometry.items():
        if key not in GEOMETRY_KEYS + KINEMATIC_KEYS:
            raise ValueError(f"Recording.geometry has an unknown key {key!r}; expected some of "
                             f"{GEOMETRY_KEYS + KINEMATIC_KEYS}")
        if not math.isfinite(value):
            raise ValueError(f"Recording.geometry[{key!r}] must be finite, got {value}")
        if key == "n_rollers":
            if value < 3 or not float(value).is_integer():
                raise ValueError(f"Recording.geometry['n_rollers'] (rollers per wheel) must be an integer >= 3, "
                                 f"got {value}")
            continue
        if key == "lateral_gain_sd":
            if value <= 0 or value > 0.5 or geometry.get("lateral_gain") is None:
                raise ValueError(f"Recording.geometry['lateral_gain_sd'] (the standard error of a measured lateral "
                                 f"gain, dimensionless) must lie in (0, 0.5] beside a 'lateral_gain', got {value}"
                                 + ("" if geometry.get("lateral_gain") is not None else " without 'lateral_gain'"))
            continue
        if key == "lateral_gain":
            if not 0.5 <= value <= 1.5:
                raise ValueError(f"Recording.geometry['lateral_gain'] (the rollers' lateral kinematic gain g_y, "
                                 f"dimensionless) must lie in [0.5, 1.5], got {value}")
            continue
        if key == "r":
            if value < 0:
                raise ValueError(f"Recording.geometry['r'] (roller radius) must be non-negative [m], got {value}")
        elif value <= 0:
            unit = "m/s^2" if key == "g" else "m"
            raise ValueError(f"Recording.geometry[{key!r}] must be positive [{unit}], got {value}")
        if key in _MAX_GEOMETRY and value > _MAX_GEOMETRY[key]:
            raise ValueError(
                f"Recording.geometry[{key!r}] = {value} m is implausibly large (more than "
                f"{_MAX_GEOMETRY[key]:g} m): millimetres given instead of metres?"
            )
        if key == "g" and value > _MAX_G:
            raise ValueError(
                f"Recording.geometry['g'] = {value} m/s^2 is implausibly large (more than {_MAX_G:g}): "
                "mm/s^2 given instead of m/s^2?"
            )


def lateral_gain_of(geometry) -> tuple[float, str]:
    """The rollers' lateral kinematic gain ``g_y`` [-] a recording's geometry implies, and where it came from.

    ``geometry["lateral_gain"]`` when given; else, with ``geometry["n_rollers"]``
    (rollers per wheel), the tilted-roller formula
    :func:`mecjax.kinematics.roller_tilt_gain`; else 1 (the paper's ideal
    wheel). ``meta["noise"]["n_rollers"]`` (the order of a simulated roller
    ripple) is not read: it says nothing of the kinematics the log was made with.

    Args:
        geometry: a recording's ``geometry`` mapping.

    Returns:
        ``(g_y, source)``: the gain and ``"geometry lateral_gain"``, ``"n_rollers = N"`` or
        ``"default (ideal wheel)"``.
    """
    geometry = geometry or {}
    if geometry.get("lateral_gain") is not None:
        return float(geometry["lateral_gain"]), "geometry lateral_gain"
    if geometry.get("n_rollers") is not None:
        from .kinematics import roller_tilt_gain

        n = int(geometry["n_rollers"])
        return float(roller_tilt_gain(n)), f"n_rollers = {n}"
    return 1.0, "default (ideal wheel)"


# meta keys that mecjax reads, and what they must hold (anything else in meta is free).
META_HOLDS = (None, "zoh", "linear")
# meta["noise"] entries read by the estimators: non-negative numbers (SensorNoise.to_dict()
# plus "torque_sd_total"; "phi_sd" for a real log without an encoder count).
_NOISE_NUMBERS = ("torque_sd", "torque_sd_rel", "speed_sd", "roller_ripple", "torque_sd_total", "phi_sd",
                  "yaw_rate_sd", "current_sd", "voltage_sd")
_NOISE_COUNTS = ("encoder_counts", "n_rollers")


def _is_number(x) -> bool:
    return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, (bool, np.bool_))


def _finite_number(x) -> bool:
    if not _is_number(x):
        return False
    try:
        return math.isfinite(x)
    except OverflowError:  # an int beyond float range
        return False


def _check_meta(meta: dict) -> None:
    """The ``meta`` entries that mecjax reads must hold what it expects:
    ``hold`` one of :data:`META_HOLDS`; ``truth`` an object of parameter name ->
    finite number; ``noise`` an object whose sensor entries are non-negative
    numbers (``pose_sd`` one or three of them, ``encoder_counts`` and
    ``n_rollers`` positive integers). Other keys are free."""
    if "hold" in meta and meta["hold"] not in META_HOLDS:
        raise ValueError(f"Recording.meta['hold'] must be 'zoh', 'linear' or null, got {meta['hold']!r}")
    truth = meta.get("truth")
    if truth is not None:
        if not isinstance(truth, dict):
            raise ValueError(
                f"Recording.meta['truth'] must be an object of parameter name -> value (SI), got {type(truth).__name__}"
            )
        for key, value in truth.items():
            if not _finite_number(value):
                raise ValueError(f"Recording.meta['truth'][{key!r}] must be a finite number (SI), got {value!r}")
    noise = meta.get("noise")
    if noise is not None:
        if not isinstance(noise, dict):
            raise ValueError(f"Recording.meta['noise'] must be an object of sensor noise levels, got {type(noise).__name__}")
        for key in _NOISE_NUMBERS:
            value = noise.get(key)
            if value is not None and not (_finite_number(value) and value >= 0):
                raise ValueError(f"Recording.meta['noise'][{key!r}] must be a finite non-negative number, got {value!r}")
        for key in _NOISE_COUNTS:
            value = noise.get(key)
            if value is not None and not (_finite_number(value) and value >= 1 and float(value).is_integer()):
                raise ValueError(f"Recording.meta['noise'][{key!r}] must be a positive integer, got {value!r}")
        sd = noise.get("pose_sd")
        if sd is not None:
            values = sd if isinstance(sd, (list, tuple)) else [sd]
            if len(values) not in (1, 3) or not all(_finite_number(v) and v >= 0 for v in values):
                raise ValueError(
                    "Recording.meta['noise']['pose_sd'] must be one non-negative number or three "
                    f"(x [m], y [m], beta [rad]), got {sd!r}"
                )


def validate_recording(rec: Recording) -> None:
    """Raise ``ValueError`` if ``rec`` is not a valid recording.

    Checks, in order: exactly one input kind (``tau``; ``current``; or
    ``duty`` with ``voltage``); shapes (``t`` (N,) with N >= 2, ``tau``,
    ``current``, ``duty``, ``phi``, ``phi_dot`` (N, 4), ``pose``, ``twist``
    (N, 3), ``voltage``, ``yaw_rate`` (N,)); at least one motion group that
    determines the motion (``yaw_rate`` alone does not);
    finite values; ``t`` strictly increasing (not necessarily uniform);
    ``|duty| <= 1``, ``0 < voltage <=`` :data:`MAX_VOLTAGE`, body speeds
    at most :data:`MAX_BODY_SPEED` and yaw rates at most :data:`MAX_YAW_RATE`;
    plausible units (wheel angles
    jump by at most pi between consecutive samples, ``|phi_dot| <=``
    :data:`MAX_WHEEL_SPEED`, and with both ``phi`` and ``phi_dot``, the
    rate of ``phi`` is about ``phi_dot``, not 57.3 times it); the geometry (known keys, positive, ``r``
    non-negative, not in millimetres); the ``meta`` entries mecjax reads
    (``hold``, ``truth``, ``noise``). Messages name the field, the row and
    the column, counted from 1 (see the module docstring).

    Args:
        rec: the recording.
    """
    row = _rows(rec.source)
    t = rec.t
    if t is None:
        raise ValueError("Recording.t is required: (N,) sample times [s]")
    if t.ndim != 1:
        raise ValueError(f"Recording.t must have shape (N,), got {t.shape}")
    n = t.shape[0]
    if n < 2:
        raise ValueError(f"Recording.t needs at least 2 samples, got {n}")
    _check_input_kind(rec)
    for name in ARRAYS[1:]:
        arr = getattr(rec, name)
        if arr is None:
            continue
        if name not in WIDTHS:
            if arr.shape != (n,):
                raise ValueError(f"Recording.{name} must have shape (N,) = ({n},), got {arr.shape}")
            continue
        expected = (n, WIDTHS[name])
        if arr.ndim != 2 or arr.shape[1] != WIDTHS[name]:
            raise ValueError(f"Recording.{name} must have shape (N, {WIDTHS[name]}) = {expected}, got {arr.shape}")
        if arr.shape[0] != n:
            raise ValueError(
                f"Recording.{name} has {arr.shape[0]} rows but t has {n}: expected shape {expected}, got {arr.shape}"
            )
    if not any(getattr(rec, g) is not None for g in ALL_MOTION_GROUPS[:-1]):
        got = "only yaw_rate, which gives the heading rate alone" if rec.yaw_rate is not None else "none"
        raise ValueError(
            "Recording needs at least one motion group: phi (wheel angles), phi_dot (wheel speeds), "
            f"pose (x, y, beta) or twist (v_x, v_y, beta_dot); got {got}"
        )
    for name in ARRAYS:
        arr = getattr(rec, name)
        if arr is not None:
            _check_finite(name, arr, row)
    with np.errstate(over="ignore"):  # finite times may differ by more than the float range: inf > 0
        dt = np.diff(t)
    bad = np.flatnonzero(dt <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        kind = "a duplicate of" if dt[i - 1] == 0 else "earlier than"
        raise ValueError(
            f"Recording.t must be strictly increasing: {row(i)} (t = {_number(t[i])} s) is {kind} "
            f"{row(i - 1)} (t = {_number(t[i - 1])} s)"
        )
    if rec.phi is not None:
        with np.errstate(over="ignore", invalid="ignore"):
            jumps = np.abs(np.diff(rec.phi, axis=0))
        big = np.argwhere(~(jumps <= math.pi))
        if big.size:
            i, col = (int(v) for v in big[0])
            with np.errstate(over="ignore", divide="ignore"):
                rate, speed = 1.0 / dt[i], jumps[i, col] / dt[i]
            raise ValueError(
                f"Recording.phi: wheel {col + 1} ({_column_names('phi')[col]}) jumps by {jumps[i, col]:.4g} rad "
                f"between {row(i)} and {row(i + 1)} (more than pi in {dt[i]:.4g} s): wheel angles must be "
                "continuous (unwrapped) and in radians, not degrees or counts, and sampled often enough that "
                f"a wheel turns less than half a revolution between samples (here {speed:.4g} "
                f"rad/s at {rate:.4g} Hz)"
            )
    if rec.phi_dot is not None:
        fast = np.argwhere(np.abs(rec.phi_dot) > MAX_WHEEL_SPEED)
        if fast.size:
            i, col = (int(v) for v in fast[0])
            raise ValueError(
                f"Recording.phi_dot: {row(i)}, column {col + 1} ({_column_names('phi_dot')[col]}) is "
                f"{rec.phi_dot[i, col]:.4g} rad/s, more than the plausible {MAX_WHEEL_SPEED:g} rad/s: "
                "wheel speeds must be in rad/s (not deg/s or counts/s)"
            )
    if rec.phi is not None and rec.phi_dot is not None:
        _check_rate_consistency(rec.t, rec.phi, rec.phi_dot)
    _check_ranges(rec, row)
    _check_geometry(rec.geometry)
    _check_meta(rec.meta)


def _check_input_kind(rec) -> None:
    present = [name for name in INPUTS if getattr(rec, name) is not None]
    if not present:
        raise ValueError(
            "Recording needs one input: tau (N, 4) wheel torques [N m], current (N, 4) motor currents [A], "
            "or duty (N, 4) duty cycles with voltage (N,) [V]; got none"
        )
    if ("duty" in present) != ("voltage" in present):
        have, lack = ("duty", "voltage") if "duty" in present else ("voltage", "duty")
        raise ValueError(f"Recording.{have} needs Recording.{lack}: a duty-cycle input is duty (N, 4) with voltage (N,) [V]")
    kinds = [k for k, names in INPUT_KINDS.items() if getattr(rec, names[0]) is not None]
    if len(kinds) > 1:
        raise ValueError(
            f"Recording has more than one input kind ({', '.join(kinds)}); give exactly one of tau, current, "
            "or duty with voltage"
        )


def _check_ranges(rec, row) -> None:
    """Duty cycles in [-1, 1], voltages positive and plausible, body speeds and yaw rates plausible."""
    def first(mask):
        idx = np.argwhere(mask)
        return tuple(int(v) for v in idx[0]) if idx.size else None

    if rec.duty is not None:
        hit = first(np.abs(rec.duty) > 1.0)
        if hit:
            i, col = hit
            raise ValueError(
                f"Recording.duty: {row(i)}, column {col + 1} (duty{col + 1}) is {_number(rec.duty[i, col])}: duty "
                "cycles must be fractions in [-1, 1] (not percent or PWM counts)"
            )
    if rec.voltage is not None:
        hit = first(~((rec.voltage > 0) & (rec.voltage <= MAX_VOLTAGE)))
        if hit:
            (i,) = hit
            raise ValueError(
                f"Recording.voltage: {row(i)} is {_number(rec.voltage[i])} V: the supply voltage must be positive "
                f"and at most {MAX_VOLTAGE:g} V (volts, not millivolts)"
            )
    if rec.twist is not None:
        hit = first(np.abs(rec.twist[:, :2]) > MAX_BODY_SPEED)
        if hit:
            i, col = hit
            raise ValueError(
                f"Recording.twist: {row(i)}, column {col + 1} ({CSV_COLUMNS['twist'][col]}) is "
                f"{rec.twist[i, col]:.4g} m/s, more than the plausible {MAX_BODY_SPEED:g} m/s (m/s, not mm/s)"
            )
    for name, arr in (("twist", None if rec.twist is None else rec.twist[:, 2]), ("yaw_rate", rec.yaw_rate)):
        if arr is None:
            continue
        hit = first(np.abs(arr) > MAX_YAW_RATE)
        if hit:
            (i,) = hit
            col = ", column 3 (beta_dot)" if name == "twist" else ""
            raise ValueError(
                f"Recording.{name}: {row(i)}{col} is {arr[i]:.4g} rad/s, more than the plausible "
                f"{MAX_YAW_RATE:g} rad/s (rad/s, not deg/s)"
            )


def _check_rate_consistency(t, phi, phi_dot) -> None:
    """``phi_dot`` must be the rate of ``phi``: where the two are clearly
    correlated, the least-squares factor in ``d phi/dt ~ k phi_dot`` must lie
    in ``(0.5, 2)`` (deg/s against rad, rpm, rev/s or a flipped sign give
    ``k`` = 1/57.3, 0.105, 6.28 or -1)."""
    if t.shape[0] < 3:
        return
    with np.errstate(all="ignore"):  # extreme (finite) values overflow: then nothing is concluded
        rate = np.gradient(phi, t, axis=0)
        x, y = phi_dot.ravel(), rate.ravel()
        xx, yy, xy = float(x @ x), float(y @ y), float(x @ y)
    if not (xx > 0 and yy > 0 and math.isfinite(xx * yy) and math.isfinite(xy)):
        return
    k = xy / xx
    corr = abs(xy) / math.sqrt(xx * yy)
    if corr > 0.9 and not 0.5 < k < 2.0:
        raise ValueError(
            f"Recording.phi_dot is not the rate of Recording.phi: d phi/dt = {k:.4g} x phi_dot "
            f"(correlation {corr:.3f}); both must be in radians (phi [rad], phi_dot [rad/s], same sign convention)"
        )


# ----------------------------------------------------------------------
# Stale rows

_POSITION_GROUPS = ("phi", "pose")
_VELOCITY_GROUPS = ("phi_dot", "twist", "yaw_rate")


def stale_rows(rec: Recording) -> np.ndarray:
    """The rows a logger repeated: motion unchanged while the robot was driven.

    Row ``k`` repeats the motion if every motion group present has exactly
    the values of row ``k - 1`` (bit for bit: a logger that repeats a row
    repeats all of it, and a sensor's fresh reading of a moving robot never
    does; a row where one group repeats while another changes, e.g. a pose
    that moves while the wheel encoders read the same count, holds fresh
    readings and is never stale). Within a run of such rows, starting after
    the last fresh row ``j``, row ``k`` is *stale* if the input that acted
    just before it (row ``k - 1``'s: an input sample acts until the next one)
    differs from the one that acted before row ``j`` (row ``j - 1``'s; row
    0's for ``j = 0``): the robot was driven differently, but nothing was
    measured. It is stale too if a position group (``phi`` or ``pose``) is
    present and the repeated velocity (``phi_dot``, ``twist`` or
    ``yaw_rate``) is not zero (a moving robot cannot hold its position). A
    robot at rest under constant inputs repeats its motion too; that is not
    stale. Nor is one held still by
    static friction while its inputs change, though this rule flags it: its
    motion carries no information then either, so treating it as missing
    loses nothing.

    Quantised sensors repeat their reading too while the motion over a
    sample is below their resolution: a 4096-count encoder at 1 kHz reads
    the same count on consecutive rows below 1.5 rad/s (on the project's
    MuJoCo roller logs, 16 of 17 rows where the wheels turn 1-5 rad in
    10 s). So each column of every motion group has its quantum ``q``
    (:func:`reading_quantum`: the step of a sensor whose readings move by
    whole multiples of one step; 0 for a column that is not quantised), and
    a run of repeated rows is the sensors' resolution, not a stale logger,
    if the motion expected over it is within one quantum per sample in
    every column: at the next fresh row no column has moved by more than
    ``q`` per sample interval since the last fresh one (a column that slow
    reads the same value twice; a logger's repeat of a fast wheel's row is
    followed by a jump of several counts, and a column that is not
    quantised, ``q = 0``, e.g. a motion-capture pose, may not have moved at
    all). Those rows are fresh, and so are the repeats that end a log all of
    whose moving columns are quantised (no later reading says a count was
    missed).

    Detection only: the recording is not changed (treating the rows as
    missing is the estimators' job).

    Args:
        rec: the recording.

    Returns:
        The stale rows' 0-based sample indices (K,) int, increasing
        (``describe_rows`` names them 1-based for people).
    """
    groups = rec.motion_groups
    raw = np.column_stack([getattr(rec, g).reshape(rec.n, -1) for g in groups])
    # the heading unwrapped for the motion a run spans (a wrap is no motion); repeats are bit for bit of the raw rows
    motion = np.column_stack([(rec.unwrapped_pose() if g == "pose" else getattr(rec, g)).reshape(rec.n, -1)
                              for g in groups]).astype(np.float64)
    inputs = rec.inputs
    same = np.all(raw[1:] == raw[:-1], axis=1)  # row k+1 repeats row k
    velocity = [getattr(rec, g).reshape(rec.n, -1) for g in _VELOCITY_GROUPS if getattr(rec, g) is not None]
    has_position = any(getattr(rec, g) is not None for g in _POSITION_GROUPS)
    moving = np.any(np.column_stack(velocity) != 0, axis=1) if (velocity and has_position) else np.zeros(rec.n, bool)
    q = np.array([reading_quantum(motion[:, c]) for c in range(motion.shape[1])]) if same.any() else None
    # a run that ends the log is the resolution only if every column that moves at all is quantised
    end_ok = q is not None and bool(np.all((q > 0) | np.all(motion == motion[:1], axis=0)))
    out = []
    before_fresh = 0  # the row whose input acted just before the last fresh row
    last_fresh = 0
    k = 1
    while k < rec.n:
        if not same[k - 1]:
            before_fresh, last_fresh = k - 1, k
            k += 1
            continue
        end = k  # the run of repeats of row last_fresh: rows k .. end - 1
        while end < rec.n and same[end - 1]:
            end += 1
        if (end == rec.n and end_ok) or (end < rec.n and np.all(
                np.abs(motion[end] - motion[last_fresh]) <= q * (end - last_fresh) * (1 + 1e-6))):
            k = end  # the sensors' resolution: no column faster than one quantum per sample over the run
            continue
        for j in range(k, end):
            if moving[j] or np.any(inputs[j - 1] != inputs[before_fresh]):
                out.append(j)
        k = end
    return np.asarray(out, dtype=int)


def reading_quantum(x) -> float:
    """The step ``q`` of a quantised reading (one column of a motion group), 0 when it is not quantised.

    A column ``x`` (N,) is quantised when every change between consecutive rows is a whole multiple (to
    1e-6 of a step) of its smallest non-zero change, which is then ``q``, and there is evidence of a sensor
    rather than of a smooth signal that happens to change evenly: the changes that do not follow a repeated
    reading take at least three different multiples (a sensor of a varying speed; the change after a
    repeat is left out, since a logger's repeat of a smooth signal at a constant speed is followed by a
    double step), or the column repeats its reading and at least one such repeat ends with a change of
    exactly one step (a sensor moving slower than one step per sample: a 4096-count encoder of a slow
    wheel reads 0, 0, 1, 0, 1 counts of change; a smooth signal at a constant speed whose row a logger
    repeated reads 1, 0, 2, 1: every repeat is followed by a multiple step).

    Args:
        x: the readings (N,) in their unit (e.g. rad).

    Returns:
        ``q`` in the unit of ``x`` (0.0: not quantised, or never changing).
    """
    d = np.abs(np.diff(np.asarray(x, dtype=np.float64)))
    nz = d[d > 0]
    if nz.size == 0:
        return 0.0
    step = nz.min()
    ratio = d / step
    whole = np.round(ratio)
    if not np.all(np.abs(ratio - whole) <= 1e-6 * np.maximum(ratio, 1.0)):
        return 0.0
    after_repeat = np.concatenate([[False], whole[:-1] == 0])  # a change that follows a repeated reading
    if np.unique(whole[(whole > 0) & ~after_repeat]).size >= 3:
        return float(step)
    return float(step) if np.any(whole[after_repeat] == 1) else 0.0


def angle_quantum(phi) -> np.ndarray | None:
    """The encoder count ``q`` (4,) [rad] of quantised wheel angles, or ``None`` when they are not quantised.

    ``phi`` (N, 4) is quantised when every wheel's column is (:func:`reading_quantum`: changes in whole
    multiples of its smallest one, with three different multiples or a repeat ended by one step).
    """
    phi = np.asarray(phi, dtype=np.float64)
    out = np.array([reading_quantum(phi[:, w]) for w in range(phi.shape[1])])
    return out if np.all(out > 0) else None


def describe_rows(rows, what: str = "stale rows", limit: int = 10) -> str:
    """``"3 stale rows: rows 5, 6, 19"``: 0-based indices named 1-based for a message.

    Args:
        rows: 0-based sample indices.
        what: the rows' kind.
        limit: at most this many are listed (then ``", ..."``).

    Returns:
        The message text (``"no stale rows"`` for none).
    """
    rows = [int(r) + 1 for r in rows]
    if not rows:
        return f"no {what}"
    listed = ", ".join(str(r) for r in rows[:limit]) + (", ..." if len(rows) > limit else "")
    return f"{len(rows)} {what}: row{'s' if len(rows) > 1 else ''} {listed}"


# ----------------------------------------------------------------------
# Files


def sidecar_path(path) -> Path:
    """The JSON sidecar ``NAME.json`` of the data file ``NAME.npz`` or ``NAME.csv``.

    Args:
        path: the data file's path (``str`` or :class:`~pathlib.Path`).

    Returns:
        ``path`` with its suffix replaced by ``.json`` (nothing is read or checked).
    """
    return Path(path).with_suffix(".json")


def _format(path) -> str:
    suffix = Path(path).suffix.lower()
    if suffix not in (".npz", ".csv"):
        raise ValueError(f"recording file must end in .npz or .csv, got {str(path)!r}")
    return suffix[1:]


def _text(path: Path, data: bytes, what: str) -> str:
    """``data`` (the bytes of ``path``) decoded as UTF-8, with or without a byte-order mark."""
    if data.startswith((b"\xff\xfe", b"\xfe\xff")):
        raise ValueError(f"{path}: the {what} is UTF-16 encoded; save it as UTF-8 (in a spreadsheet: 'CSV UTF-8')")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise ValueError(
            f"{path}: the {what} is not UTF-8 text (byte {data[exc.start]:#04x} on line {line}); save it as UTF-8"
        ) from None


def _no_duplicate_keys(pairs):
    out = {}
    for key, value in pairs:
        if key in out:
            raise ValueError(f"the key {key!r} appears twice")
        out[key] = value
    return out


SIDECAR_KEYS = GEOMETRY_KEYS + KINEMATIC_KEYS + ("rolling_radius",)


def _read_sidecar(path: Path) -> tuple[dict, dict, dict]:
    side = sidecar_path(path)
    if not side.exists():
        return {}, {}, {}
    if side.is_dir():
        raise IsADirectoryError(f"{side}: is a folder, not the JSON sidecar of {path.name}")
    text = _text(side, side.read_bytes(), "JSON sidecar")
    try:
        content = json.loads(text, object_pairs_hook=_no_duplicate_keys)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{side}: not valid JSON ({exc})") from None
    except ValueError as exc:  # a duplicate key
        raise ValueError(f"{side}: {exc}") from None
    except RecursionError:
        raise ValueError(f"{side}: the JSON is nested too deeply") from None
    if not isinstance(content, dict):
        raise ValueError(f"{side}: expected a JSON object with keys {GEOMETRY_KEYS} (and 'meta')")
    meta = content.pop("meta", {})
    if not isinstance(meta, dict):
        raise ValueError(f"{side}: 'meta' must be a JSON object, got {type(meta).__name__}")
    motor = content.pop("motor", {})
    unknown = sorted(set(content) - set(SIDECAR_KEYS))
    if unknown:
        raise ValueError(
            f"{side}: unknown key(s) {unknown}; expected {GEOMETRY_KEYS} (or 'rolling_radius' for R and r), "
            f"optionally {KINEMATIC_KEYS} (the rollers' lateral gain, or their count per wheel, and a measured gain's "
            "standard error), 'motor' and 'meta'"
        )
    for key, value in content.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"{side}: {key!r} must be a number [{UNITS[key]}], got {value!r}")
    try:
        content = _split_rolling_radius(content, "the sidecar")
        motor = _check_motor(motor, "'motor'")
    except ValueError as exc:
        raise ValueError(f"{side}: {exc}") from None
    return content, meta, motor


_NPZ_EXPECTED = "an .npz archive (a zip of named arrays t, tau, phi, phi_dot, pose, as numpy.savez writes)"


def _looks_like_text(head: bytes) -> bool:
    try:
        head.decode("utf-8")
    except UnicodeDecodeError as exc:
        if exc.start < len(head) - 3:  # not just a character cut off at the end
            return False
    return b"\x00" not in head


def _load_npz(path: Path) -> dict:
    with open(path, "rb") as fh:
        head = fh.read(512)
    if not head:
        raise ValueError(f"{path}: the file is empty, expected {_NPZ_EXPECTED}")
    if head.startswith(b"\x93NUMPY"):
        raise ValueError(f"{path}: is a single .npy array, not {_NPZ_EXPECTED}")
    if not head.startswith(b"PK"):
        what = "a text file" if _looks_like_text(head) else "not a zip archive"
        hint = "; a CSV recording must be named .csv" if what == "a text file" else ""
        raise ValueError(f"{path}: is {what}, not {_NPZ_EXPECTED}{hint}")
    try:
        with np.load(path, allow_pickle=False) as data:
            names = list(data.files)
            unknown = sorted(set(names) - set(ARRAYS))
            if unknown:
                raise ValueError(f"{path}: unknown array(s) {unknown}; expected some of {ARRAYS}")
            arrays = {}
            for name in names:
                try:
                    arrays[name] = data[name]
                except ValueError as exc:
                    if "allow_pickle" in str(exc):
                        raise ValueError(
                            f"{path}: the array {name!r} holds Python objects, which are not read (store numbers)"
                        ) from None
                    raise
    except ValueError as exc:
        if str(exc).startswith(str(path)):
            raise
        raise ValueError(f"{path}: cannot read as .npz ({exc})") from None
    except Exception as exc:  # a damaged archive: zipfile, zlib, numpy's header parser each raise their own
        raise ValueError(f"{path}: cannot read as .npz ({type(exc).__name__}: {exc})") from None
    if "t" not in arrays:
        raise ValueError(f"{path}: missing the required array 't'")
    if not any(name in arrays for name in INPUTS):
        raise ValueError(
            f"{path}: missing the required array 'tau' (wheel torques); or give the input as 'current', "
            "or as 'duty' with 'voltage'"
        )
    return arrays


def _load_csv(path: Path) -> dict:
    text = _text(path, path.read_bytes(), "CSV file")
    reader = csv.reader(io.StringIO(text, newline=""))
    try:
        return _read_csv_rows(path, reader)
    except csv.Error as exc:
        raise ValueError(f"{path}: line {reader.line_num}: not readable as CSV ({exc})") from None


def _read_csv_rows(path: Path, reader) -> dict:
    try:
        header = [h.strip() for h in next(reader)]
    except StopIteration:
        raise ValueError(f"{path}: empty file (expected a header row)") from None
    known = {c: (field, j) for field, cols in CSV_COLUMNS.items() for j, c in enumerate(cols)}
    if len(header) == 1:
        for sep, name in ((";", "semicolons"), ("\t", "tabs"), ("|", "bars"), (" ", "spaces")):
            if sep in header[0].strip() and header[0].split(sep)[0].strip() in known:
                raise ValueError(
                    f"{path}: the header is separated by {name}, not commas: a CSV recording must be "
                    "comma-separated (t,tau1,tau2,...)"
                )
    seen = set()
    for j, c in enumerate(header):
        if c not in known:
            what = f"an empty column name (column {j + 1})" if not c else f"unknown column {c!r}"
            raise ValueError(
                f"{path}: {what} in the header; expected t, tau1..tau4, "
                "phi1..phi4, phi_dot1..phi_dot4, x, y, beta (or current1..current4, duty1..duty4, voltage, "
                "v_x, v_y, beta_dot, yaw_rate)"
            )
        if c in seen:
            raise ValueError(f"{path}: column {c!r} appears twice in the header")
        seen.add(c)
    other_input = any(c in seen for f in ("current", "duty", "voltage") for c in CSV_COLUMNS[f])
    for field, cols in CSV_COLUMNS.items():
        present = [c for c in cols if c in seen]
        required = field == "t" or (field == "tau" and (present or not other_input))
        if required and len(present) < len(cols):
            missing = [c for c in cols if c not in seen]
            raise ValueError(f"{path}: missing required column(s) {missing}")
        if 0 < len(present) < len(cols):
            missing = [c for c in cols if c not in seen]
            raise ValueError(
                f"{path}: the {field} group is only partly present (has {present}, lacks {missing}); "
                "give all its columns or none"
            )
    rows = []
    blank = None  # first blank line: allowed only at the end of the file
    for row in reader:
        line = reader.line_num
        if not row or all(not cell.strip() for cell in row):
            blank = line if blank is None else blank
            continue
        if blank is not None:
            raise ValueError(f"{path}: line {blank} is empty, between data rows")
        where = f"line {line} (row {len(rows) + 1})"
        if len(row) != len(header):
            raise ValueError(f"{path}: {where} has {len(row)} values, expected {len(header)} (one per header column)")
        values = []
        for c, cell in zip(header, row):
            try:
                values.append(float(cell))
            except ValueError:
                raise ValueError(f"{path}: {where}, column {c}: cannot read {cell!r} as a number") from None
        rows.append(values)
    if not rows:
        raise ValueError(f"{path}: no data rows after the header")
    table = np.asarray(rows, dtype=np.float64)
    col = {c: i for i, c in enumerate(header)}
    arrays = {}
    for field, cols in CSV_COLUMNS.items():
        if cols[0] in col:
            idx = [col[c] for c in cols]
            arrays[field] = table[:, idx] if field in WIDTHS else table[:, idx[0]]
    return arrays


def load(path) -> Recording:
    """Read a recording from ``NAME.npz`` or ``NAME.csv`` and its sidecar ``NAME.json``.

    A missing sidecar gives an empty geometry (supply it elsewhere, e.g. by
    CLI flags). The result is validated like the constructor. Text files
    (CSV, sidecar) are read as UTF-8, with or without a byte-order mark.

    Args:
        path: the data file.

    Returns:
        The :class:`Recording`, with ``source`` the path.

    Raises:
        FileNotFoundError: no such data file.
        IsADirectoryError: the path (or its sidecar's) is a folder.
        ValueError: unreadable or invalid data (the message names the file
            once, then the field, row and column).
    """
    path = Path(path)
    fmt = _format(path)
    if not path.exists():
        raise FileNotFoundError(f"no such recording file: {str(path)!r}")
    if path.is_dir():
        raise IsADirectoryError(f"{path}: is a folder, not a recording file")
    geometry, meta, motor = _read_sidecar(path)
    arrays = _load_npz(path) if fmt == "npz" else _load_csv(path)
    return Recording(**arrays, geometry=geometry, meta=meta, source=str(path), motor=motor)


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (str, bool, int, float)) or x is None:
        return x
    if hasattr(x, "__array__") or isinstance(x, np.generic):
        arr = np.asarray(x)
        return arr.item() if arr.ndim == 0 else arr.tolist()
    if dataclasses.is_dataclass(x):
        return _jsonable(dataclasses.asdict(x))
    raise ValueError(f"recording meta value {x!r} of type {type(x).__name__} cannot be written to JSON")


def _write_atomic(target: Path, write) -> Path:
    """Write to a temporary file in the target's folder; returns the temp path."""
    fd, tmp = tempfile.mkstemp(prefix="." + target.name + ".", suffix=".tmp" + target.suffix, dir=target.parent)
    os.close(fd)
    tmp = Path(tmp)
    try:
        write(tmp)
        os.chmod(tmp, 0o644)  # mkstemp makes 0600; a data file is an ordinary file
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return tmp


def save(rec: Recording, path, overwrite: bool = False) -> None:
    """Write ``rec`` to ``NAME.npz`` or ``NAME.csv`` plus the sidecar ``NAME.json``.

    Nothing is written if either file exists (unless ``overwrite=True``) or
    if anything fails: both files are written to temporary names first and
    then moved into place.

    Args:
        rec: the recording.
        path: the data file, ending in ``.npz`` or ``.csv``.
        overwrite: replace existing files.

    Raises:
        FileExistsError: the data file or its sidecar exists and ``overwrite`` is false.
        ValueError: a bad suffix or a ``meta`` that JSON cannot hold.
    """
    if not isinstance(rec, Recording):
        raise ValueError(f"save needs a Recording, got {type(rec).__name__}")
    path = Path(path)
    fmt = _format(path)
    side = sidecar_path(path)
    for p in (path, side):
        if p.is_dir():
            raise IsADirectoryError(f"{str(p)!r} is a folder: a recording cannot be written there")
    if not overwrite:
        for p in (path, side):
            if p.exists():
                raise FileExistsError(f"{str(p)!r} exists; pass overwrite=True (CLI: --overwrite) to replace it")
    if not path.parent.exists():
        raise FileNotFoundError(f"folder {str(path.parent)!r} does not exist")
    content = dict(rec.geometry)
    if rec.motor:
        content["motor"] = dict(rec.motor)
    if rec.meta:
        content["meta"] = _jsonable(rec.meta)
    text = json.dumps(content, indent=2, allow_nan=True) + "\n"

    def write_data(tmp: Path):
        if fmt == "npz":
            with open(tmp, "wb") as fh:
                np.savez(fh, **rec.arrays())
        else:
            fields = [f for f in ARRAYS if getattr(rec, f) is not None]
            header = [c for f in fields for c in CSV_COLUMNS[f]]
            table = np.column_stack([getattr(rec, f) for f in fields])
            np.savetxt(tmp, table, delimiter=",", header=",".join(header), comments="", fmt="%.17g")

    tmp_data = _write_atomic(path, write_data)
    tmp_side = None
    try:
        tmp_side = _write_atomic(side, lambda p: p.write_text(text))
        os.replace(tmp_data, path)
        os.replace(tmp_side, side)
    except BaseException:
        for tmp in (tmp_data, tmp_side):
            if tmp is not None:
                tmp.unlink(missing_ok=True)
        raise
