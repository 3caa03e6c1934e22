"""The model's outputs: segments simulated from their initial states, and :func:`simulate_outputs`.

The model is simulated from the recorded wheel torques with
:func:`mecjax.rollout`; :func:`_segment` gives one segment's weighted
residuals against the recorded motion and its end state, :func:`_segments`
all segments of a recording at once.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from mecjax.params import RobotParams, check_model
from mecjax.fixed_step import rollout

from .data import _initial_states, _resolve_hold, _uniform_dt
from .parameterisation import _linear, _robot
from .states import _native_from, _state_from_native

__all__ = ["simulate_outputs"]

def _segment(z, s, tau, y, w, geometry, dt, slope, model, method, sign, lin, hold="zoh"):
    """Weighted residuals (Ls, 11) of one segment and its end state (native)."""
    params = _robot(geometry, _linear(z, lin))
    traj = rollout(params, _state_from_native(params, model, s), tau, dt, model=model, method=method,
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
    recording.)
    """
    return jax.vmap(lambda s, a, b, c: _segment(z, s, a, b, c, geometry, dt, slope, model, method, sign, lin, hold))(
        S, tau, y, w)


def simulate_outputs(params: RobotParams, recording, *, model="rigid", method="rk4", sign="smooth", slope=10.0,
                     state0=None, hold="auto"):
    """Simulate a recording's motion channels from its torques.

    Args:
        params: the robot's parameters.
        recording: a :class:`mecjax.recording.Recording` (uniformly sampled).
        model, method, sign, slope: as in :func:`mecjax.rollout`.
        state0: initial :class:`~mecjax.State`; by default estimated from the
            recording's first samples.
        hold: ``"zoh"``, ``"linear"`` or ``"auto"``, as in :func:`fit_output_error`.

    Returns:
        dict ``phi`` (N, 4), ``phi_dot`` (N, 4), ``pose`` (N, 3) of the simulation
        at the recording's sample times.
    """
    check_model(model)
    dt = _uniform_dt(recording, 0)
    hold = _resolve_hold([recording], hold)
    if state0 is None:
        s0 = _initial_states(recording, model, [0], dt, params)[0]
        state0 = _state_from_native(params, model, jnp.asarray(s0))
    tau = recording.tau if hold == "linear" else recording.tau[:-1]  # N samples -> N states either way
    traj = rollout(params, state0, jnp.asarray(tau), dt, model=model, method=method, hold=hold, sign=sign,
                   slope=slope)
    return {"phi": np.asarray(traj.phi), "phi_dot": np.asarray(traj.phi_dot), "pose": np.asarray(traj.pose)}
