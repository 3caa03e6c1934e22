"""The model's outputs: segments simulated from their initial states, and :func:`simulate_outputs`.

The model is simulated from the recorded wheel torques with
:func:`mecjax.rollout`; :func:`_segment` gives one segment's weighted
residuals against the recorded motion and its end state, :func:`_segments`
all segments of a recording at once.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from mecjax import kinematics
from mecjax.core import step as one_step
from mecjax.fixed_step import rollout
from mecjax.params import RobotParams, check_model

from . import inputs as _inputs
from .data import _initial_states, _resolve_hold, _sample_steps
from .parameterisation import _linear, _robot
from .states import _native_from, _state_from_native

__all__ = ["simulate_outputs"]


class _Motion(NamedTuple):
    """Simulated ``phi`` (n + 1, 4), ``phi_dot`` (n + 1, 4), ``pose`` (n + 1, 3), the initial state first."""

    phi: jnp.ndarray
    phi_dot: jnp.ndarray
    pose: jnp.ndarray


def _simulate(params, state0, tau, dt, *, model, method, hold, sign, slope) -> _Motion:
    """:func:`mecjax.rollout` of the torque samples ``tau`` from ``state0``, with the step ``dt`` [s]:
    one number (uniform sample times), or one per step, (n,), the recorded sample intervals.

    With per-step intervals the steps are taken one at a time (a ``lax.scan`` of
    :func:`mecjax.step`, each with its own ``dt_k``), the torque held (``"zoh"``: ``tau_k``
    over step ``k``, ``tau`` (n, 4)) or interpolated (``"linear"``: from ``tau_k`` to
    ``tau_k+1``, ``tau`` (n + 1, 4)) over that step, as :func:`mecjax.rollout` does on a
    uniform grid. (For RK4 a step starts the heading's rotation from ``beta`` where a
    rollout carries it: they differ by RK4's local error.)
    """
    if jnp.ndim(dt) == 0:
        traj = rollout(params, state0, tau, dt, model=model, method=method, hold=hold, sign=sign, slope=slope)
        return _Motion(traj.phi, traj.phi_dot, traj.pose)
    kw = dict(model=model, method=method, sign=sign, slope=slope)
    ends = (tau[:-1], tau[1:]) if hold == "linear" else (tau, tau)

    def advance(state, x):
        a, b, h = x
        control = a if hold == "zoh" else (lambda s: a + (s / h) * (b - a))  # s: time since the step's start
        new = one_step(params, state, control, 0.0, h, **kw)
        return new, (new.phi, new.phi_dot, new.pose)

    _, (phi, phi_dot, pose) = jax.lax.scan(advance, state0, (*ends, jnp.asarray(dt)))
    return _Motion(jnp.concatenate([state0.phi[None], phi]), jnp.concatenate([state0.phi_dot[None], phi_dot]),
                   jnp.concatenate([state0.pose[None], pose]))


def _simulate_micro(params, state0, act, micro, *, model, method, sign, slope) -> _Motion:
    """The sub-steps ``micro`` (one segment's :class:`.inputs.Micro` arrays: ``h`` (Lm,), ``a``, ``b``
    (Lm, 4)) from ``state0``, the actuator ``act`` in the loop (:class:`.inputs.Drive`: evaluated at every
    stage with the stage's wheel speeds); all Lm + 1 states, the initial one first."""
    kw = dict(model=model, method=method, sign=sign, slope=slope)

    def advance(state, x):
        a, b, h = x
        new = one_step(params, state, _inputs.Drive(act, a, b, h), 0.0, h, **kw)
        return new, (new.phi, new.phi_dot, new.pose)

    _, (phi, phi_dot, pose) = jax.lax.scan(advance, state0, (micro[1], micro[2], micro[0]))
    return _Motion(jnp.concatenate([state0.phi[None], phi]), jnp.concatenate([state0.phi_dot[None], phi_dot]),
                   jnp.concatenate([state0.pose[None], pose]))


def _outputs(params, phi, phi_dot, pose):
    """The output channels (n, 15) of simulated states (:data:`.states._GROUPS`): ``phi`` (n, 4) [rad],
    ``phi_dot`` (n, 4) [rad/s], ``pose`` (n, 3) [m, m, rad], the body-frame ``twist`` ``[v_x, v_y, beta_dot]``
    (n, 3) [m/s, m/s, rad/s] of the wheel speeds (:func:`mecjax.kinematics.forward`, eqs. (2.16)-(2.18): what
    odometry reports, and what :func:`mecjax.simulate_log` records) and the ``yaw_rate`` ``beta_dot`` (n, 1)
    [rad/s] (a gyro)."""
    twist = kinematics.forward(params, phi_dot)
    return jnp.concatenate([phi, phi_dot, pose, twist, twist[:, 2:3]], axis=1)


def _segment(z, s, tau, y, w, geometry, dt, slope, model, method, sign, lin, hold="zoh", actuator=None):
    """Weighted residuals (Ls, 15) of one segment and its end state (native); ``dt``: the step [s],
    one number or (Ls,) per step (:func:`_simulate`). With ``actuator`` ``(kind, zero_power)``, ``tau`` is
    ``(micro, (Mm, cm))``: the segment's sub-steps (:class:`.inputs.Micro`, one segment's arrays) and the
    map of the input parameters ``k = Mm exp(z) + cm`` (:mod:`.inputs`); ``dt`` is unused."""
    params = _robot(geometry, _linear(z, lin))
    state0 = _state_from_native(params, model, s)
    if actuator is None:
        traj = _simulate(params, state0, tau, dt, model=model, method=method, hold=hold, sign=sign, slope=slope)
        last = -1
        pred = _outputs(params, traj.phi[:-1], traj.phi_dot[:-1], traj.pose[:-1])
    else:
        micro, (Mm, cm) = tau
        act = _inputs.actuator(actuator[0], actuator[1], Mm @ jnp.exp(z) + cm)
        traj = _simulate_micro(params, state0, act, micro, model=model, method=method, sign=sign, slope=slope)
        out, last = micro[3], micro[4]
        pred = _outputs(params, traj.phi[out], traj.phi_dot[out], traj.pose[out])
    r = (pred - y) * w
    end = _native_from(params, model, traj.phi[last], traj.phi_dot[last], traj.pose[last])
    return r, end


def _segments(z, S, tau, y, w, geometry, dt, slope, model, method, sign, lin, hold="zoh", actuator=None):
    """Weighted residuals (K, Ls, 15) and end states (K, ns) of a recording's K segments.

    ``jax.vmap`` of :func:`_segment` over the segments. (The natively batched
    :func:`mecjax.rollout`, with the segments as its batch, gives the same
    results, but inside the fit's forward-mode Jacobian it compiled about
    0.3 s slower and ran no faster for the 30 segments of a 30 s, 1 kHz
    recording.) ``dt``: one step [s] for all, or (K, Ls) per segment and step. With ``actuator``,
    ``tau`` is ``(micro, motor map)`` (:func:`_segment`), the sub-steps per segment.
    """
    if actuator is not None:
        micro, mlin = tau
        return jax.vmap(lambda s, m, b, c: _segment(z, s, (m, mlin), b, c, geometry, None, slope, model, method,
                                                    sign, lin, hold, actuator))(S, tuple(micro), y, w)
    if jnp.ndim(dt) == 2:
        return jax.vmap(lambda s, a, b, c, h: _segment(z, s, a, b, c, geometry, h, slope, model, method, sign, lin,
                                                       hold))(S, tau, y, w, dt)
    return jax.vmap(lambda s, a, b, c: _segment(z, s, a, b, c, geometry, dt, slope, model, method, sign, lin, hold))(
        S, tau, y, w)


def simulate_outputs(params: RobotParams, recording, *, model="rigid", method="rk4", sign="smooth", slope=10.0,
                     state0=None, hold="auto", delay: float = 0.0, motor: dict | None = None):
    """Simulate a recording's motion channels from its inputs, the actuator in the loop.

    Args:
        params: the robot's parameters.
        recording: a :class:`mecjax.recording.Recording`; irregular sample times are
            integrated step by step on the recorded times.
        model, method, sign, slope: as in :func:`mecjax.rollout`.
        state0: initial :class:`~mecjax.State`; by default estimated from the
            recording's first samples.
        hold: ``"zoh"``, ``"linear"`` or ``"auto"``, as in :func:`fit_output_error`.
        delay: input delay [s] (the input logged at ``t_k`` acts from ``t_k + delay``).
        motor: for a current or duty recording, the input parameters ``k_i`` [N m/A],
            ``k_v`` [N m/V], ``b_emf`` [N m s/rad] and/or motor constants (``gear_ratio``,
            ``k_t``, ``k_e``, ``resistance``) and ``zero_power`` overriding the sidecar's
            (:mod:`identification.output_error.inputs`); default: the sidecar's.

    Returns:
        dict ``phi`` (N, 4) [rad], ``phi_dot`` (N, 4) [rad/s], ``pose`` (N, 3) [m, m, rad], ``twist``
        (N, 3) [m/s, m/s, rad/s] (body frame) and ``yaw_rate`` (N,) [rad/s] of the simulation at the
        recording's sample times.

    Raises:
        ValueError: a current or duty recording whose motor model needs an input parameter that neither
            ``motor`` nor the sidecar gives (named).
    """
    from .. import actuation

    check_model(model)
    dt = _sample_steps(recording, 0)
    hold = _resolve_hold([recording], hold)
    if state0 is None:
        s0 = _initial_states(recording, model, [0], dt, params)[0]
        state0 = _state_from_native(params, model, jnp.asarray(s0))
    kind = recording.input_kind
    if kind == "tau" and not delay:
        tau = recording.tau if hold == "linear" else recording.tau[:-1]  # N samples -> N states either way
        traj = _simulate(params, state0, jnp.asarray(tau), dt, model=model, method=method, hold=hold, sign=sign,
                         slope=slope)
        return _as_groups(params, traj.phi, traj.phi_dot, traj.pose)
    given = {k: getattr(v, "value", v) for k, v in (motor or {}).items() if v is not None}
    constants = {**(recording.motor or {}), **{k: v for k, v in given.items() if k in actuation.MOTOR_CONSTANTS
                                               or k == "zero_power"}}
    act = actuation.actuation(kind, constants)
    k = {**act.known, **{n: float(given[n]) for n in _inputs.INPUT_PARAMETERS if n in given}}
    if act.ratio is not None and "k_v" in k and "b_emf" not in k:
        k["b_emf"] = act.ratio * k["k_v"]
    need = {"tau": (), "current": ("k_i",), "duty": ("k_v", "b_emf")}[kind]
    missing = [n for n in need if n not in k]
    if missing:
        raise ValueError(f"a {kind} recording needs the input parameter(s) {', '.join(missing)} (give motor= or "
                         "the sidecar's motor constants)")
    kvec = np.array([k.get(n, 1.0) for n in _inputs.INPUT_PARAMETERS])
    zero_power = constants.get("zero_power") or "brake"
    n = recording.n
    micro = _inputs.micro_grid(recording.t, _inputs.input_samples(recording), 1, n, delay=float(delay), hold=hold,
                               h_max=_inputs.substep(params, model, kind, kvec, slope))
    act_obj = _inputs.actuator(kind, zero_power, jnp.asarray(kvec))
    one = tuple(jnp.asarray(a[0]) for a in micro)
    traj = jax.jit(_simulate_micro, static_argnames=("model", "method", "sign"))(
        params, state0, act_obj, one, model=model, method=method, sign=sign, slope=slope)
    out = np.asarray(micro.out[0])
    return _as_groups(params, np.asarray(traj.phi)[out], np.asarray(traj.phi_dot)[out], np.asarray(traj.pose)[out])


def _as_groups(params, phi, phi_dot, pose) -> dict:
    """The motion groups (N, c) of simulated states as NumPy arrays: ``phi``, ``phi_dot``, ``pose``, ``twist``
    (N, 3), ``yaw_rate`` (N,) (:func:`_outputs`)."""
    from .states import _GROUPS

    y = np.asarray(_outputs(params, jnp.asarray(phi), jnp.asarray(phi_dot), jnp.asarray(pose)))
    out = {k: y[:, sl] for k, sl in _GROUPS.items()}
    out["yaw_rate"] = out["yaw_rate"][:, 0]
    return out
