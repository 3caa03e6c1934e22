"""Fixed-step time integration of either model over ``jax.lax.scan``: :func:`rollout` (``mecjax.rollout``).

One robot or a batch: ``params`` and ``state0`` may carry leading batch axes
(a batched pytree), and the result is what ``jax.vmap`` of the one-robot
call returns. Inside, the state is held component-first (the pose, wheel
and rotation components lead, the batch axes trail), so each component of
a batch is one contiguous array and a step is a few fused elementwise loops
over the batch. The heading's rotation ``(cos beta, sin beta)`` is carried
as a state of its own (``d/dt (cos, sin) = beta_dot (-sin, cos)``), so RK4
calls no ``sin``/``cos`` in its loop; one-stage methods take it from
``beta`` once a step.
"""

from __future__ import annotations

import functools
import math
import warnings
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import actuators, controls, integrators, kinematics
from ._components import unstack
from .friction import DEFAULT_SLOPE
from .friction import resolve as resolve_sign
from .models import MODULES, name_of
from .losses import LOSS_FIELDS
from .params import EXTRA_FIELDS, FIELDS, RobotParams, check_for_model, with_losses
from .state import State, Trajectory

HOLDS = controls.HOLDS


class _System(NamedTuple):
    """Either model as a second-order system, component-first (batch axes trailing):
    ``q = (pose (3, ...), phi (4, ...))`` and ``v = phi_dot (4, ...)``, or, with
    ``carry_rotation``, ``q = (pose, rotation (2, ...) = [cos beta, sin beta], phi)``
    (for multi-stage methods: no ``sin``/``cos`` at their stages)."""

    coefficients: tuple
    wheel_acceleration: Callable
    sign: str
    slope: object
    carry_rotation: bool
    feedback: Callable | None = None
    """``feedback(t, pose, phi, phi_dot) -> tau``, component-first, for a closed loop: then
    ``vdot`` is called with ``tau=None`` at the stages where the policy is evaluated."""
    actuator: Callable | None = None
    """``actuator(u, phi_dot) -> tau``, component-first: the per-step samples' input ``u`` (held
    over the step) through an actuator evaluated at each stage's wheel speeds."""

    def qdot(self, q, v):
        v_body = kinematics.body_velocity(self.coefficients.k, self.coefficients.k_beta, v, self.coefficients.k_y)
        if not self.carry_rotation:
            pose, _ = q
            return kinematics.body_to_world(unstack(pose)[2], v_body), v
        _, rotation, _ = q
        c, s = unstack(rotation)
        beta_dot = unstack(v_body)[2]
        return kinematics.rotate_to_world(c, s, v_body), jnp.stack([-s * beta_dot, c * beta_dot]), v

    def vdot(self, t, q, v, tau):
        if tau is None:
            tau = self.feedback(t, q[0], q[-1], v)
        elif self.actuator is not None:
            tau = self.actuator(tau, v)
        return self.wheel_acceleration(self.coefficients, v, tau, self.sign, self.slope)


def _batch_of_params(params):
    """The batch shape of ``params``: every field has shape ``()`` or one common shape
    (the losses' fields: ``(k,)`` or that shape then ``k``)."""
    batch = ()
    shapes = [(name, tuple(np.shape(getattr(params, name)))) for name in FIELDS + EXTRA_FIELDS]
    if params.losses is not None:
        shapes += [(f"losses.{name}", tuple(np.shape(getattr(params.losses, name)))[:-1]) for name in LOSS_FIELDS]
    for name, shape in shapes:
        if shape and batch and shape != batch:
            raise ValueError(
                f"RobotParams fields must all have one batch shape (or be scalars): {name} has shape {shape}, "
                f"other fields {batch}"
            )
        batch = batch or shape
    return batch


def _broadcast_params(params, batch):
    """``params`` with every field broadcast to ``batch`` (the losses' to ``(*batch, k)``)."""
    out = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, batch), with_losses(params, None))
    if params.losses is None:
        return out
    losses = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, batch + jnp.shape(x)[-1:]), params.losses)
    return with_losses(out, losses)


def _join(batch, other, what):
    if other and batch and other != batch:
        raise ValueError(f"{what} has batch shape {other}, but the robots' batch shape is {batch}")
    return batch or other


def _check_array_input(torques, hold, batch, name="torques", unit=" [N m]"):
    shape = np.shape(torques)
    if len(shape) < 2 or shape[-1] != 4 or (len(shape) > 2 and tuple(shape[:-2]) != batch):
        expected = "(N, 4)" + (f" or {batch + ('N', 4)} (one history per robot)".replace("'", "") if batch else "")
        raise ValueError(f"{name} must have shape {expected}{unit}, got {shape}")
    need = 2 if hold == "linear" else 1
    if shape[-2] < need:
        raise ValueError(f"{name} needs at least {need} row(s) for hold={hold!r}, got {shape[-2]}")
    _check_finite_array(torques, name, ("wheel 1", "wheel 2", "wheel 3", "wheel 4"), inner_axes=1)


_STATE_COLUMNS = {"pose": ("x", "y", "beta"), "phi": ("phi1", "phi2", "phi3", "phi4"),
                  "phi_dot": ("phi_dot1", "phi_dot2", "phi_dot3", "phi_dot4")}


def _check_state(state0):
    """The batch shape of ``state0`` (the leading axes of ``pose``, shared by ``phi`` and ``phi_dot``);
    concrete values must be finite numbers (traced values are not checked)."""
    if not isinstance(state0, State):
        raise TypeError(f"state0 must be a mecjax.State, got {type(state0).__name__}")
    pose_shape = tuple(np.shape(state0.pose))
    if not pose_shape or pose_shape[-1] != 3:
        raise ValueError(f"state0.pose must have shape (3,) (or (*batch, 3) for a batch), got {pose_shape}")
    batch = pose_shape[:-1]
    for name, n in (("phi", 4), ("phi_dot", 4)):
        shape = tuple(np.shape(getattr(state0, name)))
        if shape != batch + (n,):
            raise ValueError(
                f"state0.{name} must have shape {batch + (n,)} (state0.pose's batch shape {batch}, then {n}), "
                f"got {shape}"
            )
    for name in ("pose", "phi", "phi_dot"):
        _check_finite_array(getattr(state0, name), f"state0.{name}", _STATE_COLUMNS[name])
    return batch


def _check_finite_array(x, name, columns, inner_axes=0):
    """A concrete ``x`` of shape ``(*batch, *inner, k)`` (``inner_axes`` axes, e.g. time)
    must hold finite real numbers: else a ``TypeError`` (not numbers) or a ``ValueError``
    giving the element's index and naming the robot and the column."""
    if isinstance(x, jax.core.Tracer):
        return
    try:
        arr = np.asarray(x)  # a few microseconds; an eager jnp.isfinite(x).all() costs 150 us
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be an array of numbers: {exc}") from None
    if arr.dtype.kind not in "iuf" and not np.issubdtype(arr.dtype, np.floating):  # (bfloat16 is kind "V")
        raise TypeError(f"{name} must hold real numbers, got dtype {arr.dtype}")
    if arr.dtype.kind in "iu" or np.isfinite(arr).all():
        return
    where = tuple(int(i) for i in np.argwhere(~np.isfinite(arr))[0])
    raise ValueError(f"{name} must be finite: {_element(name, where, columns[where[-1]], arr.ndim - 1 - inner_axes)} is "
                     f"{float(arr[where])}")


def _element(name, where, column, n_batch):
    """``name[i, j] (robot (i,), column)``: a numpy index (from 0) with what it names."""
    robot = f"robot {where[:n_batch]}, " if n_batch else ""
    return f"{name}[{', '.join(map(str, where))}] ({robot}{column})"


def _show(value) -> str:
    """``value`` for a message: a scalar as a plain number (``0.2``, not ``np.float64(0.2)``)."""
    if hasattr(value, "shape") and np.ndim(value) == 0 and hasattr(value, "item"):
        return repr(value.item())
    if hasattr(value, "shape") and np.ndim(value):
        return f"an array of shape {tuple(np.shape(value))}"
    return repr(value)


def _check_positive(value, name, expected="a positive finite number"):
    """A concrete ``value`` must be a finite scalar above 0 (traced values are not checked):
    a ``TypeError`` if it is no real number at all (a string, a bool, None), else a ``ValueError``."""
    if type(value) is float and math.isfinite(value) and value > 0:  # the common case, in 0.1 us
        return
    if isinstance(value, jax.core.Tracer):
        return
    if isinstance(value, (bool, np.bool_, str, bytes)) or not (
        isinstance(value, (int, float)) or np.issubdtype(getattr(value, "dtype", np.dtype(object)), np.number)
    ):
        raise TypeError(f"{name} must be {expected}, got {type(value).__name__} {_show(value)}")
    if np.iscomplexobj(value):
        raise TypeError(f"{name} must be {expected}, got the complex number {_show(value)}")
    if np.ndim(value) != 0 or not np.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be {expected}, got {_show(value)}")


def _check_dt(dt):
    _check_positive(dt, "dt", "a positive finite number of seconds")


STABILITY_LIMITS = {"euler": 2.0, "semi_implicit_euler": 2.0, "rk4": 2.78}
"""``dt |lambda|`` up to which each method is stable for a linear damper ``v' = -lambda v``
(where its stability region meets the negative real axis; RK4's is 2.785)."""


class StepSizeWarning(UserWarning):
    """A rollout's ``dt`` exceeds the stability bound of :func:`stable_dt`: the smooth friction
    near zero wheel speed makes the explicit step unstable (see ``docs/faq.md``,
    "Choosing the sign-function slope")."""


def stable_dt(params: RobotParams, model: str = "rigid", method: str = "rk4", slope=DEFAULT_SLOPE) -> float:
    """The largest step [s] at which ``method`` is stable near zero wheel speed (smooth sign).

    Near ``phi_dot = 0`` the smooth sign makes the rolling friction a damper of
    ``N f slope / 2`` [N m s/rad] per wheel (``N = m_pc g / 4``), whose fastest mode decays at

    * ``model="paper"``: ``|lambda| = N f slope / (2 I_k)`` (the wheels counter-rotating
      along ``n = [1, 1, -1, -1]``, whose inertia is only ``I_k``);
    * ``model="rigid"``: ``|lambda| = max(2 N f slope / (rho^2 m_e), 2 N f slope L^2 / (rho^2 I_e))``
      with ``m_e = m_pc + 4 I_k / rho^2``, ``I_e = I_pc + 4 I_k L^2 / rho^2``, ``rho = R + r``,
      ``L = s_x + s_y``;

    and an explicit method is stable while ``dt |lambda|`` stays below
    :data:`STABILITY_LIMITS` (2 for Euler and semi-implicit Euler, 2.78 for RK4).
    With losses (``params.losses``, :mod:`mecjax.losses`) the damper is the
    matrix ``K = diag((N f + tau_c) slope / 2 + b) + J_od^T D J_od`` of the wheel
    speeds and ``|lambda|`` the largest eigenvalue of ``M^-1 K`` (paper) or of
    ``M_V^-1 J^T K J`` (rigid), which reduces to the formulas above.
    :func:`rollout` warns (:class:`StepSizeWarning`) above this bound. Stay
    well inside it (a factor of 5) for accuracy. Without friction (``f = 0``)
    or with ``slope = 0`` the bound is infinite.

    Args:
        params: concrete :class:`~mecjax.RobotParams`, one robot or a batch
            (then the smallest bound of the batch).
        model: ``"rigid"`` (the default) or ``"paper"``.
        method: ``"rk4"``, ``"semi_implicit_euler"`` or ``"euler"``.
        slope: slope of the smooth sign [s/rad] (paper: 10).

    Returns:
        The bound [s] (``inf`` without friction damping).

    Examples:
        >>> import mecjax
        >>> from mecjax.fixed_step import stable_dt
        >>> round(stable_dt(mecjax.RobotParams.paper(), "paper", "rk4"), 4)
        0.0157
    """
    model = name_of(model)
    check_for_model(params, model)
    name = integrators.get(method).name
    if name not in STABILITY_LIMITS:
        raise ValueError(f"stable_dt knows the stability limits of {tuple(STABILITY_LIMITS)}, not of {name!r}")
    lam = _friction_rate(params, model, slope)
    return math.inf if lam == 0 else STABILITY_LIMITS[name] / lam


def _friction_rate(params, model, slope) -> float:
    """The largest ``|lambda|`` [1/s] of the friction damper at zero wheel speed (see :func:`stable_dt`)."""
    if params.losses is not None:
        return _loss_rate(params, model, slope)
    raw = [getattr(params, name) for name in FIELDS]
    if all(getattr(x, "ndim", 0) == 0 for x in raw):  # one robot: plain floats (numpy scalars cost 100 us here)
        R, r, s_x, s_y, m_p, m_k, I_k, I_pzp, I_kzp, f, g = map(float, raw)
        maximum = max
    else:
        R, r, s_x, s_y, m_p, m_k, I_k, I_pzp, I_kzp, f, g = (np.asarray(x, dtype=np.float64) for x in raw)
        maximum = np.maximum
    rho, L = R + r, s_x + s_y
    m_pc = m_p + 4.0 * m_k
    damping = m_pc * g / 4.0 * f * abs(float(slope))  # N f slope [N m s/rad]
    if model == "paper":
        lam = damping / (2.0 * I_k)
    else:
        m_e = m_pc + 4.0 * I_k / rho**2
        I_e = I_pzp + 4.0 * I_kzp + 4.0 * I_k * L**2 / rho**2
        lam = maximum(2.0 * damping / (rho**2 * m_e), 2.0 * damping * L**2 / (rho**2 * I_e))
    return float(np.max(lam)) if maximum is np.maximum else lam


def _loss_rate(params, model, slope) -> float:
    """:func:`_friction_rate` with the losses (:mod:`mecjax.losses`): the largest eigenvalue of
    ``M^-1 K`` with the damping ``K = diag((N f + tau_c) slope / 2 + b) + J_od^T D J_od`` of the
    wheel speeds (paper), or of ``M_V^-1 J^T K J`` in the body velocity (rigid)."""
    from . import models

    batch = _batch_of_params(params)
    flat = jax.tree_util.tree_map(lambda x: np.asarray(x, np.float64).reshape((-1,) + np.shape(x)[len(batch):]),
                                  _broadcast_params(params, batch))
    worst = 0.0
    for i in range(math.prod(batch)):
        p = jax.tree_util.tree_map(lambda x: np.asarray(x[i]), flat)
        c = (float(p.N) * float(p.f) + np.asarray(p.losses.tau_c)) * abs(float(slope)) / 2.0 + np.asarray(p.losses.b)
        J, J_od = np.asarray(kinematics.J(p)), np.asarray(kinematics.J_od(p))
        K = np.diag(c) + J_od.T @ np.diag(np.asarray(p.losses.d)) @ J_od
        if model == "paper":
            M = np.asarray(models.paper.mass_matrix(p))
        else:
            M, K = np.asarray(models.rigid.mass_matrix(p)), J.T @ K @ J
        worst = max(worst, float(np.max(np.abs(np.linalg.eigvals(np.linalg.solve(M, K))))))
    return worst


def _warn_if_unstable(params, model, method, dt, sign, slope):
    """Warn when a concrete ``dt`` exceeds :func:`stable_dt` (smooth sign, concrete parameters)."""
    if sign != "smooth" or np.ndim(slope) != 0 or any(
            isinstance(x, jax.core.Tracer) for x in (dt, slope, *jax.tree_util.tree_leaves(params))):
        return
    limit = STABILITY_LIMITS.get(method)
    if limit is None:  # an integrator of the user's own: its stability region is not known here
        return
    lam = _friction_rate(params, model, slope)
    if float(dt) * lam > limit:
        warnings.warn(
            f"dt = {float(dt):g} s is above the stability bound {limit / lam:.3g} s of method {method!r} for the "
            f"{model} model's rolling friction with slope {float(slope):g} s/rad (dt |lambda| = {float(dt) * lam:.3g} "
            f"> {limit:g}): the rollout may oscillate or diverge near zero wheel speed. Use dt <= {limit / lam:.3g} s "
            "(a fifth of it for accuracy), a smaller slope, or mecjax.adaptive; see docs/faq.md, "
            "'Choosing the sign-function slope'",
            StepSizeWarning,
            stacklevel=3,
        )


def rollout(
    params: RobotParams,
    state0: State,
    torques,
    dt,
    *,
    model: str = "rigid",
    method: str = "rk4",
    hold: str = "zoh",
    t0=0.0,
    n_steps: int | None = None,
    sign: str = "smooth",
    slope=DEFAULT_SLOPE,
    checkpoint_every: int | None = 1,
    save_every: int = 1,
    batch_tile: int | str | None = "auto",
) -> Trajectory:
    """Simulate one robot, or a batch of robots, from ``state0`` under the given wheel torques.

    A batch is a batched pytree: give ``params`` fields (and/or ``state0``
    arrays) a leading batch shape ``batch`` and the result is exactly what
    ``jax.vmap`` of the one-robot call returns, computed with the batch
    contiguous in memory (several times faster than ``vmap`` on CPU; see
    ``docs/performance.md``). Fields or states without the batch axes are
    shared by all robots. ``jax.vmap`` over this function works as well.

    Args:
        params: :class:`~mecjax.RobotParams`, scalar fields for one robot or
            fields of shape ``batch`` (any field may stay scalar).
        state0: initial :class:`~mecjax.State`: ``pose`` (3,), ``phi`` (4,),
            ``phi_dot`` (4,), or all three with the leading shape ``batch``.
        torques: the control (see :mod:`mecjax.controls`), one of:
            torque samples [N m] taken at ``t0 + k dt``, ``(N, 4)`` (shared by
            the batch) or ``(*batch, N, 4)`` (one history per robot), as an
            array with ``hold=`` or as :class:`~mecjax.controls.Samples`;
            a function of time ``tau(t) -> (4,)`` or ``(*batch, 4)`` evaluated
            at the integrator's stage times (a plain function, or a pytree
            control such as :class:`~mecjax.controls.TimeFunction`,
            :class:`~mecjax.controls.CubicSpline` or a Fourier excitation's
            torques); or a feedback policy
            (:class:`~mecjax.controls.AbstractFeedback`, e.g.
            :class:`~mecjax.controls.Feedback` of ``u(t, state, params)``),
            evaluated for each robot at the integrator's stage times
            (``at="stages"``: RK4 stays fourth order) or once per step and
            held (``at="step"``: first order); or an actuator driven by held
            samples, ``actuators.drive(actuator, controls.Samples(u, hold))``:
            the input ``u`` (``(N, 4)``, one row per step, in the actuator's
            units) held over each step like torque samples, the actuator (e.g.
            a DC motor's back-EMF) evaluated at the stage times' wheel speeds,
            so an input switching on a step boundary switches exactly there.
            For a function or a policy ``n_steps`` is required. A control's arrays are traced: new values
            of the same shapes never recompile; a new function or class
            compiles once.
        dt: step [s].
        model: ``"rigid"`` (rigid-body model, the default) or ``"paper"`` (eqs. 3.26-3.30),
            or ``models.Rigid()`` / ``models.Paper()``.
        method: ``"rk4"`` (order 4), ``"semi_implicit_euler"`` or ``"euler"`` (order 1), or an
            integrator object (``integrators.RK4()``, or a subclass of ``integrators.AbstractIntegrator``).
        hold: how an array of samples is held between samples:
            ``"zoh"`` (zero-order hold: ``tau_k`` over ``[t_k, t_k+1)``, what a
            motor controller applies and what logs record; ``N`` samples give
            ``N`` steps), or ``"linear"`` (interpolation between ``tau_k`` and
            ``tau_k+1``; ``N`` samples give ``N - 1`` steps). With a smooth torque
            history, ``"zoh"`` limits any method to first order, ``"linear"`` to
            second; a function keeps RK4 at fourth order. Ignored for a function.
        t0: initial time [s].
        n_steps: number of steps, for a torque function.
        sign: ``"smooth"`` (4.2) or ``"exact"`` sign in the rolling friction, or a sign law
            (``friction.SmoothSign(slope)``, ``friction.ExactSign()`` or a ``friction.AbstractSign``).
        slope: slope of the smooth sign [s/rad].
        checkpoint_every: what reverse mode keeps of the loop (``jax.checkpoint``):
            the state every ``checkpoint_every`` steps, recomputing the steps in
            between, so its memory grows with ``n / checkpoint_every +
            checkpoint_every`` states. The default, ``1``, keeps each step's
            state and recomputes the step's intermediates: on CPU this is also
            the fastest gradient (3-4x the forward rollout; ``None``, which
            stores every intermediate of every step, takes 9-11x and several
            times the memory; see ``docs/performance.md``). Larger values trade
            one more forward pass for memory, for very long rollouts.
            Forward-mode derivatives and plain evaluation are unaffected.
        save_every: keep every ``save_every``-th state only (it must divide
            the number of steps ``n``); ``save_every=n`` keeps the initial and
            the final state, so a large batch does not materialise its
            trajectories. The integration itself is unchanged.
        batch_tile: for a batch larger than this many robots, integrate it
            tile by tile (each tile keeps its state in cache; the results are
            identical). ``"auto"``: :data:`DEFAULT_BATCH_TILE` on the CPU backend,
            no tiling on an accelerator, which runs the whole batch at once;
            ``None``: never tile. A torque function returning one torque per
            robot is never tiled.

    Returns:
        :class:`~mecjax.Trajectory` with ``n // save_every + 1`` samples (the
        initial state first; ``n + 1`` by default) at ``t0 + j save_every dt``;
        for a batch every field has the leading shape ``batch`` (``pose``
        ``(*batch, n + 1, 3)``, ``t`` ``(*batch, n + 1)``).

    Raises:
        TypeError: ``params`` is not a :class:`~mecjax.RobotParams`, ``state0``
            not a :class:`~mecjax.State`, or ``dt``, ``state0`` or ``torques``
            hold no real numbers (text, ``None``, a bool).
        ValueError: a bad shape, option or value, e.g. a non-finite torque or
            state (the message gives its index and names the wheel or column)
            or a ``dt`` that is not positive. Traced values (under ``jit``,
            ``vmap``, ``grad``) are not checked.

    Warns:
        StepSizeWarning: a concrete ``dt`` above :func:`stable_dt`, the
            stability bound of the smooth friction (``sign="smooth"``).

    Examples:
        >>> import jax.numpy as jnp, mecjax
        >>> p = mecjax.RobotParams.paper()
        >>> tau = jnp.full((1000, 4), 0.05)
        >>> traj = mecjax.rollout(p, mecjax.State.zeros(), tau, 1e-3)
        >>> traj.pose.shape
        (1001, 3)
        >>> robots = mecjax.params.broadcast(p, 8).replace(m_p=jnp.linspace(8.0, 12.0, 8))
        >>> mecjax.rollout(robots, mecjax.State.zeros(), tau, 1e-3).pose.shape
        (8, 1001, 3)
    """
    integrator = integrators.get(method)
    model = name_of(model)
    check_for_model(params, model)
    sign, slope = resolve_sign(sign, slope)
    batch = _join(_batch_of_params(params), _check_state(state0), "state0")
    _check_dt(dt)
    _warn_if_unstable(params, model, integrator.name, dt, sign, slope)
    if checkpoint_every is not None and (int(checkpoint_every) != checkpoint_every or checkpoint_every < 1):
        raise ValueError(f"checkpoint_every must be a positive integer, got {checkpoint_every!r}")
    if int(save_every) != save_every or save_every < 1:
        raise ValueError(f"save_every must be a positive integer, got {save_every!r}")
    save_every = int(save_every)
    # Weakly typed numbers (Python floats) become arrays of the state's float dtype, so that
    # robots, controls, dt and t0 given as floats or as arrays share one compilation.
    dtype = _float_dtype(state0)
    params, dt, t0, slope = _strong((params, dt, t0, slope), dtype)
    if isinstance(torques, controls.Samples):
        torques, hold = torques.values, torques.hold
    if isinstance(torques, actuators.Driven) and isinstance(torques.control, controls.Samples):
        return _rollout_driven(params, state0, torques, dt, t0, n_steps, model, integrator, sign, slope,
                               checkpoint_every, save_every, batch, batch_tile, dtype)
    if isinstance(torques, controls.AbstractFeedback):
        if n_steps is None or int(n_steps) != n_steps or n_steps < 1:
            raise ValueError("n_steps (a positive integer) is required for a feedback control")
        _check_save_every(save_every, int(n_steps))
        _check_feedback(torques, state0)
        if getattr(torques, "at", "stages") not in controls.FEEDBACK_AT:
            raise ValueError(f"the feedback control's 'at' must be one of {controls.FEEDBACK_AT}, got {torques.at!r}")
        dynamic, static = controls.split(torques)
        dynamic = _strong(dynamic, dtype)
        return _rollout_feedback(
            params, state0, dt, t0, dynamic, static, int(n_steps), model, integrator, sign, slope,
            checkpoint_every, save_every, batch, _check_batch_tile(batch_tile),
        )
    if callable(torques):
        if n_steps is None or int(n_steps) != n_steps or n_steps < 1:
            raise ValueError("n_steps (a positive integer) is required when torques is a function")
        _check_save_every(save_every, int(n_steps))
        try:
            out = jax.eval_shape(torques, jnp.asarray(t0, jnp.result_type(state0.pose)))
        except TypeError as e:
            if "positional argument" not in str(e):
                raise
            raise TypeError(
                f"the torque function must take the time alone, tau(t) ({e}); for feedback u(t, state, params) "
                "pass mecjax.controls.Feedback(fn, params)"
            ) from e
        shape = tuple(getattr(out, "shape", ()))
        if not shape or shape[-1] != 4 or (len(shape) > 1 and (not batch or shape[:-1] != batch)):
            expected = "(4,)" + (f" or {batch + (4,)}" if batch else "")
            raise ValueError(f"the torque function must return shape {expected} [N m], got {shape}")
        per_robot = len(shape) > 1
        if per_robot:
            batch_tile = None  # per-robot torques from a function cannot be cut into tiles
        dynamic, static = controls.split(torques)
        dynamic = _strong(dynamic, dtype)
        return _rollout_function(
            params, state0, dt, t0, dynamic, static, int(n_steps), model, integrator, sign, slope, checkpoint_every,
            save_every, batch, _check_batch_tile(batch_tile), per_robot,
        )
    if hold not in HOLDS:
        raise ValueError(f"hold must be one of {HOLDS}, got {hold!r}")
    _check_array_input(torques, hold, batch)
    _check_save_every(save_every, np.shape(torques)[-2] - (1 if hold == "linear" else 0))
    return _rollout_samples(
        params, state0, jnp.asarray(torques), dt, t0, model, integrator, hold, sign, slope, checkpoint_every,
        save_every, batch, _check_batch_tile(batch_tile),
    )


def _rollout_driven(params, state0, driven, dt, t0, n_steps, model, integrator, sign, slope, checkpoint_every,
                    save_every, batch, batch_tile, dtype):
    """:func:`rollout` of an actuator driven by samples (``actuators.drive(actuator, controls.Samples(u))``)."""
    values, hold = driven.control.values, driven.control.hold
    _check_array_input(values, hold, batch, "the actuator's input samples (controls.Samples.values)", "")
    n = np.shape(values)[-2] - (1 if hold == "linear" else 0)
    if n_steps is not None and n_steps != n:
        raise ValueError(f"n_steps = {n_steps!r}, but the actuator's {np.shape(values)[-2]} input samples with "
                         f"hold={hold!r} drive {n} steps (leave n_steps out)")
    _check_save_every(save_every, n)
    dynamic, static = controls.split(driven.actuator)
    return _rollout_driven_samples(
        params, state0, jnp.asarray(values, dtype), dt, t0, _strong(dynamic, dtype), static, model, integrator, hold,
        sign, slope, checkpoint_every, save_every, batch, _check_batch_tile(batch_tile),
    )


def _component_first_actuator(actuator, batch):
    """``actuator.torque(u, phi_dot)`` of one robot on component-first ``(4, *batch)`` arrays
    (``u`` may have size-1 batch axes: samples shared by the batch)."""
    if not batch:
        return lambda u, phi_dot: jnp.asarray(actuator.torque(u, phi_dot), phi_dot.dtype)
    size = math.prod(batch)

    def f(u, phi_dot):
        u = jnp.broadcast_to(u, phi_dot.shape).reshape((4, size))
        out = jax.vmap(actuator.torque, in_axes=-1, out_axes=-1)(u, phi_dot.reshape((4, size)))
        return jnp.asarray(out, phi_dot.dtype).reshape((4,) + batch)

    return f


def _float_dtype(state0):
    dtype = jnp.result_type(state0.pose, state0.phi_dot)
    return dtype if jnp.issubdtype(dtype, jnp.floating) else jnp.result_type(float)


def _strong(tree, dtype):
    """``tree`` with its weakly typed leaves (Python numbers) as arrays of ``dtype``."""
    def strong(x):
        weak = isinstance(x, (int, float)) and not isinstance(x, bool) or getattr(x, "weak_type", False)
        return jnp.asarray(x, dtype) if weak else x

    return jax.tree_util.tree_map(strong, tree)


def _check_feedback(policy, state0):
    """The policy must return (4,) torques [N m] for one robot's state."""
    dtype = jnp.result_type(state0.pose, state0.phi_dot)
    one = State(jnp.zeros(3, dtype), jnp.zeros(4, dtype), jnp.zeros(4, dtype))
    out = jax.eval_shape(policy, jnp.zeros((), dtype), one)
    shape = tuple(getattr(out, "shape", ()))
    if shape != (4,):
        raise ValueError(
            f"the feedback policy must return shape (4,) [N m] for one robot's state "
            f"(a batched rollout maps it over the robots), got {shape}"
        )


def _component_first_policy(policy, batch):
    """``policy(t, State) -> (4,)`` of one robot as ``f(t, pose, phi, phi_dot) -> (4, *batch)``
    on component-first states (mapped over the trailing batch axes)."""
    if not batch:
        return lambda t, pose, phi, phi_dot: jnp.asarray(policy(t, State(pose, phi, phi_dot)), phi_dot.dtype)
    size = math.prod(batch)

    def f(t, pose, phi, phi_dot):
        flat = [x.reshape(x.shape[:1] + (size,)) for x in (pose, phi, phi_dot)]
        out = jax.vmap(lambda p, a, w: policy(t, State(p, a, w)), in_axes=-1, out_axes=-1)(*flat)
        return jnp.asarray(out, phi_dot.dtype).reshape((4,) + batch)

    return f


def _check_batch_tile(batch_tile):
    if batch_tile is None or batch_tile == "auto":
        return batch_tile
    if isinstance(batch_tile, bool) or int(batch_tile) != batch_tile or batch_tile < 1:
        raise ValueError(f"batch_tile must be a positive integer, 'auto' or None, got {batch_tile!r}")
    return int(batch_tile)


def _check_save_every(save_every, n):
    if n % save_every:
        raise ValueError(f"save_every must divide the number of steps n = {n}, got {save_every}")


def _scan(step, carry, xs, checkpoint_every):
    """``lax.scan`` of ``step``, optionally checkpointed in chunks (nested scans)."""
    if checkpoint_every is None:
        return jax.lax.scan(step, carry, xs)
    n = jax.tree_util.tree_leaves(xs)[0].shape[0]
    k = min(checkpoint_every, n)
    n_chunks, rest = divmod(n, k)
    head = jax.tree_util.tree_map(lambda x: x[: n_chunks * k].reshape((n_chunks, k) + x.shape[1:]), xs)

    @jax.checkpoint
    def chunk(c, xs_chunk):
        return jax.lax.scan(step, c, xs_chunk)

    carry, ys = jax.lax.scan(chunk, carry, head)
    ys = jax.tree_util.tree_map(lambda y: y.reshape((n_chunks * k,) + y.shape[2:]), ys)
    if rest:
        tail = jax.tree_util.tree_map(lambda x: x[n_chunks * k :], xs)
        carry, ys_tail = jax.lax.scan(step, carry, tail)
        ys = jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a, b]), ys, ys_tail)
    return carry, ys


def _scan_saving_every(step, carry, xs, save_every, checkpoint_every, observe):
    """Scan ``step`` over blocks of ``save_every`` steps, keeping ``observe`` of each block's last carry.

    Checkpointing acts across blocks (``checkpoint_every // save_every`` blocks
    per chunk) when ``checkpoint_every >= save_every``, else inside each block.
    """
    n = jax.tree_util.tree_leaves(xs)[0].shape[0]
    blocks = jax.tree_util.tree_map(lambda x: x.reshape((n // save_every, save_every) + x.shape[1:]), xs)
    inner = checkpoint_every if checkpoint_every is not None and checkpoint_every < save_every else None
    outer = None if checkpoint_every is None or inner is not None else checkpoint_every // save_every

    def no_output(c, x):
        return step(c, x)[0], None

    def block(c, xb):
        c, _ = _scan(no_output, c, xb, inner)
        return c, observe(c)

    return _scan(block, carry, blocks, outer)


def _component_first(x, batch, n_lead=0):
    """``(*lead, *batch_or_none, k)`` -> ``(*lead, k, *batch)`` (shared arrays get size-1 batch axes)."""
    x = jnp.asarray(x)
    if x.ndim == n_lead + 1:
        return x.reshape(x.shape + (1,) * len(batch))
    return jnp.moveaxis(x, -1, n_lead)


def _batch_last_to_first(x, batch):
    """``(n, k, *batch)`` -> ``(*batch, n, k)``."""
    return jnp.moveaxis(x, (0, 1), (-2, -1)) if batch else x


def _step_time(t0, dt, k):
    """Start time ``t0 + k dt`` [s] of step ``k`` (an integer array), in ``dt``'s dtype."""
    return t0 + k.astype(dt.dtype) * dt


def _integrate(params, state0, dt, t0, n, inputs, input_at, model, method, sign, slope, checkpoint_every, save_every,
               batch, batch_tile, torque_fn=None, torque_fn_shared=False, policy=None, actuator=None):
    module = MODULES[model]
    # Parameters shared by the batch are broadcast to it before the coefficients are formed:
    # with scalar coefficients XLA built a slower loop (rigid model, 30 robots: 8x the time).
    params = _broadcast_params(params, batch)
    coefficients = module.coefficients(params)
    dtype = jnp.result_type(state0.pose, state0.phi_dot)
    dt = jnp.asarray(dt, dtype)
    t0 = jnp.asarray(t0, dtype)
    nodes = integrators.get(method).nodes
    off_range = None
    if model == "rigid":
        # The rigid model reads the wheel speeds through V = J_od phi_dot, and its accelerations
        # lie in range(J): a component of phi_dot along n = [1, 1, -1, -1] stays as it starts.
        # The loop integrates the projection; that component is added back to phi and phi_dot after it.
        n_vec = jnp.asarray([1.0, 1.0, -1.0, -1.0], dtype)
        off_range = (state0.phi_dot @ n_vec / 4.0)[..., None] * n_vec
        state0 = State(state0.pose, state0.phi, state0.phi_dot - off_range)
    if torque_fn is not None and torque_fn_shared and n * len(nodes) * 4 <= PRECOMPUTED_TORQUES_MAX:
        # Evaluated at once at the times the loop forms (t0 + k dt, then + c dt): the loop
        # then reads samples, with nothing of the torque function inside it.
        stage_torques = jax.vmap(lambda t: jnp.stack([torque_fn(t + c * dt) for c in nodes]))
        inputs = stage_torques(_step_time(t0, dt, jnp.arange(n)))  # (n, nodes, 4, 1...)
        row = {c: i for i, c in enumerate(nodes)}

        def input_at(t, dt, u_k, c):
            return u_k[row[c]]

        torque_fn = None

    def component_first(x):
        return jnp.broadcast_to(_component_first(x, batch), x.shape[-1:] + batch)

    def run(robots, local_batch):
        """``pose, phi, phi_dot, v_body`` of ``robots``, batch-first: ``(*local_batch, n + 1, k)``."""
        coefficients, state, inputs = robots
        feedback = None if policy is None else (_component_first_policy(policy, local_batch),
                                               getattr(policy, "at", "stages"))
        stage_actuator = None if actuator is None else _component_first_actuator(actuator, local_batch)
        pose, phi, phi_dot = _run(coefficients, state, dt, t0, n, inputs, input_at, module.wheel_acceleration, method,
                                  sign, slope, checkpoint_every, save_every, torque_fn, feedback, stage_actuator)
        v_body = kinematics.body_velocity(coefficients.k, coefficients.k_beta, jnp.moveaxis(phi_dot, 1, 0), coefficients.k_y)
        return tuple(_batch_last_to_first(x, local_batch) for x in (pose, phi, phi_dot, jnp.moveaxis(v_body, 0, 1)))

    robots = (coefficients, tuple(component_first(x) for x in state0), inputs)
    tile = _tile_for(batch_tile, batch)
    pose, phi, phi_dot, v_body = run(robots, batch) if tile is None else _map_over_tiles(run, robots, batch, tile)
    t = t0 + jnp.arange(n // save_every + 1, dtype=dtype) * (save_every * dt)
    if off_range is not None:
        off = jnp.broadcast_to(off_range, batch + (4,))[..., None, :]
        phi = phi + off * (t - t0)[:, None]
        phi_dot = phi_dot + off
    return Trajectory(jnp.broadcast_to(t, batch + t.shape), pose, phi, phi_dot, v_body)


def _run(coefficients, state0, dt, t0, n, inputs, input_at, wheel_acceleration, method, sign, slope,
         checkpoint_every, save_every, torque_fn=None, feedback=None, actuator=None):
    """The scan over time, component-first: returns ``pose, phi, phi_dot`` as ``(n // save_every + 1, k, *batch)``.

    Inputs are either per-step samples ``inputs`` read by ``input_at(t, dt, u_k, c)``,
    or a function ``torque_fn(t)`` (component-first torques). A function is
    evaluated one step ahead, at the integrator's nodes, and its values ride
    in the scan's carry: a value that crosses the loop boundary is stored
    once, so XLA cannot fuse the function into the per-robot loops of the
    step (under ``jax.vmap`` it did, evaluating ``sin``/``cos`` of a shared
    torque history once per robot and stage, 5x the cost of the step).
    Or ``feedback = (f, at)``, ``f(t, pose, phi, phi_dot)`` component-first,
    evaluated at the stage times (``at="stages"``) or at each step's start.
    With ``actuator(u, phi_dot)`` (component-first) the samples' value is an
    actuator's input, turned into torques at each stage's wheel speeds.
    """
    integrator = integrators.get(method)
    # A one-stage method evaluates the rotation once a step anyway: it takes it from beta.
    # A multi-stage method (RK4) carries it as a state of its own instead of calling
    # sin/cos at every stage.
    carry_rotation = integrator.stages > 1
    policy, feedback_at = (None, None) if feedback is None else feedback
    system = _System(coefficients, wheel_acceleration, sign, slope, carry_rotation, policy, actuator)
    pose0, phi0, phi_dot0 = state0
    nodes = integrator.nodes

    def torques_of_step(k):
        # the last step's values again past the end: no evaluation outside [t0, t0 + n dt]
        t = _step_time(t0, dt, jnp.minimum(k, n - 1))
        return tuple(torque_fn(t + c * dt) for c in nodes)

    def step(carry, x):
        (q, v), u_now = carry
        k, u_k = x
        t = _step_time(t0, dt, k)
        if policy is not None:
            held = policy(t, q[0], q[-1], v) if feedback_at == "step" else None
            u = lambda c: held  # noqa: E731 (None: the system evaluates the policy at the stage)
            u_next = u_now
        elif torque_fn is None:
            u = functools.partial(input_at, t, dt, u_k)
            u_next = u_now
        else:
            u = dict(zip(nodes, u_now)).__getitem__
            u_next = torques_of_step(k + 1)
        carry = (integrator.step(system, t, q, v, dt, u), u_next)
        return carry, observe(carry[0])

    def observe(qv):
        q, v = qv
        return q[0], q[-1], v

    if carry_rotation:
        q0 = (pose0, jnp.stack([jnp.cos(pose0[2]), jnp.sin(pose0[2])]), phi0)
    else:
        q0 = (pose0, phi0)
    carry0 = ((q0, phi_dot0), () if torque_fn is None or policy is not None else torques_of_step(jnp.asarray(0)))
    xs = (jnp.arange(n), inputs)
    if save_every == 1:
        _, (poses, phis, vs) = _scan(step, carry0, xs, checkpoint_every)
    else:
        _, (poses, phis, vs) = _scan_saving_every(step, carry0, xs, save_every, checkpoint_every,
                                                  lambda c: observe(c[0]))
    return (jnp.concatenate([pose0[None], poses]), jnp.concatenate([phi0[None], phis]),
            jnp.concatenate([phi_dot0[None], vs]))


DEFAULT_BATCH_TILE = 512
"""Robots per tile of a batched rollout on CPU (``batch_tile="auto"``): small
enough that a tile's state and temporaries stay in the core's cache, large
enough that each step's loops are long (measured best at 256-1,024 on the
benchmark machine; see ``docs/performance.md``)."""


def _tile_for(batch_tile, batch):
    if batch_tile == "auto":
        batch_tile = DEFAULT_BATCH_TILE if jax.default_backend() == "cpu" else None
    if batch_tile is None or not batch or math.prod(batch) <= batch_tile:
        return None
    return int(batch_tile)


def _map_over_tiles(fn, robots, batch, tile):
    """``fn(robots)`` one tile of ``tile`` robots at a time (``lax.map``), for a large batch on CPU.

    Leaves of ``robots`` whose trailing axes are ``batch`` are cut into
    tiles (the last one padded by repeating the last robot, whose results are
    dropped); other leaves (shared by all robots) go to every tile whole.
    ``fn(robots_of_a_tile, (tile,))`` returns outputs with the tile as their leading axis.
    """
    size = math.prod(batch)
    n_tiles = -(-size // tile)
    leaves, treedef = jax.tree_util.tree_flatten(robots)
    nb = len(batch)
    per_robot = [leaf is not None and jnp.ndim(leaf) >= nb and jnp.shape(leaf)[jnp.ndim(leaf) - nb:] == batch
                 for leaf in leaves]

    def to_tiles(x):
        lead = x.shape[: x.ndim - nb]
        x = x.reshape(lead + (size,))
        x = jnp.pad(x, [(0, 0)] * len(lead) + [(0, n_tiles * tile - size)], mode="edge")
        return jnp.moveaxis(x.reshape(lead + (n_tiles, tile)), -2, 0)

    tiled = [to_tiles(x) for x, p in zip(leaves, per_robot) if p]

    def one(tile_leaves):
        it = iter(tile_leaves)
        return fn(jax.tree_util.tree_unflatten(treedef, [next(it) if p else x for x, p in zip(leaves, per_robot)]),
                  (tile,))

    def from_tiles(y):  # (n_tiles, tile, ...) -> (*batch, ...)
        return y.reshape((n_tiles * tile,) + y.shape[2:])[:size].reshape(batch + y.shape[2:])

    return jax.tree_util.tree_map(from_tiles, jax.lax.map(one, tiled))


_STATIC = ("model", "method", "sign", "checkpoint_every", "save_every", "batch", "batch_tile")


@functools.partial(jax.jit, static_argnames=_STATIC + ("hold",))
def _rollout_samples(params, state0, torques, dt, t0, model, method, hold, sign, slope, checkpoint_every, save_every,
                     batch, batch_tile):
    n, inputs, input_at = _held_samples(torques, hold, batch)
    return _integrate(
        params, state0, dt, t0, n, inputs, input_at, model, method, sign, slope, checkpoint_every, save_every, batch,
        batch_tile,
    )


def _held_samples(values, hold, batch):
    """``(n, inputs, input_at)``: the samples ``(N, 4)`` or ``(*batch, N, 4)`` as per-step inputs of the
    loop (component-first) and the hold's value ``input_at(t, dt, u_k, c)`` at the stage ``t + c dt``."""
    values = _component_first(values, batch, n_lead=1) if values.ndim == 2 else jnp.moveaxis(
        values, (-2, -1), (0, 1))
    if hold == "zoh":
        inputs = values

        def input_at(t, dt, u_k, c):
            return u_k

    else:
        inputs = (values[:-1], values[1:])

        def input_at(t, dt, u_k, c):
            a, b = u_k
            return a + c * (b - a)

    return values.shape[0] - (1 if hold == "linear" else 0), inputs, input_at


@functools.partial(jax.jit, static_argnames=_STATIC + ("hold", "actuator_static"))
def _rollout_driven_samples(params, state0, values, dt, t0, actuator_dynamic, actuator_static, model, method, hold,
                            sign, slope, checkpoint_every, save_every, batch, batch_tile):
    n, inputs, input_at = _held_samples(values, hold, batch)
    return _integrate(
        params, state0, dt, t0, n, inputs, input_at, model, method, sign, slope, checkpoint_every, save_every, batch,
        batch_tile, actuator=controls.join(actuator_dynamic, actuator_static),
    )


PRECOMPUTED_TORQUES_MAX = 2**21
"""A torque function shared by the batch is evaluated for the whole rollout
before the loop (one vectorised call over all stage times) when that takes
at most this many values (``n_steps * nodes * 4``; 16 MiB in float64, about
170,000 RK4 steps); longer rollouts evaluate it one step ahead inside the
loop instead. Either way it is never evaluated past ``t0 + n dt``."""


@functools.partial(jax.jit, static_argnames=_STATIC + ("fn_static", "n", "per_robot"))
def _rollout_function(params, state0, dt, t0, fn_dynamic, fn_static, n, model, method, sign, slope, checkpoint_every,
                      save_every, batch, batch_tile, per_robot):
    fn = controls.join(fn_dynamic, fn_static)

    def torque_fn(t):
        return _component_first(fn(t), batch)

    return _integrate(
        params, state0, dt, t0, n, None, None, model, method, sign, slope, checkpoint_every, save_every, batch,
        batch_tile, torque_fn, torque_fn_shared=not per_robot,
    )


@functools.partial(jax.jit, static_argnames=_STATIC + ("policy_static", "n"))
def _rollout_feedback(params, state0, dt, t0, policy_dynamic, policy_static, n, model, method, sign, slope,
                      checkpoint_every, save_every, batch, batch_tile):
    policy = controls.join(policy_dynamic, policy_static)
    return _integrate(
        params, state0, dt, t0, n, None, None, model, method, sign, slope, checkpoint_every, save_every, batch,
        batch_tile, policy=policy,
    )
