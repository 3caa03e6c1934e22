r"""Losses beyond the paper's rolling resistance: wheel/gearbox friction and body-frame damping.

Real mecanum wheels lose more than the rolling resistance ``N f sgn(phi_dot)``
of (3.20)-(3.23) (issue 13): the gearbox and bearings of each wheel add a
Coulomb moment ``tau_c,i sgn(phi_dot_i)`` and a viscous moment
``b_i phi_dot_i``, and the passive rollers resist the platform's sideways
and turning motion. The latter is modelled as a viscous force on the
platform in its own frame,

    F_d = -D V,   D = diag(d_x, d_y, d_beta),   V = [v_x, v_y, beta_dot],

([N, N, N m] from [N s/m, N s/m, N m s/rad]; strongest sideways, ``d_y``).

**Generalised forces (virtual work).** The platform velocity is ``V = J_od
phi_dot`` (2.14)-(2.18), so a virtual wheel displacement ``delta phi`` moves
the platform by ``delta s = J_od delta phi`` and ``F_d`` does the work
``F_d . J_od delta phi = (J_od^T F_d) . delta phi``. The generalised forces
of the wheel angles are therefore

    Q_d = -J_od^T D J_od phi_dot                          (4,) [N m],

which both models add to ``Q = tau - N f sgn(phi_dot)``. In the rigid model,
whose equations are in ``V``, it enters as ``J^T Q_d = -D V`` (``J^T J_od^T =
I``), the damping force itself. Altogether the wheel-space loss moments are

    tau_loss = tau_c sgn(phi_dot) + b phi_dot + J_od^T D J_od phi_dot,

(``sgn`` the model's sign function, smooth (4.2) or exact), so ``Q = tau - N f
sgn(phi_dot) - tau_loss``, and the inverse dynamics add ``tau_loss`` to the
torques. Their power ``tau_loss . phi_dot = sum_i (tau_c,i sgn(phi_dot_i)
phi_dot_i + b_i phi_dot_i^2) + V^T D V >= 0`` is dissipated: ``d/dt KE =
tau . phi_dot - N f sgn(phi_dot) . phi_dot - tau_loss . phi_dot``.

A :class:`Losses` rides on :class:`~mecjax.RobotParams` as its ``losses``
field (``RobotParams.paper(losses=Losses(b=...))``, default ``None``: no
losses), so every function that takes the parameters (the dynamics, the
models, :func:`mecjax.rollout`, :func:`mecjax.step`) includes them, and a
batch is the same pytree with a leading batch axis on the losses' arrays
(``(*batch, 4)``, ``(*batch, 3)``).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

LOSS_FIELDS = ("tau_c", "b", "d")
"""The fields of :class:`Losses`, in pytree order."""

_SHAPES = {"tau_c": 4, "b": 4, "d": 3}
_UNITS = {"tau_c": "N m", "b": "N m s/rad", "d": "[N s/m, N s/m, N m s/rad]"}
_COLUMNS = {"tau_c": ("wheel 1", "wheel 2", "wheel 3", "wheel 4"), "b": ("wheel 1", "wheel 2", "wheel 3", "wheel 4"),
            "d": ("d_x", "d_y", "d_beta")}


def _canonical(name: str, value: Any):
    """``value`` validated (if concrete) and, if a scalar, broadcast to the field's ``(k,)``."""
    if isinstance(value, jax.core.Tracer):
        return value
    k = _SHAPES[name]
    arr = np.asarray(value)
    if arr.dtype == object or not np.issubdtype(arr.dtype, np.number) or np.issubdtype(arr.dtype, np.complexfloating):
        raise TypeError(f"Losses.{name} must hold real numbers [{_UNITS[name]}], got {value!r}")
    if not np.issubdtype(arr.dtype, np.floating):
        arr = arr.astype(np.float64)
    if arr.ndim == 0:
        arr = np.full(k, arr, dtype=arr.dtype)
    if not isinstance(value, jax.Array) or arr.shape != np.shape(value):
        value = arr  # lists, tuples, scalars and NumPy arrays become NumPy arrays; JAX arrays stay as given
    if arr.shape[-1] != k:
        raise ValueError(f"Losses.{name} must have shape ({k},) (or (*batch, {k}) for a batch, or a scalar shared "
                         f"by all), got {arr.shape}")
    bad = ~np.isfinite(arr) | (arr < 0)
    if bad.any():
        where = tuple(int(i) for i in np.argwhere(bad)[0])
        robot = f"robot {where[:-1]}, " if len(where) > 1 else ""
        raise ValueError(f"Losses.{name} must be finite and non-negative [{_UNITS[name]}]: {name}[{', '.join(map(str, where))}] "
                         f"({robot}{_COLUMNS[name][where[-1]]}) is {float(arr[where])}")
    return value


@dataclasses.dataclass(frozen=True)
class Losses:
    """Wheel/gearbox friction and body-frame damping of the platform (see the module docstring).

    Attributes (concrete values are validated: finite and ``>= 0``; a scalar
    is shared by all wheels/axes and stored as the full array):
        tau_c: (4,) per-wheel Coulomb friction moments [N m], acting as
            ``tau_c,i sgn(phi_dot_i)`` with the model's sign function.
        b: (4,) per-wheel viscous friction coefficients [N m s/rad], ``b_i phi_dot_i``.
        d: (3,) body-frame viscous damping ``(d_x, d_y, d_beta)``
            [N s/m, N s/m, N m s/rad]: the force ``-diag(d) V`` on the platform,
            ``V = [v_x, v_y, beta_dot]``.

    For a batch each field has a leading batch shape, ``(*batch, 4)`` or
    ``(*batch, 3)``. ``Losses()`` (all zero) changes nothing.

    Examples:
        >>> import mecjax
        >>> from mecjax.losses import Losses
        >>> p = mecjax.RobotParams.paper(losses=Losses(b=0.001, d=(0.0, 5.0, 0.1)))
        >>> p.losses.b.tolist()
        [0.001, 0.001, 0.001, 0.001]
    """

    tau_c: Any = 0.0
    b: Any = 0.0
    d: Any = 0.0

    def __post_init__(self):
        for name in LOSS_FIELDS:
            object.__setattr__(self, name, _canonical(name, getattr(self, name)))

    def replace(self, **changes) -> "Losses":
        """A copy with some fields changed (validated like the constructor)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        """Field name -> list of floats (one robot), for JSON."""
        return {name: np.asarray(getattr(self, name), dtype=float).tolist() for name in LOSS_FIELDS}

    def batch_shape(self) -> tuple:
        """The leading batch shape shared by the fields (``()`` for one robot).

        Raises:
            ValueError: when the fields' batch shapes differ.
        """
        batch = None
        for name in LOSS_FIELDS:
            shape = tuple(np.shape(getattr(self, name)))[:-1]
            if batch is not None and shape and batch and shape != batch:
                raise ValueError(f"Losses fields must share one batch shape: {name} has {shape}, others {batch}")
            batch = batch or shape
        return batch or ()


def _flatten(x: Losses):
    return tuple(getattr(x, n) for n in LOSS_FIELDS), None


def _unflatten(_aux, children) -> Losses:
    obj = object.__new__(Losses)  # no validation: leaves may be tracers or axis specs
    for name, value in zip(LOSS_FIELDS, children):
        object.__setattr__(obj, name, value)
    return obj


jax.tree_util.register_pytree_node(Losses, _flatten, _unflatten)


def check_losses(losses) -> None:
    """Raise ``TypeError`` unless ``losses`` is ``None`` or a :class:`Losses`."""
    if losses is not None and not isinstance(losses, Losses):
        raise TypeError(f"RobotParams.losses must be None or a mecjax.losses.Losses, got {type(losses).__name__}: "
                        "build one with mecjax.losses.Losses(tau_c=..., b=..., d=...)")


def coefficients(losses, dtype=None):
    """The losses component-first, for the models' coefficient form: ``(tau_c (4, ...), b (4, ...), d (3, ...))``.

    Args:
        losses: a :class:`Losses` (fields ``(*batch, k)``) or ``None``.
        dtype: cast to this dtype (default: keep).

    Returns:
        ``(tau_c, b, d)`` with the wheel/axis index leading (``(4, *batch)``,
        ``(3, *batch)``), or ``(None, None, None)`` for ``None``.
    """
    if losses is None:
        return None, None, None
    out = []
    for name in LOSS_FIELDS:
        x = jnp.asarray(getattr(losses, name))
        if dtype is not None:
            x = x.astype(dtype)
        out.append(jnp.moveaxis(x, -1, 0))
    return tuple(out)


def loss_torques(tau_c, b, d, k, k_beta, phi_dot, sign_of, k_y=None):
    """``tau_loss = tau_c sgn(phi_dot) + b phi_dot + J_od^T D J_od phi_dot`` (4, ...) [N m], component-first.

    ``J_od`` is written with its coefficients ``k = rho/4``, ``k_y = g_y rho/4``
    (``k`` for the ideal wheel), ``k_beta = rho/(4 L_g)`` (2.16)-(2.18):
    ``V = [k (p1+p2+p3+p4), k_y (-p1+p2+p3-p4), k_beta (-p1+p2-p3+p4)]``
    and ``J_od^T F = [k F_x - k_y F_y - k_beta F_b, k F_x + k_y F_y + k_beta F_b,
    k F_x + k_y F_y - k_beta F_b, k F_x - k_y F_y + k_beta F_b]``.

    Args:
        tau_c, b: (4, ...) Coulomb moments [N m] and viscous coefficients [N m s/rad], or ``None``.
        d: (3, ...) body damping ``(d_x, d_y, d_beta)``, or ``None``.
        k, k_beta: forward-kinematics coefficients [m], [-] (shape ``batch``).
        phi_dot: (4, ...) wheel speeds [rad/s].
        sign_of: the sign function, ``sign_of(phi_dot)`` in ``[-1, 1]``.
        k_y: ``g_y rho/4`` [m] (:func:`mecjax.kinematics.lateral_coefficient`); ``None``: ``k``.

    Returns:
        (4, ...) loss moments [N m] (``0.0`` when all three are ``None``), in ``phi_dot``'s dtype.
    """
    if tau_c is None and b is None and d is None:
        return 0.0
    dtype = jnp.result_type(phi_dot)
    out = 0.0
    if tau_c is not None:
        out = out + tau_c.astype(dtype) * sign_of(phi_dot)
    if b is not None:
        out = out + b.astype(dtype) * phi_dot
    if d is not None:
        from ._components import unstack

        p1, p2, p3, p4 = unstack(phi_dot)
        d = d.astype(dtype)
        f_x = d[0] * (k * ((p1 + p2) + (p3 + p4)))
        k_y = k if k_y is None else k_y
        f_y = d[1] * (k_y * ((p2 - p1) + (p3 - p4)))
        f_b = d[2] * (k_beta * ((p2 - p1) + (p4 - p3)))
        kx, ky, kb = k * f_x, k_y * f_y, k_beta * f_b
        out = out + jnp.stack([kx - ky - kb, kx + ky + kb, kx + ky - kb, kx - ky + kb])
    return out


def loss_moments(params, phi_dot, sign="smooth", slope=None):
    """The loss moments ``tau_loss`` (4,) [N m] of one robot at wheel speeds ``phi_dot`` (see the module docstring).

    Args:
        params: :class:`~mecjax.RobotParams` (its ``losses``; ``None`` gives zeros).
        phi_dot: (4,) wheel speeds [rad/s].
        sign, slope: the sign function of the Coulomb part, as :func:`mecjax.friction.sign`.

    Returns:
        (4,) ``tau_c sgn(phi_dot) + b phi_dot + J_od^T D J_od phi_dot`` [N m].
    """
    from . import friction, kinematics

    slope = friction.DEFAULT_SLOPE if slope is None else slope
    phi_dot = jnp.asarray(phi_dot)
    tau_c, b, d = coefficients(params.losses)
    k, k_beta = kinematics.forward_coefficients(params)
    out = loss_torques(tau_c, b, d, k, k_beta, phi_dot, lambda x: friction.sign(x, sign, slope),
                       kinematics.lateral_coefficient(params))
    return jnp.zeros_like(phi_dot) + out


def loss_power(params, phi_dot, sign="smooth", slope=None):
    """Power dissipated by the losses, ``tau_loss . phi_dot`` [W] (>= 0 for a sign function with ``x sgn(x) >= 0``).

    Equal to ``sum_i (tau_c,i sgn(phi_dot_i) phi_dot_i + b_i phi_dot_i^2) + V^T D V``
    with ``V = J_od phi_dot``.

    Args:
        params: :class:`~mecjax.RobotParams` with its ``losses``.
        phi_dot: (4,) wheel speeds [rad/s].
        sign, slope: as :func:`loss_moments`.

    Returns:
        Scalar power [W].
    """
    return loss_moments(params, phi_dot, sign, slope) @ jnp.asarray(phi_dot)
