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

from mecjax.core import step as one_step
from mecjax.fixed_step import rollout
from mecjax.params import RobotParams, check_model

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


def _segment(z, s, tau, y, w, geometry, dt, slope, model, method, sign, lin, hold="zoh"):
    """Weighted residuals (Ls, 11) of one segment and its end state (native); ``dt``: the step [s],
    one number or (Ls,) per step (:func:`_simulate`)."""
    params = _robot(geometry, _linear(z, lin))
    traj = _simulate(params, _state_from_native(params, model, s), tau, dt, model=model, method=method,
                     hold=hold, sign=sign, slope=slope)
    pred = jnp.concatenate([traj.phi[:-1], traj.phi_dot[:-1], traj.pose[:-1]], axis=1)
    r = (pred - y) * w
    end = _native_from(params, model, traj.phi[-1], traj.phi_dot[-1], traj.pose[-1])
    return r, end


def _segments(z, S, tau, y, w, geometry, dt, slope, model, method, sign, lin, hold="zoh"):
    """Weighted residuals (K, Ls, 11) and end states (K, ns) of a recording's K segments.

    ``jax.vmap`` of :func:`_segment` over the segments. (The natively batched
    :func:`mecjax.rollout`, with the segments as its batch, gives the same
    results, but inside the fit's forward-mode Jacobian it compiled about
    0.3 s slower and ran no faster for the 30 segments of a 30 s, 1 kHz
    recording.) ``dt``: one step [s] for all, or (K, Ls) per segment and step.
    """
    if jnp.ndim(dt) == 2:
        return jax.vmap(lambda s, a, b, c, h: _segment(z, s, a, b, c, geometry, h, slope, model, method, sign, lin,
                                                       hold))(S, tau, y, w, dt)
    return jax.vmap(lambda s, a, b, c: _segment(z, s, a, b, c, geometry, dt, slope, model, method, sign, lin, hold))(
        S, tau, y, w)


def simulate_outputs(params: RobotParams, recording, *, model="rigid", method="rk4", sign="smooth", slope=10.0,
                     state0=None, hold="auto"):
    """Simulate a recording's motion channels from its torques.

    Args:
        params: the robot's parameters.
        recording: a :class:`mecjax.recording.Recording`; irregular sample times are
            integrated step by step on the recorded times.
        model, method, sign, slope: as in :func:`mecjax.rollout`.
        state0: initial :class:`~mecjax.State`; by default estimated from the
            recording's first samples.
        hold: ``"zoh"``, ``"linear"`` or ``"auto"``, as in :func:`fit_output_error`.

    Returns:
        dict ``phi`` (N, 4), ``phi_dot`` (N, 4), ``pose`` (N, 3) of the simulation
        at the recording's sample times.
    """
    check_model(model)
    dt = _sample_steps(recording, 0)
    hold = _resolve_hold([recording], hold)
    if state0 is None:
        s0 = _initial_states(recording, model, [0], dt, params)[0]
        state0 = _state_from_native(params, model, jnp.asarray(s0))
    tau = recording.tau if hold == "linear" else recording.tau[:-1]  # N samples -> N states either way
    traj = _simulate(params, state0, jnp.asarray(tau), dt, model=model, method=method, hold=hold, sign=sign,
                     slope=slope)
    return {"phi": np.asarray(traj.phi), "phi_dot": np.asarray(traj.phi_dot), "pose": np.asarray(traj.pose)}
