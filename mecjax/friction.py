"""Rolling-friction moment of the wheels, eqs. (3.20)-(3.23) and (4.2).

The moment resisting wheel ``i`` is ``N_i f_i sgn(phi_dot_i)`` with
``N_i = G_r / 4`` (3.47) and one ``f`` for all wheels (3.39). The sign
function is either exact (``sign="exact"``, ``jnp.sign``: zero at zero, and a
zero gradient everywhere) or the paper's bipolar sigmoid (4.2)
``g(x) = 2 / (1 + exp(-slope x)) - 1`` (``sign="smooth"``, the default, with
the paper's ``slope = 10`` s/rad), which is smooth with a finite gradient at
``phi_dot = 0``.
"""

from __future__ import annotations

import abc
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp

from .params import RobotParams

SIGNS = ("smooth", "exact")
DEFAULT_SLOPE = 10.0


class AbstractSign(eqx.Module):
    """A sign law of the rolling friction: subclass it with ``__call__(self, x)`` to add one.

    ``sign=`` of :func:`mecjax.rollout`, the dynamics and the models takes an
    instance or one of the aliases ``"smooth"`` / ``"exact"``. A law of your
    own is a static choice of a jitted rollout (keep its fields static).
    """

    @abc.abstractmethod
    def __call__(self, x):
        """The sign of the wheel speeds ``x`` [rad/s], values in ``[-1, 1]``, the shape of ``x``."""


class SmoothSign(AbstractSign):
    """The paper's bipolar sigmoid (4.2) with ``slope`` [s/rad] (alias ``"smooth"``)."""

    slope: Any = DEFAULT_SLOPE

    def __call__(self, x):
        """:func:`bipolar_sigmoid` of ``x``."""
        return bipolar_sigmoid(x, self.slope)


class ExactSign(AbstractSign):
    """``jnp.sign`` (alias ``"exact"``): zero at zero, zero gradient everywhere."""

    def __call__(self, x):
        """``jnp.sign(x)``."""
        return jnp.sign(x)


def resolve(sign, slope=DEFAULT_SLOPE):
    """``(sign, slope)`` with the built-in laws as their aliases: ``SmoothSign(s)`` -> ``("smooth", s)``,
    ``ExactSign()`` -> ``("exact", slope)``; a law of your own and the strings pass unchanged.

    Raises:
        ValueError: for an unknown string or a value that is no sign law.
    """
    if isinstance(sign, SmoothSign):
        return "smooth", sign.slope
    if isinstance(sign, ExactSign):
        return "exact", slope
    if isinstance(sign, AbstractSign) or (isinstance(sign, str) and sign in SIGNS):
        return sign, slope
    raise ValueError(f"sign must be one of {SIGNS} or a friction.AbstractSign, got {sign!r}")


def name_of(sign) -> str:
    """A sign law's name for metadata and reports: its alias (``"smooth"``, ``"exact"``), or
    ``repr`` of a law of your own (e.g. ``"Logistic()"``).

    Raises:
        ValueError: as :func:`resolve`.
    """
    sign, _ = resolve(sign)
    return sign if isinstance(sign, str) else repr(sign)


def bipolar_sigmoid(x: jax.Array, slope=DEFAULT_SLOPE) -> jax.Array:
    """Bipolar sigmoid (4.2): ``2 / (1 + exp(-slope x)) - 1``.

    Evaluated as the identical ``tanh(slope x / 2)``, which does not
    overflow for large ``|slope x|``.

    Args:
        x: wheel speed(s) [rad/s], any shape.
        slope: steepness [s/rad]; the paper uses 10.

    Returns:
        Values in ``(-1, 1)``, the shape of ``x``.
    """
    return jnp.tanh(0.5 * slope * x)


def sign(x: jax.Array, sign: str = "smooth", slope=DEFAULT_SLOPE) -> jax.Array:
    """The sign function of (3.20)-(3.23): exact, or smooth by (4.2).

    Args:
        x: wheel speed(s) [rad/s], any shape.
        sign: ``"smooth"`` (the bipolar sigmoid (4.2)) or ``"exact"`` (``jnp.sign``),
            or an :class:`AbstractSign` (then ``slope`` is unused).
        slope: slope of the smooth sign [s/rad] (paper: 10); unused for ``"exact"``.

    Returns:
        Values in ``[-1, 1]``, the shape of ``x``.
    """
    if isinstance(sign, AbstractSign):
        return sign(x)
    if sign == "smooth":
        return bipolar_sigmoid(x, slope)
    if sign == "exact":
        return jnp.sign(x)
    raise ValueError(f"sign must be one of {SIGNS}, got {sign!r}")


def rolling_friction_moment(
    params: RobotParams, phi_dot: jax.Array, sign: str = "smooth", slope=DEFAULT_SLOPE
) -> jax.Array:
    """Rolling-friction moments ``N f sgn(phi_dot_i)`` (4,) [N m], (3.20)-(3.23), (3.47).

    Args:
        params: robot parameters (``N = m_pc g / 4``, ``f``).
        phi_dot: (4,) wheel speeds [rad/s].
        sign: ``"smooth"`` (4.2) or ``"exact"``, or an :class:`AbstractSign`
            (:class:`SmoothSign`, :class:`ExactSign` or your own; then ``slope`` is unused).
        slope: slope of the smooth sign [s/rad].

    Returns:
        (4,) moments [N m], with the sign of ``phi_dot``.
    """
    return params.N * params.f * _sign(phi_dot, sign, slope)


_sign = sign


# The friction laws the estimators can fit (identification's ``friction=`` keyword):
# "rolling": the paper's N f sgn(phi_dot_i), one f for all wheels (3.39);
# "coulomb": per-wheel Coulomb moments tau_c,i sgn(phi_dot_i) (replacing N f);
# "coulomb-viscous": those plus per-wheel viscous moments b_i phi_dot_i.
FRICTION_FAMILIES = ("rolling", "coulomb", "coulomb-viscous")


def family_moments(phi_dot: jax.Array, coulomb, viscous=None, sign: str = "smooth", slope=DEFAULT_SLOPE) -> jax.Array:
    """Friction moments of the friction family, ``tau_c,i sgn(phi_dot_i) + b_i phi_dot_i`` (4,) [N m].

    Linear in the coefficients, so an estimator's regressor columns are this
    function's Jacobian with respect to them. The rolling law (3.20)-(3.23) is
    the case ``tau_c,i = N f`` for all wheels, ``b = 0``.

    Args:
        phi_dot: (4,) wheel speeds [rad/s].
        coulomb: Coulomb moments ``tau_c`` [N m]: (4,) per wheel, or a scalar shared by all.
        viscous: viscous coefficients ``b`` [N m s/rad]: (4,), a scalar, or ``None`` (none).
        sign, slope: the sign function, as :func:`sign`.

    Returns:
        (4,) moments [N m] opposing the wheels' rotation for non-negative coefficients.
    """
    out = jnp.asarray(coulomb) * _sign(phi_dot, sign, slope)
    if viscous is not None:
        out = out + jnp.asarray(viscous) * phi_dot
    return out
