"""Adaptive-step integration of one robot to a final time: Dormand-Prince 5(4).

:func:`mecjax.rollout` takes fixed steps over ``jax.lax.scan`` and returns
the whole trajectory, which is what batches, gradients and identification
need. For one accurate final state (a reference solution, or a comparison
with SciPy's ``solve_ivp`` at a tolerance) an error-controlled step is
cheaper: the smooth friction sign (4.2) makes the wheels' speeds change
quickly only near their zero crossings, and a fixed step must be small
everywhere to be accurate there. :func:`solve` takes the steps of the
Dormand-Prince 5(4) pair (Hairer, Norsett & Wanner, *Solving Ordinary
Differential Equations I*, II.5, the method of SciPy's ``RK45``) inside a
``jax.lax.while_loop``, with the standard step-size controller (II.4).

The right-hand side is :func:`mecjax.core.vector_field`, the models'
coefficient form that the rollout integrates. The loop is a ``while_loop``: ``jax.jit``,
``jax.vmap`` (a batch runs until its slowest robot is done) and forward-mode
derivatives (``jax.jvp``, ``jax.jacfwd``) go through it; reverse mode
(``jax.grad``) does not, use :func:`mecjax.rollout` for that.

diffrax (``Dopri5`` or ``Tsit5`` with a ``PIDController``) integrates the
same :func:`~mecjax.core.vector_field` and adds reverse mode and dense
output, but was measured slower on the benchmark's equal-accuracy case (10 s,
one robot, float64, a shared 2-core CPU, so +-50 % noise; rtol 1e-10, 1e-8, 1e-6
in turn, atol rtol/100; median ms,
this solver / diffrax Dopri5 / Tsit5): paper model 21/15/16, 3.0/11.8/7.1,
4.0/6.2/7.3; rigid model 22/29/33, 5.6/7.7/9.5, 2.0/6.7/4.7, at similar
errors. So this solver stays; for gradients through an adaptive solve, call
``diffrax.diffeqsolve(diffrax.ODETerm(mecjax.core.vector_field), ...)``.
"""

from __future__ import annotations

import functools
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp

from . import controls
from .friction import DEFAULT_SLOPE
from .friction import resolve as resolve_sign
from .models import name_of
from .params import RobotParams, check_for_model
from .core import Args, vector_field
from .fixed_step import _check_positive, _check_state
from .state import State

# Dormand-Prince 5(4): nodes c, stage weights a, fifth-order weights b (FSAL: the
# seventh stage is the next step's first) and the error weights e = b - b_hat.
_C = (0.0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0, 1.0)
_A = (
    (),
    (1 / 5,),
    (3 / 40, 9 / 40),
    (44 / 45, -56 / 15, 32 / 9),
    (19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729),
    (9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656),
    (35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84),
)
_E = (71 / 57600, 0.0, -71 / 16695, 71 / 1920, -17253 / 339200, 22 / 525, -1 / 40)
_ORDER = 5  # of the error estimate's exponent: the step scales with err^(-1/5)
_SAFETY, _MIN_FACTOR, _MAX_FACTOR = 0.9, 0.2, 10.0


class Solution(NamedTuple):
    """What :func:`solve` returns.

    Attributes:
        state: :class:`~mecjax.State` at ``t`` (``t1`` when ``success``).
        t: the time reached [s].
        n_steps: accepted steps.
        n_rejected: rejected step attempts.
        success: whether ``t1`` was reached within ``max_steps`` attempts.
    """

    state: State
    t: jax.Array
    n_steps: jax.Array
    n_rejected: jax.Array
    success: jax.Array


def _tree_combination(y, h, ks, weights):
    """``y + h sum_j w_j k_j`` over pytrees (zero weights skipped)."""
    terms = [(w, k) for w, k in zip(weights, ks) if w != 0.0]

    def one(y_, *k_):
        return y_ + h * sum(w * kj for (w, _), kj in zip(terms, k_))

    return jax.tree_util.tree_map(one, y, *[k for _, k in terms])


def _error_norm(y0, y1, err, rtol, atol):
    """Hairer's RMS norm of ``err`` scaled by ``atol + rtol max(|y0|, |y1|)`` over all components."""
    leaves = zip(jax.tree_util.tree_leaves(y0), jax.tree_util.tree_leaves(y1), jax.tree_util.tree_leaves(err))
    total, count = 0.0, 0
    for a, b, e in leaves:
        scale = atol + rtol * jnp.maximum(jnp.abs(a), jnp.abs(b))
        total = total + jnp.sum((e / scale) ** 2)
        count += e.size
    return jnp.sqrt(total / count)


def solve(
    params: RobotParams,
    state0: State,
    torque: Callable,
    t1,
    *,
    model: str = "rigid",
    t0=0.0,
    rtol=1e-8,
    atol=1e-10,
    dt0=1e-3,
    max_steps: int = 1_000_000,
    sign: str = "smooth",
    slope=DEFAULT_SLOPE,
) -> Solution:
    """Integrate one robot from ``state0`` at ``t0`` to ``t1`` with error-controlled steps.

    Each step is accepted when the embedded error estimate, scaled per
    component by ``atol + rtol max(|y_old|, |y_new|)``, has an RMS norm of at
    most 1 (the criterion of SciPy's ``solve_ivp``); the next step is
    ``0.9 err^(-1/5)`` times this one, within a factor 0.2-10. The last step
    is shortened to end at ``t1`` exactly.

    Args:
        params: robot parameters (one robot; ``jax.vmap`` for a batch).
        state0: initial :class:`~mecjax.State` (``pose`` (3,), ``phi`` (4,), ``phi_dot`` (4,)).
        torque: ``tau(t) -> (4,)`` [N m], evaluated at the stage times (it should be
            smooth: a jump costs the controller many rejected steps): a function,
            or a :class:`~mecjax.controls.AbstractTimeControl` (its data traced:
            new values do not recompile).
        t1: final time [s], after ``t0``.
        model: ``"rigid"`` (the default) or ``"paper"``, or ``models.Rigid()`` / ``models.Paper()``.
        t0: initial time [s].
        rtol, atol: relative and absolute tolerances (positive).
        dt0: first step tried [s]; the controller corrects it.
        max_steps: the most step attempts (accepted or rejected).
        sign, slope: the friction sign, as in :func:`mecjax.rollout`.

    Returns:
        :class:`Solution`; check ``success`` (a loop that ran out of
        ``max_steps`` stops early, at ``t < t1``).

    Examples:
        >>> import jax.numpy as jnp, mecjax
        >>> from mecjax import adaptive
        >>> sol = adaptive.solve(mecjax.RobotParams.paper(), mecjax.State.zeros(),
        ...                      lambda t: jnp.full(4, 0.05), 1.0, rtol=1e-6, atol=1e-9)
        >>> bool(sol.success), float(sol.t)
        (True, 1.0)
    """
    model = name_of(model)
    check_for_model(params, model)
    sign, slope = resolve_sign(sign, slope)
    if not callable(torque):
        raise TypeError(f"torque must be a function tau(t) -> (4,), got {type(torque).__name__}")
    if _check_state(state0) != ():
        raise ValueError("solve integrates one robot: state0 must have pose (3,), phi (4,), phi_dot (4,); "
                         "use jax.vmap for a batch")
    for name, value in (("rtol", rtol), ("atol", atol), ("dt0", dt0)):
        _check_positive(value, name, "a positive number")
    if not isinstance(t1, jax.core.Tracer) and not isinstance(t0, jax.core.Tracer) and not float(t1) > float(t0):
        raise ValueError(f"t1 must be after t0, got t0={t0!r}, t1={t1!r}")
    if int(max_steps) != max_steps or max_steps < 1:
        raise ValueError(f"max_steps must be a positive integer, got {max_steps!r}")
    data, key = controls.split(torque)
    return _solve(params, state0, data, key, t0, t1, rtol, atol, dt0, model=model, max_steps=int(max_steps),
                  sign=sign, slope=slope)


@functools.partial(jax.jit, static_argnames=("torque_key", "model", "max_steps", "sign"))
def _solve(params, state0, torque_data, torque_key, t0, t1, rtol, atol, dt0, model, max_steps, sign, slope):
    torque = controls.join(torque_data, torque_key)
    dtype = jnp.result_type(state0.pose, state0.phi_dot)
    t0, t1, rtol, atol, dt0 = (jnp.asarray(x, dtype) for x in (t0, t1, rtol, atol, dt0))
    args = Args(params, torque, model=model, sign=sign, slope=slope)

    def f(t, y):
        return vector_field(t, y, args)

    y0 = State(*(jnp.asarray(x, dtype) for x in state0))

    def attempt(t, y, k1, h):
        ks = [k1]
        for i in range(1, 7):
            ks.append(f(t + _C[i] * h, _tree_combination(y, h, ks, _A[i])))
        y_new = _tree_combination(y, h, ks, _A[6])
        err = jax.tree_util.tree_map(lambda *k: h * sum(e * kj for e, kj in zip(_E, k) if e != 0.0), *ks)
        return y_new, ks[6], _error_norm(y, y_new, err, rtol, atol)

    def cond(c):
        t, _, _, _, n, _ = c
        return (t < t1) & (n < max_steps)

    def body(c):
        t, y, k1, h, n, n_rej = c
        h = jnp.minimum(h, t1 - t)
        y_new, k_new, err = attempt(t, y, k1, h)
        ok = err <= 1.0
        factor = jnp.clip(_SAFETY * jnp.where(err > 0, err, 1e-10) ** (-1.0 / _ORDER), _MIN_FACTOR, _MAX_FACTOR)
        factor = jnp.where(ok, factor, jnp.minimum(factor, 1.0))
        pick = lambda a, b: jax.tree_util.tree_map(lambda a_, b_: jnp.where(ok, a_, b_), a, b)
        t_next = jnp.where(ok, jnp.where(h >= t1 - t, t1, t + h), t)
        return t_next, pick(y_new, y), pick(k_new, k1), h * factor, n + 1, n_rej + jnp.where(ok, 0, 1)

    carry = (t0, y0, f(t0, y0), dt0, jnp.asarray(0), jnp.asarray(0))
    t, y, _, _, n, n_rej = jax.lax.while_loop(cond, body, carry)
    return Solution(y, t, n - n_rej, n_rej, t >= t1)
