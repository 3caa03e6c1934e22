r"""Validation: predict a held-out recording with identified parameters.

Two residuals, both as RMS and relative to the RMS of the recorded signal:

* **Torques** (inverse dynamics): the held-out motion is filtered and
  differentiated exactly as for the fit, the model torques
  ``W(phi_dot, phi_ddot) theta`` are compared with the measured torques
  (both filtered by the same zero-phase filter; rigid model: their range
  part ``P tau``, the null-space part being invisible to that model).
* **Motion** (simulation): :func:`mecjax.rollout` from the recording's first
  state, driven by the recorded torques (zero-order hold, as logged), and
  compared with each recorded motion group (``phi`` [rad], ``phi_dot``
  [rad/s], ``pose`` [m, m, rad]). The relative motion residual divides by
  the RMS of the recorded signal's excursion from its first sample. A
  simulation error grows with time (drift is not corrected), so long
  held-out logs show large motion residuals even for good parameters; the
  torque residual does not drift.
"""

from __future__ import annotations

import math
from typing import Mapping

import jax.numpy as jnp
import numpy as np

import mecjax
from mecjax.friction import DEFAULT_SLOPE
from mecjax.friction import resolve as resolve_sign

from . import differentiation, least_squares
from .base_parameters import base_parameters, params_from_physical
from .differentiation import FilterSpec
from .result import Estimate


def _rms(x) -> float:
    x = np.asarray(x, dtype=np.float64)
    return float(np.sqrt(np.mean(x * x))) if x.size else math.nan


def _params(estimate: Estimate, geometry) -> mecjax.RobotParams:
    structure = base_parameters(estimate.model)
    fixed = estimate.extra.get("fixed", {}) if estimate.extra else {}
    phys = structure.physical_from_base(estimate.base_values, geometry, fixed)
    for name in ("m_pc", "I_pc", "I_k", "f"):
        if not np.isfinite(phys[name]):
            raise ValueError(f"cannot simulate the held-out recording: {name} is not determined by the fit")
    try:
        return params_from_physical(phys, geometry)
    except ValueError as exc:
        raise ValueError(
            f"cannot simulate the held-out recording: the identified parameters are not physical ({exc}); "
            "fix the undetermined ones (--fix) or use a richer recording"
        ) from None


def initial_state(recording, motion: differentiation.WheelMotion, params) -> mecjax.State:
    """The recording's first state: its pose (or zeros), wheel angles (or zeros) and wheel speeds.

    Args:
        recording: a :class:`mecjax.recording.Recording`; its unwrapped
            ``pose`` (N, 3) [m, m, rad], ``phi`` (N, 4) [rad] and ``phi_dot``
            (N, 4) [rad/s] are used where present.
        motion: the :class:`~identification.differentiation.WheelMotion` of
            the recording; its first wheel speeds [rad/s] are used when the
            recording has no ``phi_dot``.
        params: the robot (not used; kept for a uniform signature).

    Returns:
        :class:`mecjax.State` of pose (3,) [m, m, rad], ``phi`` (4,) [rad]
        and ``phi_dot`` (4,) [rad/s] at the first sample.
    """
    pose0 = (
        np.asarray(recording.unwrapped_pose()[0]) if getattr(recording, "pose", None) is not None else np.zeros(3)
    )
    phi0 = np.asarray(recording.phi[0]) if getattr(recording, "phi", None) is not None else np.zeros(4)
    if getattr(recording, "phi_dot", None) is not None:
        w0 = np.asarray(recording.phi_dot[0])
    else:
        w0 = np.asarray(motion.phi_dot[0])
    return mecjax.State(jnp.asarray(pose0), jnp.asarray(phi0), jnp.asarray(w0))


def validate(
    estimate: Estimate,
    recording,
    *,
    spec: FilterSpec | None = None,
    source: str = "auto",
    sign: str | None = None,
    slope=None,
    method: str = "rk4",
    hold: str | None = None,
    geometry: Mapping | None = None,
    return_series: bool = False,
) -> dict:
    """Torque and motion residuals of ``estimate`` on a held-out ``recording``.

    Args:
        estimate: an :class:`~identification.result.Estimate` (either method).
        recording: the held-out :class:`mecjax.recording.Recording`.
        spec: the filter (default: the fit's, else Butterworth 5 Hz).
        source: motion source to differentiate.
        sign, slope: friction sign, a string or a sign law such as
            ``mecjax.friction.SmoothSign(slope)`` (default: the fit's, else smooth, 10 s/rad).
        method: integrator of the simulation.
        hold: how the torque samples are held between samples: ``"zoh"``
            (what a motor controller applies), ``"linear"``; default: the
            recording's ``meta["hold"]`` when it names one, ``"linear"`` for a
            simulated recording driven by a smooth torque function
            (``meta["hold"] = None``), else ``"zoh"``.
        geometry: overrides of the recording's geometry.
        return_series: also return the time series (for plots) under ``"series"``.

    Returns:
        dict with ``torque`` (``rms`` [N m], ``relative``, per wheel ``rms_per_wheel``)
        and ``motion`` (per recorded group: ``rms`` and ``relative``; or ``{"error": why}``
        when the fit does not determine the parameters a simulation needs).
    """
    from .fitted import fitted_system, torque_recording

    extra = estimate.extra or {}
    sign, slope = resolve_sign(extra.get("sign", "smooth") if sign is None else sign,
                               float(extra.get("slope", DEFAULT_SLOPE) if slope is None else slope))
    if spec is None:
        f = (estimate.fit or {}).get("filter")
        spec = FilterSpec(**f) if isinstance(f, dict) else FilterSpec()
    model = estimate.model
    try:  # the fitted system: robot with its losses, fitted motor, delay (identification.fitted)
        system, why = fitted_system(estimate, recording, geometry=geometry), None
    except ValueError as exc:
        system, why = None, str(exc)
    if system is None:  # not simulable: the torque residual of the base parameters alone
        data = least_squares.prepare(recording, model, spec=spec, source=source, sign=sign, slope=slope,
                                     geometry=geometry)
        theta = np.asarray(estimate.base_values, dtype=np.float64)
        if data.U is not None:
            raise ValueError(f"cannot validate on this recording: {why}")
    else:
        data = least_squares.prepare(system.recording(recording), model, spec=spec, source=source, sign=sign,
                                     slope=slope, geometry=geometry, friction=system.friction,
                                     shared_friction=system.shared_friction, damping=system.damping,
                                     com_offset=system.com_offset, delay=system.delay,
                                     zero_power=(system.motor or {}).get("zero_power"))
        theta = system.theta
    tau_pred = data.W @ theta
    r_tau = data.y - tau_pred
    out = {
        "torque": {
            "rms": _rms(r_tau),
            "relative": _rms(r_tau) / _rms(data.y) if _rms(data.y) > 0 else math.nan,
            "rms_per_wheel": [_rms(r_tau[:, j]) for j in range(4)],
            "samples_used": int(data.y.shape[0]),
        }
    }
    if system is None:
        out["motion"] = {"error": why}
        out["duration_s"] = float(recording.t[-1] - recording.t[0])
        if return_series:
            out["series"] = {"t_torque": data.t, "tau_measured": data.y, "tau_predicted": tau_pred,
                             "t": np.asarray(recording.t), "simulated": {}, "recorded": {}}
        return out
    params = system.params
    out["system"] = system.to_json()
    # the recorded inputs through the fitted actuator, delayed (a torque input without delay: as recorded)
    recording = torque_recording(system, recording, spec=spec, source=source)
    motion = differentiation.wheel_motion(recording, spec, source)
    state0 = initial_state(recording, motion, params)
    dt = float(np.mean(np.diff(recording.t)))
    if hold is None:
        meta = getattr(recording, "meta", {}) or {}
        if "hold" in meta:
            hold = meta["hold"] if meta["hold"] in ("zoh", "linear") else "linear"
        else:
            hold = "zoh"
    n = recording.t.shape[0]
    traj = mecjax.rollout(params, state0, jnp.asarray(recording.tau), dt, model=model, method=method,
                          hold=hold, t0=float(recording.t[0]), sign=sign, slope=slope)
    m = min(n, traj.t.shape[0])
    sim = {"phi": np.asarray(traj.phi)[:m], "phi_dot": np.asarray(traj.phi_dot)[:m], "pose": np.asarray(traj.pose)[:m]}
    mo = {}
    if not all(np.all(np.isfinite(v)) for v in sim.values()):
        mo["error"] = "the simulation diverged with the identified parameters"
        sim = {}
    for group in ("phi", "phi_dot", "pose"):
        rec_v = getattr(recording, group, None)
        if rec_v is None or not sim:
            continue
        rec_v = (recording.unwrapped_pose() if group == "pose" else np.asarray(rec_v))[:m]
        r = sim[group] - rec_v
        scale = _rms(rec_v - rec_v[0])
        mo[group] = {"rms": _rms(r), "relative": _rms(r) / scale if scale > 0 else math.nan}
    out["motion"] = mo
    out["duration_s"] = float(recording.t[-1] - recording.t[0])
    out["hold"] = hold
    if return_series:
        out["series"] = {
            "t_torque": data.t, "tau_measured": data.y, "tau_predicted": tau_pred,
            "t": np.asarray(recording.t), "simulated": sim,
            "recorded": {gname: (recording.unwrapped_pose() if gname == "pose" else np.asarray(getattr(recording, gname)))[:m]
                         for gname in mo if gname in sim},
        }
    return out
