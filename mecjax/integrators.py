"""Fixed-step integrators over a second-order system ``q' = qdot(q, v)``, ``v' = a(t, q, v, u)``.

Each integrator is a small object (an :class:`AbstractIntegrator`) with a ``step`` and its ``order`` of
convergence (for smooth inputs); :func:`mecjax.rollout` runs its ``step``
inside ``jax.lax.scan``. ``u(c)`` returns the input at the stage time
``t + c dt`` (``c`` in ``[0, 1]``), so the input hold is the caller's choice.

* :class:`Euler` (``"euler"``): explicit Euler, order 1.
* :class:`SemiImplicitEuler` (``"semi_implicit_euler"``): symplectic Euler
  (velocity first, then the positions with the new velocity), order 1.
* :class:`RK4` (``"rk4"``): the classical Runge-Kutta method, order 4.

``method=`` takes an instance (``RK4()``) or its name; subclass
:class:`AbstractIntegrator` to add a method.
"""

from __future__ import annotations

import abc
from typing import ClassVar

import equinox as eqx
import jax


def _axpy(a, x, y):
    return jax.tree_util.tree_map(lambda xi, yi: yi + a * xi, x, y)


class AbstractIntegrator(eqx.Module):
    """A fixed-step method (subclass it to add one; no edit of mecjax needed).

    Class attributes: ``name``, ``order`` of convergence (for smooth inputs),
    ``stages`` (right-hand-side evaluations per step) and ``nodes``, the
    distinct stage times ``c`` (in ``t + c dt``) at which it asks for the
    input; and the method ``step(system, t, q, v, dt, u)`` returning the new
    ``(q, v)``, where ``system.qdot(q, v)`` and ``system.vdot(t, q, v, u(c))``
    give the derivatives and ``u(c)`` the input at ``t + c dt``. Instances
    have no fields: they are hashable and compare equal, so a method is a
    static choice of a jitted rollout.
    """

    name: ClassVar[str]
    order: ClassVar[int]
    stages: ClassVar[int]
    nodes: ClassVar[tuple]

    @abc.abstractmethod
    def step(self, system, t, q, v, dt, u):
        """One step from ``(q, v)`` at ``t`` to ``t + dt``."""


Integrator = AbstractIntegrator
"""The former name of :class:`AbstractIntegrator`."""


def _euler_step(system, t, q, v, dt, u):
    dq = system.qdot(q, v)
    dv = system.vdot(t, q, v, u(0.0))
    return _axpy(dt, dq, q), _axpy(dt, dv, v)


def _semi_implicit_euler_step(system, t, q, v, dt, u):
    v_new = _axpy(dt, system.vdot(t, q, v, u(0.0)), v)
    return _axpy(dt, system.qdot(q, v_new), q), v_new


def _rk4_step(system, t, q, v, dt, u):
    def f(c, q_, v_):
        return system.qdot(q_, v_), system.vdot(t + c * dt, q_, v_, u(c))

    k1q, k1v = f(0.0, q, v)
    k2q, k2v = f(0.5, _axpy(0.5 * dt, k1q, q), _axpy(0.5 * dt, k1v, v))
    k3q, k3v = f(0.5, _axpy(0.5 * dt, k2q, q), _axpy(0.5 * dt, k2v, v))
    k4q, k4v = f(1.0, _axpy(dt, k3q, q), _axpy(dt, k3v, v))

    def comb(y, a, b, c, d):
        return jax.tree_util.tree_map(lambda y_, a_, b_, c_, d_: y_ + dt / 6.0 * (a_ + 2 * b_ + 2 * c_ + d_), y, a, b, c, d)

    return comb(q, k1q, k2q, k3q, k4q), comb(v, k1v, k2v, k3v, k4v)


class Euler(AbstractIntegrator):
    """Explicit Euler, order 1."""

    name: ClassVar[str] = "euler"
    order: ClassVar[int] = 1
    stages: ClassVar[int] = 1
    nodes: ClassVar[tuple] = (0.0,)

    def step(self, system, t, q, v, dt, u):
        """One explicit Euler step."""
        return _euler_step(system, t, q, v, dt, u)


class SemiImplicitEuler(AbstractIntegrator):
    """Symplectic Euler (velocity first, then the positions with the new velocity), order 1."""

    name: ClassVar[str] = "semi_implicit_euler"
    order: ClassVar[int] = 1
    stages: ClassVar[int] = 1
    nodes: ClassVar[tuple] = (0.0,)

    def step(self, system, t, q, v, dt, u):
        """One symplectic Euler step."""
        return _semi_implicit_euler_step(system, t, q, v, dt, u)


class RK4(AbstractIntegrator):
    """The classical Runge-Kutta method, order 4."""

    name: ClassVar[str] = "rk4"
    order: ClassVar[int] = 4
    stages: ClassVar[int] = 4
    nodes: ClassVar[tuple] = (0.0, 0.5, 1.0)

    def step(self, system, t, q, v, dt, u):
        """One classical Runge-Kutta step."""
        return _rk4_step(system, t, q, v, dt, u)


EULER = Euler()
SEMI_IMPLICIT_EULER = SemiImplicitEuler()

INTEGRATORS = {i.name: i for i in (EULER, SEMI_IMPLICIT_EULER, RK4())}
"""The string aliases of the built-in methods (the names are a contract)."""


def get(method) -> AbstractIntegrator:
    """The integrator ``method``: an :class:`AbstractIntegrator` instance (returned as it is),
    or one of the names ``"euler"``, ``"semi_implicit_euler"``, ``"rk4"``.

    Args:
        method: an integrator or its name.

    Returns:
        The :class:`AbstractIntegrator` (``name``, ``order``, ``step``, ``stages``, ``nodes``).

    Raises:
        ValueError: for an unknown name.
    """
    if isinstance(method, AbstractIntegrator):
        return method
    try:
        return INTEGRATORS[method]
    except KeyError:
        raise ValueError(f"method must be one of {tuple(INTEGRATORS)} or an integrators.AbstractIntegrator, "
                         f"got {method!r}") from None
