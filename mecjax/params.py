"""Physical parameters of the mecanum robot as a JAX pytree.

The names follow the paper (Section 3 and 4): geometry ``R, r, s_x, s_y``,
inertia ``m_p, m_k, I_k, I_pzp, I_kzp``, rolling friction ``f`` and gravity
``g``. All values are SI: metres, kilograms, kg m^2, and ``f`` in metres (a
rolling-resistance lever arm, so that ``N f`` is a moment in N m).

A batch of robots is the same pytree with a leading axis on every leaf, so
``jax.vmap(fn, in_axes=(0, ...))(batched_params, ...)`` simulates them all.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from .losses import check_losses

FIELDS = ("R", "r", "s_x", "s_y", "m_p", "m_k", "I_k", "I_pzp", "I_kzp", "f", "g")
# Fields beyond the paper's: the rollers' lateral kinematic gain (1 = the paper's ideal wheel) and the
# centre of mass's offset from S in the body frame (None = at S, no offset terms in the model).
# Not in FIELDS (the paper's eleven, which e.g. ``meta["truth"]`` lists); pytree leaves after them
# (``c_x``, ``c_y`` of None are no leaves: the pytree of a robot without offset is unchanged).
EXTRA_FIELDS = ("lateral_gain", "c_x", "c_y")
# Signed fields (any finite value, or None): the centre-of-mass offset.
_SIGNED = ("c_x", "c_y")

# Fields that must be strictly positive for the physics to make sense; every
# other field must be finite and non-negative. I_k may be zero for the
# rigid-body model (the free-body limit); the paper's model needs I_k > 0
# because its wheel-space mass matrix (3.27) is singular without it, see
# `check_for_model`.
_POSITIVE = ("R", "s_x", "s_y", "m_p", "m_k", "I_pzp", "lateral_gain")

MODELS = ("paper", "rigid")


def _is_concrete(x: Any) -> bool:
    return not isinstance(x, jax.core.Tracer)


def _is_ideal_wheel(lateral_gain: Any) -> bool:
    """Whether a concrete ``lateral_gain`` is exactly 1 everywhere (a traced one is not known to be)."""
    return _is_concrete(lateral_gain) and bool(np.all(np.asarray(lateral_gain) == 1.0))


def has_com_offset(params) -> bool:
    """Whether ``params`` carries a centre-of-mass offset (``c_x`` or ``c_y`` not ``None``; a traced or
    zero value counts: the model then has the offset terms, exactly zero for a zero offset)."""
    return params.c_x is not None or params.c_y is not None


def com_offset(params):
    """``(c_x, c_y)`` [m] of ``params``, ``0.0`` for a field that is ``None``."""
    return (0.0 if params.c_x is None else params.c_x), (0.0 if params.c_y is None else params.c_y)


def _validate_field(name: str, value: Any) -> None:
    if not _is_concrete(value) or (value is None and name in _SIGNED):
        return
    arr = np.asarray(value)
    if not np.issubdtype(arr.dtype, np.number) or np.issubdtype(arr.dtype, np.complexfloating):
        raise TypeError(f"RobotParams.{name} must be a real number [SI], got {value!r}")
    flat = arr.reshape(-1)
    where = (lambda i: f" (robot {i} of the batch)") if arr.ndim else (lambda i: "")
    for i, v in enumerate(flat):
        if not np.isfinite(v):
            raise ValueError(f"RobotParams.{name} must be finite, got {v}{where(i)}")
        if v < 0 and name not in _SIGNED:
            raise ValueError(
                f"RobotParams.{name} must be non-negative, got {v}{where(i)}"
            )
        if name in _POSITIVE and v == 0:
            raise ValueError(
                f"RobotParams.{name} must be positive (> 0), got {v}{where(i)}"
            )


@dataclasses.dataclass(frozen=True)
class RobotParams:
    """Physical parameters of the four-wheeled mecanum robot (paper Section 4).

    Attributes (each a scalar, or an array with a leading batch axis):
        R: radius of a mecanum wheel [m].
        r: radius of a roller [m]; the wheel's rolling radius is ``R + r``.
        s_x: distance from the centre S to the front/rear axle [m].
        s_y: half the track width [m].
        m_p: platform mass [kg].
        m_k: mass of one mecanum wheel [kg].
        I_k: wheel inertia about its own spin axis [kg m^2].
        I_pzp: platform inertia about the vertical axis through S [kg m^2].
        I_kzp: one wheel's inertia about the vertical axis through S,
            parallel-axis term included [kg m^2] (see ERRATA for (3.4)).
        f: rolling-friction coefficient (lever arm) [m]; ``f = 0`` is valid.
        g: gravitational acceleration [m/s^2].
        losses: ``None`` (the paper's robot: rolling resistance only) or a
            :class:`mecjax.losses.Losses` of per-wheel Coulomb ``tau_c`` (4,)
            [N m] and viscous ``b`` (4,) [N m s/rad] friction and the
            body-frame damping ``d`` (3,) [N s/m, N s/m, N m s/rad], which
            every model and rollout then includes. For a batch its fields
            have the leading batch shape (``(*batch, 4)``, ``(*batch, 3)``).
        lateral_gain: ``g_y`` [-], the rollers' lateral kinematic gain: per
            wheel turn the platform moves sideways (and turns through the
            ``s_x`` share of its yaw lever) ``g_y`` times as far as the
            paper's ideal wheel (2.1)-(2.4). A wheel of ``N`` rollers whose
            contacting roller axis tilts by ``|theta| <= pi/N`` has
            ``g_y = (pi/N) / ln tan(pi/4 + pi/(2N))`` (0.98851 at ``N = 12``,
            :func:`mecjax.kinematics.roller_tilt_gain`); ``1.0`` (default) is
            the paper's kinematics. The inverse kinematics becomes
            ``phi_dot = J_g V`` with the ``v_y`` column of ``J`` divided by
            ``g_y`` and the yaw lever ``L_g = s_x/g_y + s_y``
            (:func:`mecjax.kinematics.J`). Must be positive and finite; values
            above 1 are accepted (an identified gain scatters about its
            value), though finite rollers give ``g_y < 1``. Only the rigid
            model supports ``g_y != 1``; the paper's model refuses it
            (:func:`check_for_model`).
        c_x, c_y: the whole robot's centre of mass (platform and wheels)
            from the platform centre S, in the body frame (``x`` forward,
            ``y`` to the left) [m]; ``None`` (default) puts it at S as the
            paper does, and the model then has no offset terms at all (every
            result is the one without these fields, bit for bit). A number
            (``0.0`` included, e.g. to differentiate with respect to it) adds
            the first moments ``m_pc c_x``, ``m_pc c_y`` to the rigid model's
            kinetic energy (``docs/rigid_body_model.md``); ``I_pc`` stays the
            yaw inertia about S. Any sign; the centre of mass must lie inside
            the wheel base (``|c_x| < s_x``, ``|c_y| < s_y``), else the robot
            tips. The normal loads stay ``N = m_pc g / 4`` on every wheel (on
            four wheels they are statically indeterminate; per-wheel friction
            differences are the friction family's, ``--friction coulomb``).
            Only the rigid model supports an offset; the paper's model refuses
            a non-zero one (:func:`check_for_model`).

    Constructing from concrete values validates them: a non-finite or
    negative value, or a zero where the physics needs a positive value
    (``R, s_x, s_y, m_p, m_k, I_pzp``), raises ``ValueError`` naming the
    field (``lateral_gain`` must be positive). Inside ``jit``/``vmap``/``grad`` (traced values) nothing is
    checked, so the pytree can carry tracers freely.

    Examples:
        >>> import mecjax
        >>> p = mecjax.RobotParams.paper()
        >>> float(p.m_pc)
        3.6
    """

    R: Any
    r: Any
    s_x: Any
    s_y: Any
    m_p: Any
    m_k: Any
    I_k: Any
    I_pzp: Any
    I_kzp: Any
    f: Any
    g: Any = 9.81
    losses: Any = None
    lateral_gain: Any = 1.0
    c_x: Any = None
    c_y: Any = None

    def __post_init__(self):
        for name in FIELDS + EXTRA_FIELDS:
            _validate_field(name, getattr(self, name))
        check_losses(self.losses)
        for name, half in (("c_x", "s_x"), ("c_y", "s_y")):
            c, s = getattr(self, name), getattr(self, half)
            if c is None or not (_is_concrete(c) and _is_concrete(s)):
                continue
            outside = np.abs(np.asarray(c, float)) >= np.asarray(s, float)
            if np.any(outside):
                i = int(np.argmax(np.reshape(outside, -1)))
                where = f" (robot {i} of the batch)" if np.ndim(outside) else ""
                raise ValueError(f"RobotParams.{name} = {np.reshape(np.asarray(c), -1)[i] if np.ndim(c) else c} m"
                                 f"{where} puts the centre of mass outside the wheel base: |{name}| must be below "
                                 f"{half} = {np.reshape(np.asarray(s), -1)[i] if np.ndim(s) else s} m")

    # ------------------------------------------------------------------
    # Constructors
    @classmethod
    def paper(cls, **overrides) -> "RobotParams":
        """The values of the paper's Section 4 (with ``g = 9.81 m/s^2``).

        ``R = 0.035, r = 0.015, s_x = 0.095, s_y = 0.158`` [m],
        ``m_p = 2, m_k = 0.4`` [kg], ``I_k = 0.0005, I_pzp = 0.0178,
        I_kzp = 0.0139`` [kg m^2], ``f = 0.002`` [m]. Keyword arguments
        override single fields, e.g. ``RobotParams.paper(f=0.0)``.
        """
        values = dict(
            R=0.035,
            r=0.015,
            s_x=0.095,
            s_y=0.158,
            m_p=2.0,
            m_k=0.4,
            I_k=0.0005,
            I_pzp=0.0178,
            I_kzp=0.0139,
            f=0.002,
            g=9.81,
            losses=None,
            lateral_gain=1.0,
            c_x=None,
            c_y=None,
        )
        return cls._preset(values, overrides)

    @classmethod
    def _preset(cls, values: dict, overrides: dict) -> "RobotParams":
        """A preset's ``values`` with single fields replaced by ``overrides`` (unknown names refused)."""
        unknown = set(overrides) - set(values)
        if unknown:
            raise TypeError(f"unknown RobotParams field(s): {sorted(unknown)}")
        return cls(**{**values, **overrides})

    @classmethod
    def competition(cls, **overrides) -> "RobotParams":
        """A 13 kg competition-class mecanum chassis (12 V gear motors, 96 mm wheels).

        For simulated logs like a competition robot's (issue 13); the motors
        are :meth:`MotorParams.gobilda_5203_312rpm`. Geometry: rolling radius
        ``R + r = 0.048 m`` (96 mm mecanum wheels, split as ``R = 0.038``,
        ``r = 0.010``; only the sum enters the models), wheel centres
        0.23 m front to back and 0.27 m side to side (``s_x = 0.115``,
        ``s_y = 0.135`` [m]). Masses: ``m_p = 12.0`` (chassis, motors,
        battery), ``m_k = 0.25`` [kg] per wheel, 13 kg in all. Inertias,
        estimated: ``I_k = m_k rho^2 / 2 = 2.88e-4`` [kg m^2] (the wheel as
        a disc; the motors' rotors, reflected through the gearbox, would add
        to it but the datasheet does not give their inertia); ``I_pzp =
        0.21`` [kg m^2] (12 kg spread over a 0.30 m x 0.34 m plate:
        ``m (a^2 + b^2) / 12``); ``I_kzp = m_k (s_x^2 + s_y^2) + m_k
        (3 rho^2 + w^2) / 12 = 0.00806`` [kg m^2] (parallel axis, wheel
        width ``w = 0.05 m``). ``f = 0.002`` [m], the paper's value.
        Keyword arguments override single fields.
        """
        m_k, rho, s_x, s_y = 0.25, 0.048, 0.115, 0.135
        values = dict(
            R=0.038,
            r=0.010,
            s_x=s_x,
            s_y=s_y,
            m_p=12.0,
            m_k=m_k,
            I_k=0.5 * m_k * rho**2,
            I_pzp=0.21,
            I_kzp=m_k * (s_x**2 + s_y**2) + m_k * (3 * rho**2 + 0.05**2) / 12.0,
            f=0.002,
            g=9.81,
            losses=None,
            lateral_gain=1.0,
            c_x=None,
            c_y=None,
        )
        return cls._preset(values, overrides)

    def astype(self, dtype) -> "RobotParams":
        """The same parameters as JAX arrays of ``dtype`` (e.g. ``jnp.float32``)."""
        return jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype=dtype), self)

    def replace(self, **changes) -> "RobotParams":
        """A copy with some fields changed (validated like the constructor)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        """Field name -> value (as stored) of the scalar fields :data:`FIELDS` (``losses`` is not among them),
        ``lateral_gain`` unless it is the ideal wheel's ``1.0`` and ``c_x``, ``c_y`` unless ``None``
        (so a paper robot's dict is the paper's eleven
        fields, and ``RobotParams(**p.to_dict())`` rebuilds ``p`` but for its losses)."""
        out = {name: getattr(self, name) for name in FIELDS}
        if not _is_ideal_wheel(self.lateral_gain):
            out["lateral_gain"] = self.lateral_gain
        for name in ("c_x", "c_y"):  # the centre-of-mass offset, where given
            if getattr(self, name) is not None:
                out[name] = getattr(self, name)
        return out

    # ------------------------------------------------------------------
    # Derived quantities
    @property
    def rho(self):
        """Rolling radius ``R + r`` [m]."""
        return self.R + self.r

    @property
    def L(self):
        """Lever arm ``s_x + s_y`` [m] of the wheels about S (2.1)-(2.4)."""
        return self.s_x + self.s_y

    @property
    def L_g(self):
        """Kinematic yaw lever ``s_x / g_y + s_y`` [m] with the lateral gain ``g_y``
        (:attr:`lateral_gain`); ``L`` for the ideal wheel ``g_y = 1``."""
        return self.s_x / self.lateral_gain + self.s_y

    @property
    def m_pc(self):
        """Total mass ``m_p + 4 m_k`` [kg], eq. (3.7)."""
        return self.m_p + 4.0 * self.m_k

    @property
    def I_pc(self):
        """Total inertia about the vertical axis through S, ``I_pzp + 4 I_kzp``
        [kg m^2], eq. (3.8)."""
        return self.I_pzp + 4.0 * self.I_kzp

    @property
    def A(self):
        """``m_pc (R+r)^2 / 8`` [kg m^2], eq. (3.9)."""
        return self.m_pc * self.rho**2 / 8.0

    @property
    def B(self):
        """``I_pc (R+r)^2 / (16 (s_x+s_y)^2)`` [kg m^2], eq. (3.10)."""
        return self.I_pc * self.rho**2 / (16.0 * self.L**2)

    @property
    def C(self):
        """``I_k`` [kg m^2], eq. (3.11)."""
        return self.I_k

    @property
    def G_r(self):
        """Total weight ``(m_p + 4 m_k) g`` [N] (Section 3, before (3.45))."""
        return self.m_pc * self.g

    @property
    def N(self):
        """Normal force on each wheel ``G_r / 4`` [N], eq. (3.47)."""
        return self.G_r / 4.0


def _flatten(p: RobotParams):
    return tuple(getattr(p, n) for n in FIELDS + EXTRA_FIELDS) + (p.losses,), None


def _unflatten(_aux, children) -> RobotParams:
    # Bypass __init__/__post_init__: pytree transformations rebuild the
    # object with tracers, sentinels or axis specs as leaves.
    obj = object.__new__(RobotParams)
    for name, value in zip(FIELDS + EXTRA_FIELDS + ("losses",), children):
        object.__setattr__(obj, name, value)
    return obj


jax.tree_util.register_pytree_node(RobotParams, _flatten, _unflatten)


def with_losses(params: RobotParams, losses) -> RobotParams:
    """``params`` with its ``losses`` replaced, not validated (for traced values inside transformations).

    Args:
        params: :class:`RobotParams`.
        losses: a :class:`mecjax.losses.Losses` or ``None``.

    Returns:
        A new :class:`RobotParams` sharing the other fields.
    """
    children, aux = _flatten(params)
    return _unflatten(aux, children[:-1] + (losses,))


def check_model(model: str) -> str:
    """Return ``model`` if it names a known model, else raise ``ValueError``."""
    if model not in MODELS:
        raise ValueError(f"model must be one of {MODELS}, got {model!r}")
    return model


def check_for_model(params: RobotParams, model: str) -> None:
    """Raise ``ValueError`` if ``params`` cannot be used with ``model``.

    The paper's model needs ``I_k > 0``: with ``I_k = 0`` its mass matrix
    (3.27) has the null vector ``n = [1, 1, -1, -1]`` and (3.30) divides by
    ``C = I_k``. It is the paper's, with the paper's kinematics (2.1)-(2.4):
    a ``lateral_gain`` other than 1 and a non-zero centre-of-mass offset
    ``c_x``, ``c_y`` are refused (use ``model="rigid"``).
    Traced values are not checked.
    """
    check_model(model)
    if not isinstance(params, RobotParams):
        raise TypeError(
            f"params must be a mecjax.RobotParams, got {type(params).__name__}: build one with "
            "RobotParams.paper() (the paper's robot), RobotParams.paper(m_p=..., f=...) (some fields changed) "
            f"or RobotParams(**fields) (a dict of all of {FIELDS})"
        )
    if model == "paper" and _is_concrete(params.I_k):
        ik = np.asarray(params.I_k).reshape(-1)
        for i, v in enumerate(ik):
            if v <= 0:
                where = f" (robot {i} of the batch)" if np.ndim(params.I_k) else ""
                raise ValueError(
                    "RobotParams.I_k must be positive for model='paper' "
                    f"(its mass matrix (3.27) is singular at I_k = 0), got {v}{where}"
                )
    if model == "paper" and _is_concrete(params.lateral_gain):
        gains = np.asarray(params.lateral_gain).reshape(-1)
        for i, v in enumerate(gains):
            if v != 1.0:
                where = f" (robot {i} of the batch)" if np.ndim(params.lateral_gain) else ""
                raise ValueError(
                    f"RobotParams.lateral_gain = {v}{where}: model='paper' is the paper's, with the ideal "
                    "wheel's kinematics (2.1)-(2.4) (lateral_gain = 1); use model='rigid' for a lateral gain"
                )
    if model == "paper":
        for name in ("c_x", "c_y"):
            c = getattr(params, name)
            if c is None or not _is_concrete(c):
                continue
            flat = np.asarray(c).reshape(-1)
            for i, v in enumerate(flat):
                if v != 0.0:
                    where = f" (robot {i} of the batch)" if np.ndim(c) else ""
                    raise ValueError(
                        f"RobotParams.{name} = {v} m{where}: model='paper' is the paper's, with the centre of mass "
                        "at S (3.7)-(3.8); use model='rigid' for a centre-of-mass offset")


def broadcast(params: RobotParams, n: int) -> RobotParams:
    """A batch of ``n`` copies of ``params``: every field an ``(n,)`` array.

    Change single fields afterwards with ``.replace(m_p=masses)``; the result
    can be ``jax.vmap``-ed over with ``in_axes=0``.

    Args:
        params: one robot's parameters (scalar fields).
        n: batch size.

    Returns:
        A :class:`RobotParams` whose fields have shape ``(n,)``.
    """
    return jax.tree_util.tree_map(lambda x: jnp.broadcast_to(jnp.asarray(x), (n,) + jnp.shape(x)), params)


def stack(robots) -> RobotParams:
    """Stack a sequence of :class:`RobotParams` into one batch (leading axis).

    Args:
        robots: a non-empty sequence of :class:`RobotParams` with equal field shapes.

    Returns:
        A :class:`RobotParams` whose fields have a leading axis of ``len(robots)``.
    """
    robots = list(robots)
    if not robots:
        raise ValueError("stack needs at least one RobotParams")
    return jax.tree_util.tree_map(lambda *xs: jnp.stack([jnp.asarray(x) for x in xs]), *robots)


@dataclasses.dataclass(frozen=True)
class MotorParams:
    """Constants of one DC gear motor, as the recording sidecar's ``motor`` holds them.

    With the wheel speed ``phi_dot`` [rad/s], the duty ``u`` in [-1, 1] and
    the supply ``V`` [V], the wheel torque is ``tau = G k_t (u V - G k_e
    phi_dot) / R_a`` (back-EMF in the loop; issue 13's actuator model).

    Attributes:
        gear_ratio: ``G`` [-], motor turns per wheel turn.
        k_t: torque constant at the motor [N m/A].
        k_e: back-EMF constant at the motor [V s/rad].
        resistance: armature resistance ``R_a`` [Ohm].
        voltage: the rated supply [V] the constants were taken at.
        friction_torque: the no-load (Coulomb) friction torque at the
            wheel [N m], ``G k_t I_0`` from the no-load current ``I_0``.
    """

    gear_ratio: float
    k_t: float
    k_e: float
    resistance: float
    voltage: float
    friction_torque: float = 0.0

    @classmethod
    def from_datasheet(cls, *, voltage, stall_torque, stall_current, no_load_speed, no_load_current,
                       gear_ratio) -> "MotorParams":
        """Constants from a gear motor's datasheet (all at the output shaft, at ``voltage``).

        ``R_a = V / I_stall``; ``k_t = T_stall / (G I_stall)`` (so that the
        model's stall torque ``G k_t V / R_a`` is the datasheet's, gearbox
        losses included); ``k_e = (V - R_a I_0) / (G omega_0)`` (so that the
        no-load speed is the datasheet's); ``friction_torque = G k_t I_0``.
        ``k_t < k_e`` (in SI they would be equal for a lossless motor and
        gearbox) measures those losses at stall.

        Args:
            voltage: [V]; stall_torque: [N m] at the output; stall_current: [A];
            no_load_speed: [rad/s] at the output; no_load_current: [A];
            gear_ratio: [-].

        Returns:
            The :class:`MotorParams`.
        """
        resistance = voltage / stall_current
        k_t = stall_torque / (gear_ratio * stall_current)
        k_e = (voltage - resistance * no_load_current) / (gear_ratio * no_load_speed)
        return cls(gear_ratio=gear_ratio, k_t=k_t, k_e=k_e, resistance=resistance, voltage=voltage,
                   friction_torque=gear_ratio * k_t * no_load_current)

    @classmethod
    def gobilda_5203_312rpm(cls) -> "MotorParams":
        """goBILDA 5203 series Yellow Jacket planetary gear motor, 19.2:1, 312 rpm (5203-2402-0019).

        From its product page, at 12 V: stall torque 24.3 kg cm (338 oz in)
        = 2.383 N m, stall current 9.2 A, no-load speed 312 rpm = 32.67
        rad/s, no-load current 0.25 A, gear ratio 19.2:1 (encoder: 537.7
        counts per output revolution). Gives ``R_a = 1.304 Ohm``, ``k_t =
        0.01349 N m/A``, ``k_e = 0.01861 V s/rad``, a stall torque of 2.383
        N m and a no-load friction torque of 0.0648 N m at the wheel.
        """
        return cls.from_datasheet(voltage=12.0, stall_torque=24.3 * 9.80665e-2, stall_current=9.2,
                                  no_load_speed=312.0 * 2.0 * np.pi / 60.0, no_load_current=0.25, gear_ratio=19.2)

    def to_sidecar(self) -> dict:
        """The recording sidecar's ``motor`` entry: ``gear_ratio``, ``k_t``, ``k_e``, ``resistance``."""
        return {"gear_ratio": self.gear_ratio, "k_t": self.k_t, "k_e": self.k_e, "resistance": self.resistance}
