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

FIELDS = ("R", "r", "s_x", "s_y", "m_p", "m_k", "I_k", "I_pzp", "I_kzp", "f", "g")

# Fields that must be strictly positive for the physics to make sense; every
# other field must be finite and non-negative. I_k may be zero for the
# rigid-body model (the free-body limit); the paper's model needs I_k > 0
# because its wheel-space mass matrix (3.27) is singular without it, see
# `check_for_model`.
_POSITIVE = ("R", "s_x", "s_y", "m_p", "m_k", "I_pzp")

MODELS = ("paper", "rigid")


def _is_concrete(x: Any) -> bool:
    return not isinstance(x, jax.core.Tracer)


def _validate_field(name: str, value: Any) -> None:
    if not _is_concrete(value):
        return
    arr = np.asarray(value)
    if not np.issubdtype(arr.dtype, np.number) or np.issubdtype(arr.dtype, np.complexfloating):
        raise TypeError(f"RobotParams.{name} must be a real number [SI], got {value!r}")
    flat = arr.reshape(-1)
    where = (lambda i: f" (robot {i} of the batch)") if arr.ndim else (lambda i: "")
    for i, v in enumerate(flat):
        if not np.isfinite(v):
            raise ValueError(f"RobotParams.{name} must be finite, got {v}{where(i)}")
        if v < 0:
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

    Constructing from concrete values validates them: a non-finite or
    negative value, or a zero where the physics needs a positive value
    (``R, s_x, s_y, m_p, m_k, I_pzp``), raises ``ValueError`` naming the
    field. Inside ``jit``/``vmap``/``grad`` (traced values) nothing is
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

    def __post_init__(self):
        for name in FIELDS:
            _validate_field(name, getattr(self, name))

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
        )
        unknown = set(overrides) - set(values)
        if unknown:
            raise TypeError(f"unknown RobotParams field(s): {sorted(unknown)}")
        values.update(overrides)
        return cls(**values)

    def astype(self, dtype) -> "RobotParams":
        """The same parameters as JAX arrays of ``dtype`` (e.g. ``jnp.float32``)."""
        return jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype=dtype), self)

    def replace(self, **changes) -> "RobotParams":
        """A copy with some fields changed (validated like the constructor)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        """Field name -> value (as stored)."""
        return {name: getattr(self, name) for name in FIELDS}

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
    return tuple(getattr(p, n) for n in FIELDS), None


def _unflatten(_aux, children) -> RobotParams:
    # Bypass __init__/__post_init__: pytree transformations rebuild the
    # object with tracers, sentinels or axis specs as leaves.
    obj = object.__new__(RobotParams)
    for name, value in zip(FIELDS, children):
        object.__setattr__(obj, name, value)
    return obj


jax.tree_util.register_pytree_node(RobotParams, _flatten, _unflatten)


def check_model(model: str) -> str:
    """Return ``model`` if it names a known model, else raise ``ValueError``."""
    if model not in MODELS:
        raise ValueError(f"model must be one of {MODELS}, got {model!r}")
    return model


def check_for_model(params: RobotParams, model: str) -> None:
    """Raise ``ValueError`` if ``params`` cannot be used with ``model``.

    The paper's model needs ``I_k > 0``: with ``I_k = 0`` its mass matrix
    (3.27) has the null vector ``n = [1, 1, -1, -1]`` and (3.30) divides by
    ``C = I_k``. Traced values are not checked.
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
