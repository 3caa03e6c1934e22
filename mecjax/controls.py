"""What drives the wheels: controls as pytrees (equinox modules), passed to jit as data.

A control is an :class:`equinox.Module`: its array fields are traced data, so
:func:`mecjax.rollout` compiles once per control *class* (and per static
field, such as the function it wraps) and new parameter values of the same
shapes reuse that compilation. Three kinds:

* :class:`Samples`: torque samples at ``t0 + k dt`` with a hold (``"zoh"`` or
  ``"linear"``); the same as passing the ``(N, 4)`` array with ``hold=``.
* open loop, a function of time ``tau(t)``: :class:`TimeFunction`
  (``fn(t, params)`` with its parameters as a pytree), :class:`CubicSpline`,
  :class:`~mecjax.excitation.ExcitationTorques`, or a subclass of
  :class:`AbstractTimeControl` of your own;
* closed loop, a feedback policy ``u(t, state, params)``: :class:`Feedback`,
  :class:`LinearFeedback`, or a subclass of :class:`AbstractFeedback` with
  ``__call__(self, t, state)``.

A feedback control is evaluated either at the integrator's stage times
(``at="stages"``: the policy is part of the vector field, so RK4 keeps its
fourth order for a smooth policy) or once per step at the step's start and
held over the step (``at="step"``: what a digital controller running at the
integration step does; first order in ``dt`` with any method).

Examples:
    >>> import jax.numpy as jnp, mecjax
    >>> from mecjax import controls
    >>> def pd(t, state, gains):  # wheel-speed servo to 2 rad/s
    ...     return gains["kp"] * (2.0 - state.phi_dot)
    >>> u = controls.Feedback(pd, {"kp": jnp.asarray(0.3)})
    >>> traj = mecjax.rollout(mecjax.RobotParams.paper(), mecjax.State.zeros(), u, 1e-3, n_steps=100)
    >>> traj.phi_dot.shape
    (101, 4)
"""

from __future__ import annotations

import abc
import functools
from typing import Any, Callable

import equinox as eqx
import jax
import jax.numpy as jnp

HOLDS = ("zoh", "linear")
FEEDBACK_AT = ("stages", "step")

__all__ = [
    "AbstractControl",
    "AbstractFeedback",
    "AbstractTimeControl",
    "CubicSpline",
    "FEEDBACK_AT",
    "Feedback",
    "HOLDS",
    "LinearFeedback",
    "Samples",
    "TimeFunction",
    "evaluate",
    "join",
    "split",
]


class AbstractControl(eqx.Module):
    """Base class of every control (a pytree; array fields are data under ``jax.jit``)."""


class Samples(AbstractControl):
    """Torque samples [N m] at ``t0 + k dt`` (the rollout's ``dt`` and ``t0``) with a hold.

    Attributes:
        values: ``(N, 4)`` (shared by a batch) or ``(*batch, N, 4)`` [N m].
        hold: ``"zoh"`` (``tau_k`` over ``[t_k, t_k+1)``; ``N`` samples drive ``N``
            steps) or ``"linear"`` (interpolated; ``N - 1`` steps).
    """

    values: jax.Array
    hold: str = eqx.field(static=True, default="zoh")

    def __check_init__(self):
        if self.hold not in HOLDS:
            raise ValueError(f"Samples.hold must be one of {HOLDS}, got {self.hold!r}")


class AbstractTimeControl(AbstractControl):
    """An open-loop torque function of time: subclasses define ``__call__(self, t) -> (4,)`` [N m]."""

    @abc.abstractmethod
    def __call__(self, t):
        """Torques (4,) (or ``(*batch, 4)``, one per robot) [N m] at the scalar time ``t`` [s]."""


class TimeFunction(AbstractTimeControl):
    """``tau(t) = fn(t, params)`` [N m], or ``fn(t)`` when ``params`` is ``None``.

    ``fn`` is static (a new function compiles anew, the same function does not);
    ``params`` is any pytree of arrays, traced: new values never recompile.

    Attributes:
        fn: ``fn(t, params) -> (4,)`` [N m] (or ``fn(t)``).
        params: the function's parameters (a pytree of arrays), or ``None``.
    """

    fn: Callable = eqx.field(static=True)
    params: Any = None

    def __call__(self, t):
        return self.fn(t) if self.params is None else self.fn(t, self.params)


class CubicSpline(AbstractTimeControl):
    """A natural cubic spline through torque knots at ``t0 + k h`` [N m], held at the end knots outside.

    The second derivatives at the knots solve the natural spline's tridiagonal
    system (zero curvature at both ends); the knot values are traced, so an
    optimiser can move them without recompiling.

    Attributes:
        knots: ``(K, 4)`` torques at the knots [N m], ``K >= 2``.
        h: knot spacing [s].
        t0: time of the first knot [s].
    """

    knots: jax.Array
    h: jax.Array
    t0: jax.Array = 0.0

    def __init__(self, knots, h, t0=0.0):
        self.knots = jnp.asarray(knots)
        self.h = jnp.asarray(h, self.knots.dtype if jnp.issubdtype(self.knots.dtype, jnp.floating) else None)
        self.t0 = jnp.asarray(t0, self.h.dtype)
        if self.knots.ndim != 2 or self.knots.shape[0] < 2 or self.knots.shape[1] != 4:
            raise ValueError(f"CubicSpline.knots must have shape (K, 4) with K >= 2, got {self.knots.shape}")

    def _curvatures(self):
        y = self.knots
        k = y.shape[0]
        if k == 2:
            return jnp.zeros_like(y)
        # natural spline, uniform spacing: M_{i-1} + 4 M_i + M_{i+1} = 6 (y_{i-1} - 2 y_i + y_{i+1}) / h^2
        rhs = 6.0 * (y[:-2] - 2.0 * y[1:-1] + y[2:]) / self.h**2
        n = k - 2
        a = 4.0 * jnp.eye(n, dtype=y.dtype) + jnp.eye(n, k=1, dtype=y.dtype) + jnp.eye(n, k=-1, dtype=y.dtype)
        inner = jnp.linalg.solve(a, rhs)
        zero = jnp.zeros((1, 4), y.dtype)
        return jnp.concatenate([zero, inner, zero])

    def __call__(self, t):
        y, h = self.knots, self.h
        m = self._curvatures()
        s = jnp.clip((t - self.t0) / h, 0.0, y.shape[0] - 1)
        i = jnp.clip(jnp.floor(s).astype(jnp.int32), 0, y.shape[0] - 2)
        a = s - i  # in [0, 1]
        b = 1.0 - a
        return (b * y[i] + a * y[i + 1]
                + h**2 / 6.0 * ((b**3 - b) * m[i] + (a**3 - a) * m[i + 1]))


class AbstractFeedback(AbstractControl):
    """A feedback policy: subclasses define ``__call__(self, t, state) -> (4,)`` [N m] for one robot.

    ``state`` is a :class:`~mecjax.State` of one robot (``pose`` (3,), ``phi``
    (4,), ``phi_dot`` (4,)); a batched rollout maps the policy over its robots.
    A subclass may set a static field ``at`` (``"stages"``, the default, or
    ``"step"``; see the module).
    """

    @abc.abstractmethod
    def __call__(self, t, state):
        """Torques (4,) [N m] for one robot at time ``t`` [s] in ``state``."""


class Feedback(AbstractFeedback):
    """``u = fn(t, state, params)`` [N m]: a feedback policy with its parameters as a pytree.

    Attributes:
        fn: ``fn(t, state, params) -> (4,)`` [N m] (static: a new function compiles anew).
        params: the controller's parameters (a pytree of arrays; traced, differentiable).
        at: ``"stages"`` (evaluated at the integrator's stage times, the default)
            or ``"step"`` (at each step's start, held over the step).
    """

    fn: Callable = eqx.field(static=True)
    params: Any = None
    at: str = eqx.field(static=True, default="stages")

    def __check_init__(self):
        if self.at not in FEEDBACK_AT:
            raise ValueError(f"Feedback.at must be one of {FEEDBACK_AT}, got {self.at!r}")

    def __call__(self, t, state):
        return self.fn(t, state, self.params)


class LinearFeedback(AbstractFeedback):
    """Wheel-space linear feedback ``tau = tau_ff + K_p (phi_ref - phi) + K_d (phi_dot_ref - phi_dot)`` [N m].

    The references are functions of time (static), the gains are traced.

    Attributes:
        kp: proportional gain [N m/rad], scalar or (4,) per wheel.
        kd: derivative gain [N m s/rad], scalar or (4,).
        reference: ``reference(t) -> (phi_ref (4,), phi_dot_ref (4,))`` [rad, rad/s].
        feedforward: ``tau_ff`` (4,) [N m] (default 0).
        at: ``"stages"`` or ``"step"``.
    """

    kp: jax.Array
    kd: jax.Array
    reference: Callable = eqx.field(static=True)
    feedforward: jax.Array = 0.0
    at: str = eqx.field(static=True, default="stages")

    def __check_init__(self):
        if self.at not in FEEDBACK_AT:
            raise ValueError(f"LinearFeedback.at must be one of {FEEDBACK_AT}, got {self.at!r}")

    def __call__(self, t, state):
        phi_ref, phi_dot_ref = self.reference(t)
        return self.feedforward + self.kp * (phi_ref - state.phi) + self.kd * (phi_dot_ref - state.phi_dot)


def _is_data(x) -> bool:
    """Which leaves of a control are traced data: arrays and Python floats (not ints, bools or functions)."""
    return eqx.is_array(x) or (isinstance(x, (float, complex)) and not isinstance(x, bool))


def split(control):
    """A control (any pytree, or a plain function) as ``(data, key)`` for ``jax.jit``.

    ``data`` (a list of arrays) is what a jitted function should take as
    arguments; ``key`` (hashable: the tree's structure with its static fields,
    and the leaves that are not data, such as functions) is what it should take
    as a static argument. :func:`join` puts them back together.

    Args:
        control: any pytree or callable.

    Returns:
        ``(data, key)``.
    """
    leaves, treedef = jax.tree_util.tree_flatten(control)
    is_data = tuple(_is_data(x) for x in leaves)
    data = [x for x, d in zip(leaves, is_data) if d]
    rest = tuple(None if d else x for x, d in zip(leaves, is_data))
    return data, (treedef, is_data, rest)


def join(data, key):
    """The control of :func:`split`'s ``(data, key)``."""
    treedef, is_data, rest = key
    it = iter(data)
    return jax.tree_util.tree_unflatten(treedef, [next(it) if d else x for d, x in zip(is_data, rest)])


def evaluate(control, t):
    """An open-loop control (a function of time) at the times ``t``, jitted with its data traced.

    Args:
        control: ``tau(t) -> (4,)`` (an :class:`AbstractTimeControl` or any function of time).
        t: (M,) times [s].

    Returns:
        (M, 4) torques [N m].
    """
    data, key = split(control)
    return _evaluate(data, jnp.asarray(t), key)


@functools.partial(jax.jit, static_argnums=2)
def _evaluate(data, t, key):
    return jax.vmap(join(data, key))(t)
