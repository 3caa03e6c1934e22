"""Fixed-step integrators over a second-order system ``q' = qdot(q, v)``, ``v' = a(t, q, v, u)``.

Each integrator is a small object with a ``step`` and its ``order`` of
convergence (for smooth inputs); :func:`mecjax.rollout` runs its ``step``
inside ``jax.lax.scan``. ``u(c)`` returns the input at the stage time
``t + c dt`` (``c`` in ``[0, 1]``), so the input hold is the caller's choice.

* :data:`EULER`: explicit Euler, order 1.
* :data:`SEMI_IMPLICIT_EULER`: symplectic Euler (velocity first, then the
  positions with the new velocity), order 1.
* :data:`RK4`: the classical Runge-Kutta method, order 4.
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax


def _axpy(a, x, y):
    return jax.tree_util.tree_map(lambda xi, yi: yi + a * xi, x, y)


class Integrator(NamedTuple):
    """A fixed-step method: its ``name``, ``order`` of convergence, ``stages``
    (right-hand-side evaluations per step), ``step(system, t, q, v, dt, u)`` and
    ``nodes``, the distinct stage times ``c`` (in ``t + c dt``) at which it asks for the input."""

    name: str
    order: int
    step: Callable
    stages: int
    nodes: tuple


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


EULER = Integrator("euler", 1, _euler_step, 1, (0.0,))
SEMI_IMPLICIT_EULER = Integrator("semi_implicit_euler", 1, _semi_implicit_euler_step, 1, (0.0,))
RK4 = Integrator("rk4", 4, _rk4_step, 4, (0.0, 0.5, 1.0))

INTEGRATORS = {i.name: i for i in (EULER, SEMI_IMPLICIT_EULER, RK4)}


def get(method: str) -> Integrator:
    """The integrator named ``method``: ``"euler"``, ``"semi_implicit_euler"`` or ``"rk4"``.

    Args:
        method: the integrator's name.

    Returns:
        The :class:`Integrator` (``name``, ``order``, ``step``, ``stages``, ``nodes``).

    Raises:
        ValueError: for an unknown name.
    """
    try:
        return INTEGRATORS[method]
    except KeyError:
        raise ValueError(f"method must be one of {tuple(INTEGRATORS)}, got {method!r}") from None
