"""Units of logged quantities and their factors to SI.

A unit is a name from the tables below, or a rate ``A/B`` of a length or
angle ``A`` per time ``B`` (``"in/s"``, ``"deg/s"``, ``"ticks/s"``,
``"mm/ms"``), or ``"rpm"`` (revolutions per minute). Encoder ticks need the
encoder's counts per wheel revolution (``counts_per_rev``, counted at the
wheel, gearbox included).

Each quantity of a recording has a dimension (:data:`DIMENSIONS`); a unit
of another dimension is refused by name.
"""

from __future__ import annotations

import math

__all__ = ["DIMENSIONS", "LENGTH", "ANGLE", "TIME", "OTHER", "factor", "dimension_of"]

LENGTH = {"m": 1.0, "cm": 1e-2, "mm": 1e-3, "in": 0.0254, "ft": 0.3048}
ANGLE = {"rad": 1.0, "deg": math.pi / 180.0, "rev": 2.0 * math.pi}  # "ticks": 2 pi / counts_per_rev
TIME = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9, "min": 60.0}
OTHER = {
    "torque": {"N m": 1.0, "N mm": 1e-3, "mN m": 1e-3},
    "current": {"A": 1.0, "mA": 1e-3},
    "voltage": {"V": 1.0, "mV": 1e-3},
    "duty": {"fraction": 1.0, "percent": 1e-2},
}
# The dimension of each recording column.
DIMENSIONS = {
    "t": "time",
    "tau": "torque",
    "current": "current",
    "duty": "duty",
    "voltage": "voltage",
    "phi": "angle",
    "phi_dot": "angular rate",
    "x": "length",
    "y": "length",
    "beta": "angle",
    "v_x": "speed",
    "v_y": "speed",
    "beta_dot": "angular rate",
    "yaw_rate": "angular rate",
}
SI = {"time": "s", "torque": "N m", "current": "A", "voltage": "V", "duty": "fraction", "angle": "rad",
      "length": "m", "angular rate": "rad/s", "speed": "m/s"}


def _angle(name: str, counts_per_rev, where: str) -> float | None:
    if name == "ticks":
        if counts_per_rev is None:
            raise ValueError(f"{where}: unit 'ticks' needs counts_per_rev (encoder counts per wheel revolution)")
        if isinstance(counts_per_rev, bool) or not isinstance(counts_per_rev, (int, float)) or not (
            math.isfinite(counts_per_rev) and counts_per_rev > 0
        ):
            raise ValueError(f"{where}: counts_per_rev must be a positive number, got {counts_per_rev!r}")
        return 2.0 * math.pi / float(counts_per_rev)
    return ANGLE.get(name)


def dimension_of(unit: str) -> str | None:
    """The dimension of ``unit`` (``"length"``, ``"angular rate"``, ...), or ``None`` if unknown."""
    if unit == "rpm":
        return "angular rate"
    if "/" in unit:
        num, _, den = unit.partition("/")
        if den.strip() in TIME:
            if num.strip() in LENGTH:
                return "speed"
            if num.strip() in ANGLE or num.strip() == "ticks":
                return "angular rate"
        return None
    if unit in TIME:
        return "time"
    if unit in LENGTH:
        return "length"
    if unit in ANGLE or unit == "ticks":
        return "angle"
    for dim, table in OTHER.items():
        if unit in table:
            return dim
    return None


def factor(unit, dimension: str, *, counts_per_rev=None, where: str = "unit") -> float:
    """The factor that turns a value in ``unit`` into SI (``value * factor``).

    Args:
        unit: the unit's name (see the module docstring).
        dimension: the quantity's dimension (a value of :data:`DIMENSIONS`).
        counts_per_rev: encoder counts per wheel revolution, for ``"ticks"``.
        where: the mapping key, for messages (e.g. ``"fields.phi.unit"``).

    Returns:
        The factor [SI unit per ``unit``].

    Raises:
        ValueError: an unknown unit or one of another dimension, naming ``where``.
    """
    if not isinstance(unit, str):
        raise ValueError(f"{where}: a unit must be a name such as {SI[dimension]!r}, got {unit!r}")
    unit = unit.strip()
    found = dimension_of(unit)
    if found is None:
        raise ValueError(f"{where}: unknown unit {unit!r}; expected a unit of {dimension} such as {SI[dimension]!r}")
    if found != dimension:
        raise ValueError(f"{where}: {unit!r} is a unit of {found}; expected a unit of {dimension} such as {SI[dimension]!r}")
    if dimension in OTHER:
        return OTHER[dimension][unit]
    if dimension == "time":
        return TIME[unit]
    if dimension == "length":
        return LENGTH[unit]
    if dimension == "angle":
        return _angle(unit, counts_per_rev, where)
    if unit == "rpm":
        return 2.0 * math.pi / 60.0
    num, _, den = (s.strip() for s in unit.partition("/"))
    base = LENGTH[num] if dimension == "speed" else _angle(num, counts_per_rev, where)
    return base / TIME[den]
